"""benchmarks/report.py: summary.md lists the skipped objects with their reasons (until then they
were in manifest.json only)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

REPORT = Path(__file__).resolve().parent.parent / "benchmarks" / "report.py"
_spec = importlib.util.spec_from_file_location("cotograsp_benchmark_report_skipped", REPORT)
report = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(report)


def _run(folder: Path, manifest: dict) -> str:
    folder.mkdir()
    (folder / "episodes.jsonl").write_text("")
    (folder / "manifest.json").write_text(json.dumps(manifest))
    report.write_report(folder, plots=False)
    return (folder / "summary.md").read_text()


def test_summary_lists_skipped_objects_with_file_and_reason(tmp_path):
    skipped = [
        {
            "id": "folder:scans/mug",
            "file": "mug/nontextured.stl",
            "reason": "a hole of 12 edges whose boundary is far from flat | not repaired",
        },
        {
            "id": "folder:scans/teapot",
            "file": "teapot.off",
            "reason": "mesh format '.off' is not read",
        },
    ]
    summary = _run(tmp_path / "run", {"protocol": "paper", "skipped_objects": skipped})
    section = summary.split("## Skipped objects", 1)[1].split("\n## ", 1)[0]
    assert "2 object(s)" in section
    assert "| folder:scans/mug | mug/nontextured.stl | a hole of 12 edges" in section
    assert "far from flat \\| not repaired" in section  # a "|" in a reason keeps the table
    assert "| folder:scans/teapot | teapot.off | mesh format '.off' is not read |" in section
    assert summary.count("teapot.off") == 1  # not repeated as a JSON blob in "Run"


def test_summary_says_when_nothing_was_skipped(tmp_path):
    summary = _run(tmp_path / "run", {"protocol": "paper", "skipped_objects": []})
    assert "## Skipped objects\n\nNone: every object of `--objects` was used." in summary
