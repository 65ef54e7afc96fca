"""README.md is the front door: short, its commands are the ones CI runs, its links resolve."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
CI = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
MAX_LINES = 250  # a front door; the rest is in docs/

INSTALL_AND_RUN = (
    'pip install torch==2.13.0 && pip install -e ".[test]" && '
    "python benchmarks/run.py --planners all --quick --workers 2"
)
TEST_COMMAND = "python -m pytest"
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def code_blocks(text: str, language: str) -> list[list[str]]:
    return [block.strip("\n").splitlines()
            for block in re.findall(rf"```{language}\n(.*?)```", text, flags=re.DOTALL)]


def test_readme_is_at_most_250_lines():
    assert len(README.splitlines()) <= MAX_LINES


def test_the_quickstart_is_the_two_commands():
    assert [INSTALL_AND_RUN, TEST_COMMAND] in code_blocks(README, "bash")


def test_ci_runs_what_the_quickstart_installs_and_tests():
    """.ci/run installs torch 2.13.0, then the test extra, then runs the test command."""
    torch = CI.index("pip install --quiet torch==2.13.0")
    extra = CI.index('pip install --quiet -e ".[test]"')
    tests = CI.index(TEST_COMMAND)
    assert torch < extra < tests
    # and the core check runs the example the README shows
    assert "examples/score_one_grasp.py" in CI


def test_the_gymnasium_example_is_the_committed_example():
    example = (ROOT / "examples" / "score_one_grasp.py").read_text(encoding="utf-8")
    blocks = [b for b in code_blocks(README, "python") if any("gymnasium.make" in line for line in b)]
    assert blocks, "README shows no gymnasium.make example"
    assert len(blocks[0]) <= 12
    for line in blocks[0]:
        assert line in example.splitlines(), f"not in examples/score_one_grasp.py: {line!r}"


def relative_links(text: str) -> list[str]:
    return [target for target in LINK.findall(text)
            if not re.match(r"[a-z]+://", target) and not target.startswith("#")]


def test_linked_files_exist():
    links = relative_links(README)
    assert any(link.startswith("docs/") for link in links)
    missing = [link for link in links if not (ROOT / link.split("#")[0]).exists()]
    assert not missing, missing


def test_link_finder_sees_missing_files():
    missing_page = "docs/" + "no_such_page.md#x"  # spelled in two parts: not a link of this file
    text = f"see [a]({missing_page}), ![b](results/none.png) and [c](https://x.org/y)"
    links = relative_links(text)
    assert links == [missing_page, "results/none.png"]
    assert not any((ROOT / link.split("#")[0]).exists() for link in links)
