"""Convert run folders to the compact record layout, re-scorings to the difference form.

    python benchmarks/harness/convert_records.py FOLDER [FOLDER ...] [--source RUN] [--whole] [--dry-run]

A folder holding a plain ``episodes.jsonl`` gets an ``episodes.jsonl.gz`` of the same records
(one gzip member per unit: planner, hand, object; ``cotograsp_gym.record_files``). A
re-scoring folder (``benchmarks/rescoring/rescore.py`` output: the folder under one whose
``command.txt`` is a ``rescore.py`` command, or any folder given ``--source``) stores each
record as its ``episode_key`` and the fields that differ from the source record with that
key, with a ``rescored_from.json`` naming the source and the digest of its records.

Nothing is deleted before it is checked: the new file is written beside the old one under
a temporary name, read back through the readers (joined to the source for a re-scoring),
and compared with the old records field by field (every key, every value as its JSON text);
only then is it renamed into place and the plain file deleted. ``--whole`` turns a
difference-form folder back into whole compact records (e.g. before moving it away from its
source). ``--dry-run`` checks and prints the sizes, and changes nothing.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from cotograsp_gym import record_files
from cotograsp_gym.benchmarks.harness import run_folder
from cotograsp_gym.errors import CoToGraspError

REPO_ROOT = Path(__file__).resolve().parents[2]
_TEMPORARY = "episodes.converting.jsonl.gz"  # ends in .gz: the readers read it as compact


class ConversionError(CoToGraspError):
    """A folder that cannot be converted without changing its records."""


def first_difference(old: Sequence[Mapping[str, Any]], new: Sequence[Mapping[str, Any]]) -> str | None:
    """Where ``new`` differs from ``old`` (record count, order, a key, a value's JSON text),
    or None when they are the same records."""
    if len(old) != len(new):
        return f"{len(old)} records before, {len(new)} after"
    for index, (a, b) in enumerate(zip(old, new)):
        if set(a) != set(b):
            return f"record {index} ({a.get('episode_key')!r}): fields {sorted(set(a) ^ set(b))} differ"
        for key in a:
            if json.dumps(a[key], sort_keys=True) != json.dumps(b[key], sort_keys=True):
                return f"record {index} ({a.get('episode_key')!r}): field {key!r} is {a[key]!r} before, {b[key]!r} after"
    return None


def source_of(folder: Path) -> Path | None:
    """The source run of a re-scoring folder, from the ``--records`` of the ``rescore.py``
    command in ``folder/../command.txt`` (relative to the repository, as the campaign ran
    it), or None when the folder is not a re-scoring."""
    command = folder.parent / "command.txt"
    if not command.is_file():
        return None
    words = shlex.split(command.read_text().strip())
    if len(words) < 2 or not words[1].endswith("rescore.py") or "--records" not in words:
        return None
    given = Path(words[words.index("--records") + 1])
    return given if given.is_absolute() else REPO_ROOT / given


def _read_whole(folder: Path) -> tuple[Path, list[dict[str, Any]]]:
    found = run_folder.read_episode_file(folder)
    if found.path is None or not found.path.is_file():
        raise ConversionError(f"{folder}: no records file to convert")
    if found.skipped:
        raise ConversionError(
            f"{folder}: {found.skipped_message(found.path)}; converting would drop them: resume or "
            "repair the run first"
        )
    return found.path, found.records


def convert(folder: Path, *, source: Path | None = None, whole: bool = False, dry_run: bool = False,
            repository: Path = REPO_ROOT) -> dict[str, Any]:
    """Convert one run folder (see the module docstring); returns what it did: ``folder``,
    ``form`` ("compact", "difference" or "unchanged"), ``old_bytes``, ``new_bytes``, ``records``.
    ``repository``: the root that ``rescored_from.json`` paths are relative to when it holds
    both folders (else their deepest common folder).

    Raises:
        ConversionError: records that the new form would not give back exactly, a source
            with repeated episode keys or lacking a record's key, or lines that are not records.
    """
    folder = Path(folder)
    old_path, records = _read_whole(folder)
    meta_before = record_files.read_rescored_from(folder)
    source = None if whole else (source or source_of(folder))
    compact = old_path.name == record_files.COMPACT
    if compact and (meta_before is not None if not whole else False) or (compact and meta_before is None and source is None):
        return {"folder": str(folder), "form": "unchanged", "old_bytes": old_path.stat().st_size,
                "new_bytes": old_path.stat().st_size, "records": len(records)}
    meta = None
    stored: list[dict[str, Any]] = records
    if source is not None:
        base = record_files.source_records(source)
        keys = [r["episode_key"] for r in base]
        if len(set(keys)) != len(keys):
            raise ConversionError(f"{folder}: its source {source} repeats episode keys; a join would be ambiguous")
        by_key = dict(zip(keys, base))
        missing = [r["episode_key"] for r in records if r["episode_key"] not in by_key]
        if missing:
            raise ConversionError(f"{folder}: {len(missing)} records are not in the source {source} (first {missing[0]!r})")
        stored = [record_files.difference(r, by_key[r["episode_key"]]) for r in records]
        meta = record_files.make_rescored_from(folder, source, repository=repository)
    temporary = folder / _TEMPORARY
    record_files.write_records(temporary, stored, sort_keys=False)
    try:
        parsed = record_files.parse(temporary, strict=True)
        back = [value for _, value in parsed.values]
        if meta is not None:
            back = record_files.join_rescored(folder, back, meta=meta)
        problem = first_difference(records, back)
        if problem:
            raise ConversionError(f"{folder}: the converted records differ: {problem}; nothing changed")
        new_bytes = temporary.stat().st_size
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    if dry_run:
        temporary.unlink()
        return {"folder": str(folder), "form": "difference" if meta else "compact",
                "old_bytes": old_path.stat().st_size, "new_bytes": new_bytes, "records": len(records)}
    old_bytes = old_path.stat().st_size
    if meta is not None:
        record_files.save_rescored_from(folder, meta)
    elif meta_before is not None:
        (folder / record_files.RESCORED_FROM).unlink()
    if old_path.name == record_files.PLAIN:
        old_path.unlink()  # the records are checked and the old ones are also in memory
    temporary.replace(folder / record_files.COMPACT)
    problem = first_difference(records, run_folder.read_records(folder))
    if problem:  # pragma: no cover - the check above read the same bytes
        raise ConversionError(f"{folder}: read back after the rename, the records differ: {problem}")
    return {"folder": str(folder), "form": "difference" if meta else "compact",
            "old_bytes": old_bytes, "new_bytes": new_bytes, "records": len(records)}


def main(argv: Iterable[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folders", type=Path, nargs="+", help="run folders (each holding episodes.jsonl)")
    parser.add_argument("--source", type=Path, help="the source run of every folder given (default: from ../command.txt)")
    parser.add_argument("--whole", action="store_true", help="store whole records (undo the difference form)")
    parser.add_argument("--dry-run", action="store_true", help="check and print sizes; change nothing")
    args = parser.parse_args(list(argv) if argv is not None else None)
    if args.source is not None and args.whole:
        parser.error("--source and --whole contradict each other")
    total_old = total_new = 0
    for folder in args.folders:
        if not folder.is_dir():
            parser.error(f"{folder} is not a folder")
        try:
            done = convert(folder, source=args.source, whole=args.whole, dry_run=args.dry_run)
        except CoToGraspError as error:
            print(f"convert_records.py: error: {error}", file=sys.stderr)
            return 1
        total_old += done["old_bytes"]
        total_new += done["new_bytes"]
        print(f"{done['folder']}: {done['form']}, {done['records']} records, "
              f"{done['old_bytes']:,} -> {done['new_bytes']:,} bytes", flush=True)
    print(f"total: {total_old:,} -> {total_new:,} bytes{' (dry run)' if args.dry_run else ''}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
