"""The run folder of ``benchmarks/run.py``: its records, its lock and what a resume may change.

The records are ``episodes.jsonl.gz`` (the compact layout the harness writes) or
``episodes.jsonl`` (the plain layout of older runs); a re-scoring folder may store them as
differences from its source run. :mod:`cotograsp_gym.record_files` reads and writes both
layouts and joins re-scorings; every reader here accepts either, given the folder or the
path of either file name.

- :func:`read_records_strict` reads it strictly for the reproduction report: the first line
  that is not a valid record is an error naming the file and the line (or byte offset).
- :func:`read_episode_file` reads the records and keeps only records (JSON objects
  with a string ``episode_key``); a line cut by a kill (a torn last gzip member) and a line
  that is JSON but not a record (``{"note": 1}``, ``null``, ``[1]``) are skipped and counted,
  never fatal; a damaged compact file is an error naming its byte offset.
- :class:`RunFolderLock` is an advisory lock (``run.lock``, holding the owner's pid, host and
  start time) so that two runs, or two resumes, never write one folder at once. The lock is
  an ``flock`` on the file: the system releases it when its process dies, however it dies,
  so a killed run never leaves a lock that blocks its resume.
- :func:`check_resume` refuses a resume whose arguments change what the records on file
  mean (another seed, protocol, set of topologies, ...), naming the argument; only
  :data:`FREE_ARGUMENTS` (how the run is executed, not what it computes) may differ.
- :func:`unique` drops repeated names of a comma list (``--objects a,a``) with a note, so that
  an episode key is never planned twice.
"""

from __future__ import annotations

import json
import os
import socket
import sys
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from cotograsp_gym import record_files
from cotograsp_gym.errors import CoToGraspError
from cotograsp_gym.record_files import COMPACT, RecordFileError, records_file
from cotograsp_gym.records import FIELD_NAMES

EPISODES = "episodes.jsonl"  # the plain layout's file name (records_file finds either)
MANIFEST = "manifest.json"
LOCK = "run.lock"
# Arguments that say how a run is executed, not what its records hold: a resume may change
# them. Every other argument of the manifest must be the same.
FREE_ARGUMENTS = frozenset({"workers", "backend", "resume", "no_report", "out"})
# Arguments whose resolved form is compared instead (``--planners all`` and the explicit list
# of every planner mean the same run; ``--quick`` only sets defaults of the others).
RESOLVED_BY = {
    "planners": "planner_names",
    "hands": "hand_ids",
    "objects": "object_ids",
    "topologies": "topology_ids",
    "quick": None,
}


class RunFolderError(CoToGraspError):
    """A run folder that cannot be written or resumed as asked."""


class RunFolderBusyError(RunFolderError):
    """Another process holds the run folder's lock."""


class ResumeMismatchError(RunFolderError):
    """A resume whose arguments differ from the run on file in what its records mean."""


# ------------------------------------------------------------------------- records


@dataclass
class EpisodeFile:
    """What :func:`read_episode_file` found.

    Attributes:
        records: the records, in file order (a re-scoring stored as differences: joined).
        cut_lines: lines that are not JSON (a line cut by a killed run; a torn last gzip
            member counts as one).
        not_records: lines that are JSON but not a record (no string ``episode_key``).
        path: the file read (``episodes.jsonl.gz`` or ``episodes.jsonl``).
        torn_at: compact layout: the byte offset of a torn last member, else None.
    """

    records: list[dict[str, Any]] = field(default_factory=list)
    cut_lines: int = 0
    not_records: int = 0
    path: Path | None = None
    torn_at: int | None = None

    @property
    def skipped(self) -> int:
        return self.cut_lines + self.not_records

    def skipped_message(self, path: Path) -> str:
        return (
            f"{path}: skipped {self.skipped} line(s) that are not episode records "
            f"({self.cut_lines} not JSON"
            + (f", a torn last gzip member at byte {self.torn_at} among them" if self.torn_at is not None else "")
            + f", {self.not_records} JSON without an episode_key)"
        )


def is_record(value: Any) -> bool:
    """An episode record: a JSON object with a non-empty string ``episode_key``."""
    return isinstance(value, dict) and isinstance(value.get("episode_key"), str) and bool(value["episode_key"])


def read_episode_file(path: Path) -> EpisodeFile:
    """The records of a run folder's records file (either layout; ``path`` is the folder or
    the file), skipping (and counting) every line that is not one.

    Raises:
        RecordFileError: a damaged compact file (names the byte offset), both layouts in one
            folder, or a re-scoring whose source is missing or changed.
    """
    parsed = record_files.parse(path)
    found = EpisodeFile(cut_lines=parsed.cut_lines, path=parsed.path, torn_at=parsed.torn_at)
    for _, value in parsed.values:
        if is_record(value):
            found.records.append(value)
        else:
            found.not_records += 1
    found.records = record_files.join_rescored(parsed.path.parent, found.records)
    return found


def writer_path(out: Path) -> Path:
    """The records file a run appends to in ``out``: ``episodes.jsonl`` of an older run that
    is being resumed (a folder keeps one layout), else ``episodes.jsonl.gz``."""
    plain = Path(out) / EPISODES
    return plain if plain.is_file() and not (Path(out) / COMPACT).is_file() else Path(out) / COMPACT


def tidy_for_resume(path: Path, found: EpisodeFile) -> None:
    """Make the records file ``path`` hold only its records before a resume appends (``found``:
    what :func:`read_episode_file` read of it): a torn last gzip member is truncated (its unit
    runs again); a line that is not a record (either layout) or a cut plain line makes the
    file be rewritten with the records only, as stored (a re-scoring's differences stay
    differences)."""
    if not path.is_file() or not (found.skipped or found.torn_at is not None):
        return
    if found.not_records or path.name != COMPACT:
        stored = [value for _, value in record_files.parse(path).values if is_record(value)]
        if path.name == COMPACT:
            record_files.write_records(path, stored, sort_keys=False)
        else:
            path.write_text("".join(record_files.record_line(r, sort_keys=False) for r in stored))
    else:
        record_files.drop_torn_member(path)


def append_unit(path: Path, records: Iterable[Mapping[str, Any]], *, sort_keys: bool = True) -> None:
    """Append one unit's records to ``path``: one fsync'd gzip member (compact layout) or
    flushed lines (plain layout, an older run being resumed)."""
    lines = [record_files.record_line(r, sort_keys=sort_keys) for r in records]
    if path.name.endswith(".gz"):
        record_files.append_member(path, lines)
    else:
        with open(path, "a", encoding="utf-8") as sink:
            sink.write("".join(lines))
            sink.flush()
            os.fsync(sink.fileno())


def open_out(out: Path, resume: bool) -> Path:
    """Make the run folder ``out``; one that holds anything needs ``resume`` (else exit)."""
    if out.exists() and any(out.iterdir()) and not resume:
        raise SystemExit(f"{out} exists and is not empty: pass --resume to continue it or choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    return out


def read_records(path: Path) -> list[dict[str, Any]]:
    """Complete records of an episodes file; cut lines and non-record lines are dropped."""
    return read_episode_file(path).records


# ------------------------------------------------------------------------- lock


def _owner() -> dict[str, Any]:
    return {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "started_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


def _read_owner(path: Path) -> str:
    try:
        owner = json.loads(path.read_text())
        return f"process {owner['pid']} on {owner['host']} (since {owner['started_utc']})"
    except (OSError, ValueError, KeyError, TypeError):
        return "another process"


class RunFolderLock:
    """Exclusive advisory lock of a run folder, as a context manager.

    Raises :class:`RunFolderBusyError` naming the owner if another process holds it.
    """

    def __init__(self, folder: Path):
        self.path = Path(folder) / LOCK
        self._fd: int | None = None

    def acquire(self) -> RunFolderLock:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX: exclusive creation only
            return self._acquire_exclusive_create()
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                raise RunFolderBusyError(self._busy_message()) from None
            try:  # the holder before us may have removed the file: lock the one on disk
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, (json.dumps(_owner()) + "\n").encode())
        os.fsync(fd)
        self._fd = fd
        return self

    def _acquire_exclusive_create(self) -> RunFolderLock:  # pragma: no cover - not POSIX
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            raise RunFolderBusyError(
                self._busy_message() + f"; if that process is gone, delete {self.path}"
            ) from None
        os.write(fd, (json.dumps(_owner()) + "\n").encode())
        self._fd = fd
        return self

    def _busy_message(self) -> str:
        return (
            f"{self.path.parent} is being written by {_read_owner(self.path)}: "
            "wait for that run to finish (two writers would run the same episodes twice)"
        )

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            self.path.unlink(missing_ok=True)  # while still locked: no one else holds this file
        finally:
            os.close(self._fd)  # closing drops the flock
            self._fd = None

    def __enter__(self) -> RunFolderLock:
        return self.acquire()

    def __exit__(self, *_exc) -> None:
        self.release()


# ------------------------------------------------------------------------- resume


def _comparable(value: Any) -> Any:
    """A value as the manifest stores it (JSON, paths as strings)."""
    return json.loads(json.dumps(value, default=str))


def meaningful_arguments(args: Mapping[str, Any]) -> dict[str, Any]:
    """The arguments that decide what a run's records mean, resolved and JSON-comparable."""
    out = {}
    for name, value in args.items():
        if name in FREE_ARGUMENTS or name in RESOLVED_BY or name.startswith("skipped_"):
            continue
        out[name] = _comparable(value)
    return out


def _free_options() -> str:
    return ", ".join(sorted(_option(a) for a in FREE_ARGUMENTS - {"out", "resume"}))


def _option(name: str) -> str:
    for raw, resolved in RESOLVED_BY.items():
        if resolved == name:
            name = raw
    return "--" + name.replace("_", "-")


def check_resume(
    folder: Path,
    args: Mapping[str, Any],
    records: Iterable[Mapping[str, Any]],
    seed_of: Callable[[str], int],
) -> None:
    """Refuse to resume ``folder`` with arguments that change what its records mean.

    Compares the manifest's arguments (when there is one) with ``args`` and every record on
    file with the run being resumed: its protocol and its seed (``seed_of(episode_key)``,
    the seed this run would give that episode).

    Raises:
        ResumeMismatchError: naming the differing argument, its value on file and now.
    """
    manifest_path = Path(folder) / MANIFEST
    if manifest_path.is_file():
        try:
            before = json.loads(manifest_path.read_text())["args"]
            if not isinstance(before, dict):
                raise TypeError(type(before).__name__)
        except (ValueError, KeyError, TypeError) as error:
            raise ResumeMismatchError(
                f"{manifest_path} is unreadable ({error}), so the run on file cannot be "
                "checked against this resume; start a new run folder"
            ) from None
        then, now = meaningful_arguments(before), meaningful_arguments(args)
        for name in sorted(set(then) | set(now)):
            if then.get(name) != now.get(name):
                raise ResumeMismatchError(
                    f"cannot resume {folder}: {_option(name)} was {then.get(name)!r} for the "
                    f"records on file and is {now.get(name)!r} now; resume with the same "
                    f"arguments (only {_free_options()} may change) or start a new run folder"
                )
    protocol = args.get("protocol")
    for record in records:
        key = record["episode_key"]
        if "protocol" in record and record["protocol"] != protocol:
            raise ResumeMismatchError(
                f"cannot resume {folder}: --protocol was {record['protocol']!r} for record "
                f"{key!r} and is {protocol!r} now"
            )
        if "seed" in record and record["seed"] != seed_of(key):
            raise ResumeMismatchError(
                f"cannot resume {folder}: record {key!r} has episode seed {record['seed']} but "
                f"this run gives it {seed_of(key)}, so --seed differs from the run on file "
                f"(now {args.get('seed')!r})"
            )


# ------------------------------------------------------------------------- arguments


def unique(names: Iterable[str], option: str) -> list[str]:
    """``names`` without repeats (first kept), with a note on stderr naming each repeat."""
    seen: dict[str, None] = {}
    for name in names:
        if name in seen:
            print(f"{option}: {name!r} is given more than once; it is run once", file=sys.stderr)
        seen[name] = None
    return list(seen)


# ------------------------------------------------------------------------- strict reading

# Field -> the JSON types a record may hold there (None: null allowed).
FIELD_TYPES: dict[str, tuple[type, ...]] = {
    "episode_key": (str,),
    "planner": (str,),
    "hand": (str,),
    "object": (str,),
    "status": (str,),
    "protocol": (str, type(None)),
    "requested_topology": (str, type(None)),
    "is_success": (bool,),
    "topology_match": (bool,),
    "topology_label": (str,),
    "topology_ties": (list, type(None)),
    "achieved_zones": (list, type(None)),
    "object_convexity": (int, float, type(None)),
    "tversky": (int, float, type(None)),
    "grasp": (dict, type(None)),
}
REQUIRED = ("episode_key", "planner", "hand", "object")


class ResultsFileError(CoToGraspError):
    """A results file that cannot be read as episode records (names the file and line)."""


def read_records_strict(path: str | Path) -> list[dict[str, Any]]:
    """The records of a run folder (either layout; ``path`` is the folder or the file),
    checked (blank lines are skipped): the strict reader of the reproduction report and the
    gallery (:func:`read_episode_file` skips and counts what this one refuses). A re-scoring
    stored as differences is joined to its source first.

    Raises:
        ResultsFileError: ``<path>:<line>: <what is wrong>`` (compact layout: ``<path>: member
            at byte <offset>, line <k>: ...``) for a missing file, a line that is not JSON (a
            torn last member), not an object, lacks a required field or has a field of the
            wrong type; a re-scoring whose source is missing or changed.
    """
    path = Path(path)
    if not records_file(path).is_file():
        raise ResultsFileError(f"{path}: no such results file (neither {EPISODES} nor {COMPACT})")
    try:
        parsed = record_files.parse(path, strict=True)
        values = [(where, record) for where, record in parsed.values]
        dicts = [record for _, record in values if isinstance(record, dict)]
        if len(dicts) == len(values) and all("episode_key" in r for r in dicts):
            joined = iter(record_files.join_rescored(parsed.path.parent, dicts))
            values = [(where, next(joined)) for where, _ in values]
        elif record_files.read_rescored_from(parsed.path.parent) is not None:
            bad = next(where for where, r in values if not isinstance(r, dict) or "episode_key" not in r)
            raise ResultsFileError(f"{bad}: not a record of a re-scoring (no episode_key to join on)")
    except RecordFileError as error:
        raise ResultsFileError(str(error)) from None
    records = []
    for where, record in values:
        if not isinstance(record, dict):
            raise ResultsFileError(f"{where}: not an episode record (a JSON {type(record).__name__})")
        missing = [k for k in REQUIRED if k not in record]
        if missing:
            raise ResultsFileError(f"{where}: record lacks {missing}")
        for key, types in FIELD_TYPES.items():
            if key in record and not isinstance(record[key], types):
                raise ResultsFileError(
                    f"{where}: field {key!r} is {record[key]!r}, expected "
                    f"{' or '.join('null' if t is type(None) else t.__name__ for t in types)}"
                )
        unknown = sorted(set(record) - set(FIELD_NAMES))
        if unknown:
            raise ResultsFileError(f"{where}: unknown fields {unknown} (not an episode record)")
        records.append(record)
    return records
