"""Every citation in the tracked code and documentation can be opened by a reader.

A comment, docstring or page may cite a paper section ("paper Supp. Mat. D"), a public URL,
a committed file, or a page of ``docs/`` (``docs/sources.md#anchor`` states the fact in our
words). It may not cite documents that are not in the repository (notes kept outside it,
by section number), an issue number of this project, or a path outside the repository.
The rules live in :func:`citation_problems`; the tests below run it over ``git ls-files``
and check it on one planted line per rule.
"""

from __future__ import annotations

import re
import subprocess
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
THIS_FILE = Path(__file__).resolve()  # it spells out the rules and plants lines that break them
# The code and documentation files; data (records, CSVs, images) is not checked.
SUFFIXES = {".py", ".md", ".toml", ".sh", ".txt", ".xml", ".yml", ".yaml", ".cfg", ".ini",
            ".json", ".rst", ""}
MAX_BYTES = 2_000_000  # larger tracked files are data (episode records), not prose

# rule name -> pattern of a forbidden citation
RULES: dict[str, re.Pattern] = {
    # notes outside the repository, cited by section number or by file name
    "absent document": re.compile(
        r"\breference (?:section )?\d"
        r"|\banchors(?:\.md)?`? (?:section )?\d"
        r"|\banchors(?:_[a-z_]+)?\.md"
        r"|\bDESIGN(?:\.md)?(?: section)? \d|\bDESIGN\.md"
        r"|\bassets\.md|\bassets \d[abc]?\b"
        r"|cotograsp_reference(?:\.md)?"
        r"|\baesthetics(?:\.md)? [A-Z]?\d|\baesthetics\.md",
        re.IGNORECASE,
    ),
    # issue or pull-request numbers (of this project or written as Project#N)
    "issue number": re.compile(
        r"\bissues? #?\d+|\bPRs? #?\d+|\bpull requests? #?\d+|\b[A-Za-z][\w.-]*#\d+\b",
        re.IGNORECASE,
    ),
    "path outside the repository": re.compile(r"\.\./shared\b|/work/shared\b"),
}
DOC_LINK = re.compile(r"\bdocs/([\w./-]+\.md)#([\w-]+)")
HEADING = re.compile(r"^#{1,6}\s+(.*?)\s*$", re.MULTILINE)
EXPLICIT_ID = re.compile(r"\{#([\w-]+)\}")


def slugify(title: str) -> str:
    """The heading id MkDocs' toc extension gives a title (default slugify)."""
    title = EXPLICIT_ID.sub("", title)
    title = re.sub(r"[^\w\s-]", "", title).strip().lower()
    return re.sub(r"[-\s]+", "-", title)


def anchors_of(text: str) -> set[str]:
    """Anchors a Markdown page defines: explicit ``{#id}`` and heading slugs."""
    ids = set(EXPLICIT_ID.findall(text))
    ids.update(slugify(h) for h in HEADING.findall(text))
    return ids


@cache
def page_anchors(page: str, root: Path = ROOT) -> frozenset[str] | None:
    """Anchors of ``docs/<page>``, or None when the page does not exist."""
    path = root / "docs" / page
    if not path.is_file():
        return None
    return frozenset(anchors_of(path.read_text(encoding="utf-8")))


def citation_problems(line: str, root: Path = ROOT) -> list[str]:
    """What is wrong with the citations of one line (empty when nothing is)."""
    problems = [f"{name}: {m.group(0)!r}" for name, pattern in RULES.items()
                for m in pattern.finditer(line)]
    for m in DOC_LINK.finditer(line):
        page, anchor = m.group(1), m.group(2)
        anchors = page_anchors(page, root)
        if anchors is None:
            problems.append(f"missing page: docs/{page}")
        elif anchor not in anchors:
            problems.append(f"missing anchor: docs/{page}#{anchor}")
    return problems


def tracked_text_files() -> list[Path]:
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z"], check=True,
                             capture_output=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: nothing tracked to check")
    paths = [ROOT / p for p in out.decode().split("\0") if p]
    return [p for p in paths if p.suffix in SUFFIXES and p.is_file()
            and p.stat().st_size <= MAX_BYTES and p.resolve() != THIS_FILE]


def test_tracked_files_cite_only_what_a_reader_can_open():
    files = tracked_text_files()
    assert len(files) > 100  # the walk found the tree
    bad = []
    for path in files:
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        for number, line in enumerate(text.splitlines(), 1):
            for problem in citation_problems(line):
                bad.append(f"{path.relative_to(ROOT)}:{number}: {problem}")
    assert not bad, "citations a reader cannot open:\n" + "\n".join(bad[:50])


def test_the_sources_page_defines_the_anchor_pyproject_cites():
    assert "mujoco-pin" in page_anchors("sources.md")
    assert "docs/sources.md#mujoco-pin" in (ROOT / "pyproject.toml").read_text()


# One planted line per rule. The strings are assembled so that this file itself passes.
REF, ANCH, DES, ISS = "refer" + "ence", "anch" + "ors", "DES" + "IGN", "iss" + "ue"


@pytest.mark.parametrize("line, rule", [
    (f"# mu = 3 ({REF} 7.1)", "absent document"),
    (f"# see {REF} section 8.1", "absent document"),
    (f"# DexGraspBench pre-filter ({ANCH} 1.4)", "absent document"),
    (f"# squeeze rules ({ANCH}_squeeze_and_speed.md 2)", "absent document"),
    (f"# 100 g ({DES} 5)", "absent document"),
    ("# the Allegro table in " + "ass" + "ets.md 2c", "absent document"),
    ("# cotograsp_" + REF + ".md 1.4", "absent document"),
    ("# the hand-folder rule (" + "aesth" + "etics A4)", "absent document"),
    (f"# added for {ISS} 15", "issue number"),
    (f"# see {ISS}s 19 and 21", "issue number"),
    (f"# fixed in {ISS} #7", "issue number"),
    ("# the maintainer's answer in BODex" + "#26", "issue number"),
    ("# facts in .." + "/shared/reference", "path outside the repository"),
    ("# facts in /work" + "/shared/DESIGN", "path outside the repository"),
])
def test_each_rule_catches_its_planted_line(line, rule):
    problems = citation_problems(line)
    assert any(p.startswith(rule) for p in problems), problems


def test_a_link_to_a_missing_anchor_or_page_is_caught(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "sources.md").write_text(
        "# Sources\n\n### MuJoCo pin {#mujoco-pin}\n\n## Plain heading\n")
    page_anchors.cache_clear()
    try:
        assert citation_problems("# docs/sources.md#mujoco-pin", tmp_path) == []
        assert citation_problems("# docs/sources.md#plain-heading", tmp_path) == []
        assert citation_problems("# docs/sources.md#no-such-fact", tmp_path) == [
            "missing anchor: docs/sources.md#no-such-fact"]
        assert citation_problems("# docs/nowhere.md#x", tmp_path) == [
            "missing page: docs/nowhere.md"]
    finally:
        page_anchors.cache_clear()


@pytest.mark.parametrize("line", [
    "the reference protocol holds the planned joints",
    "committed in results/reference/full_default/ (episodes, manifest)",
    "python benchmarks/rescoring/rescore.py RUN --protocols reference --squeeze-rules none",
    "the authors' code's pose samplers use Gram-Schmidt",
    "see https://github.com/JYChen18/BODex/issues/26",
    "an anchor of docs/sources.md, the assets of gymnasium-robotics",
    "paper Supp. Mat. D; Table 3",
])
def test_ordinary_words_pass(line):
    assert citation_problems(line) == []
