"""Episode record files on disk: the two layouts, and re-scorings stored as differences.

A run folder holds its episode records (:mod:`cotograsp_gym.records`) in one of two layouts
(``docs/results.md`` describes both):

- **plain** (``episodes.jsonl``, the layout of every run made before this module): one JSON
  object per line, appended and flushed unit by unit. A line cut by a killed run is skipped
  and counted by the lenient readers.
- **compact** (``episodes.jsonl.gz``, what the harness writes now): the same JSON lines,
  gzip-compressed, one gzip *member* per unit of work, appended and ``fsync``'d as each unit
  finishes. A gzip file may hold any number of members back to back (RFC 1952, Sec. 2.2), so
  ``gzip -dc episodes.jsonl.gz`` prints the plain file. A crash mid-write leaves at most a
  *torn last member*: it is reported like a cut line, and ``--resume`` truncates it and runs
  that unit again. A member before the last that does not decompress (or a complete member
  whose text is not JSON) is damage, not a crash: an error naming the file and byte offset.

The values are the JSON text of today's records, so every float reads back exactly
(``json`` writes the shortest text that round-trips a float64). Why gzip'd JSON Lines and
not Parquet: pyarrow is not a core dependency (the core install scores grasps with numpy
and MuJoCo alone) and this module needs only the standard library; a Parquet file cannot be
appended unit by unit (a crash-safe append would need one file per unit, and a reader of
many small files); and float32 grasp columns would change the records' values (a grasp
read back would no longer be the grasp that was scored). Gzip'd text is about 4x smaller than
the plain file (``docs/results.md`` has the measured sizes).

**Re-scorings stored once.** A re-scoring (``benchmarks/rescoring/rescore.py``) scores a run's grasps
again under another protocol: its records repeat the source's grasp and request fields. A
re-scoring folder with a ``rescored_from.json`` stores, per record, only ``episode_key`` and
the fields whose value differs from the source record with that key (a field the re-scored
record lacks is listed under :data:`ABSENT`). ``rescored_from.json`` names the source folder
(relative to a root: the repository when both are in it) and a digest of the source's
records (:func:`records_digest`: of the values, not the file, so converting the source to
the compact layout keeps the pair valid). Readers join the two back (:func:`join_rescored`)
and refuse a join whose source is missing or whose records changed.
"""

from __future__ import annotations

import gzip
import hashlib
import json
import os
import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cotograsp_gym.errors import CoToGraspError

PLAIN = "episodes.jsonl"
COMPACT = "episodes.jsonl.gz"
RESCORED_FROM = "rescored_from.json"
ABSENT = "_absent_fields"  # diff form: the fields of the source record the re-scoring lacks
DIFF_LAYOUT = "rescored-diff-1"  # rescored_from.json's "layout": the form described above
_GZIP_MAGIC = b"\x1f\x8b\x08"  # RFC 1952, Sec. 2.3.1: ID1 ID2 and CM = 8 (deflate)
# gzip.compress level of a written member: 6, zlib's default. Measured on
# results/reference/acceptance/episodes.jsonl (9.34 MB, one member): level 6 gives 2.19 MB
# (4.26x), level 9 2.15 MB (4.34x) for 1.5x the time (1.44 s vs 2.17 s, load 5 on 2 cores).
COMPRESS_LEVEL = 6


class RecordFileError(CoToGraspError):
    """A records file that cannot be read as written (names the file and where)."""


# ------------------------------------------------------------------------- which file


def records_file(path: str | Path) -> Path:
    """The records file of a run folder, or of the path of one (``.../episodes.jsonl`` that
    is stored as ``.../episodes.jsonl.gz`` resolves to the latter). A path that names no
    existing file comes back as given (a folder: its plain file name), so that callers keep
    reading "a missing file is no records".

    Raises:
        RecordFileError: a folder holding both layouts (which one is the run is unclear).
    """
    path = Path(path)
    if path.is_dir():
        folder = path
    elif path.name in (PLAIN, COMPACT):
        folder = path.parent
    else:
        return path  # some other file name: read as given (its suffix says its layout)
    plain, compact = folder / PLAIN, folder / COMPACT
    if plain.is_file() and compact.is_file():
        raise RecordFileError(
            f"{folder} holds both {PLAIN} and {COMPACT}: one run folder has one layout; "
            f"keep the one that is whole (benchmarks/harness/convert_records.py deletes the plain file "
            f"only after checking the compact one)"
        )
    if compact.is_file():
        return compact
    if plain.is_file() or path.is_dir() or path.name == PLAIN:
        return plain
    return path


def is_compact(path: Path) -> bool:
    return Path(path).name.endswith(".gz")


# ------------------------------------------------------------------------- reading lines


@dataclass
class Line:
    """One line of a records file. ``where``: ``path:LINE`` (plain) or ``path: member at byte
    OFFSET, line K`` (compact), for error messages."""

    text: str
    where: str
    line_number: int | None = None  # plain layout only


@dataclass
class FileLines:
    """The lines of a records file (:func:`read_lines`).

    Attributes:
        path: the file read.
        lines: its non-blank lines, in file order.
        torn_at: compact layout: byte offset of a torn last member (dropped), else None.
        whole_bytes: compact layout: the length of the whole members (a resume truncates the
            file to it); plain: None.
    """

    path: Path
    lines: list[Line] = field(default_factory=list)
    torn_at: int | None = None
    whole_bytes: int | None = None


def _members(data: bytes, path: Path) -> tuple[list[tuple[int, bytes]], int | None]:
    """(offset, text) of each whole gzip member of ``data`` and the offset of a torn last one."""
    members, offset, view = [], 0, memoryview(data)
    while offset < len(data):
        head = bytes(view[offset:offset + 3])
        if head != _GZIP_MAGIC:
            if len(head) < 3 and _GZIP_MAGIC.startswith(head):
                return members, offset  # the first bytes of a member: torn by a crash
            raise RecordFileError(
                f"{path}: damaged at byte {offset}: not the start of a gzip member "
                f"(the file is not a compact records file, or bytes were changed)"
            )
        decoder = zlib.decompressobj(wbits=31)  # 31: a gzip header and trailer (zlib docs)
        try:
            text = decoder.decompress(view[offset:])
            text += decoder.flush()
        except zlib.error as error:
            if _GZIP_MAGIC in data[offset + 1:]:
                raise RecordFileError(
                    f"{path}: damaged gzip member at byte {offset} ({error}); the members after "
                    "it cannot be trusted: restore the file or re-run the run into a new folder"
                ) from None
            return members, offset  # the last bytes of the file: a write cut by a crash
        if not decoder.eof:
            return members, offset  # the member ends before its trailer: torn by a crash
        members.append((offset, text))
        offset = len(data) - len(decoder.unused_data)
    return members, None


def read_lines(path: str | Path) -> FileLines:
    """The non-blank lines of a records file of either layout (a missing file has none).

    Raises:
        RecordFileError: a compact file with a damaged member before its last, a complete
            member that is not UTF-8 text, or a folder with both layouts.
    """
    path = records_file(path)
    found = FileLines(path=path)
    if not path.is_file():
        return found
    if not is_compact(path):
        with path.open(encoding="utf-8") as handle:
            for number, text in enumerate(handle, start=1):
                if text.strip():
                    found.lines.append(Line(text.strip(), f"{path}:{number}", number))
        return found
    data = path.read_bytes()
    members, found.torn_at = _members(data, path)
    found.whole_bytes = len(data) if found.torn_at is None else found.torn_at
    for offset, raw in members:
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as error:
            raise RecordFileError(f"{path}: member at byte {offset} is not UTF-8 text ({error})") from None
        for k, line in enumerate(text.splitlines(), start=1):
            if line.strip():
                found.lines.append(Line(line.strip(), f"{path}: member at byte {offset}, line {k}"))
    return found


@dataclass
class Parsed:
    """The JSON values of a records file (:func:`parse`).

    Attributes:
        path: the file read.
        values: (where, value) of each line that is JSON, in file order.
        cut_lines: lines that are not JSON (plain layout: a line cut by a kill) plus 1 for a
            torn last member (compact layout).
        torn_at: compact layout: the byte offset of the torn last member, else None.
        whole_bytes: compact layout: the length of the whole members.
    """

    path: Path
    values: list[tuple[str, Any]] = field(default_factory=list)
    cut_lines: int = 0
    torn_at: int | None = None
    whole_bytes: int | None = None


def parse(path: str | Path, *, strict: bool = False) -> Parsed:
    """The JSON values of a records file of either layout.

    Lenient (default): a plain line that is not JSON and a torn last member are counted in
    ``cut_lines``. ``strict``: both are errors. In the compact layout a line of a whole member
    that is not JSON is always an error (a crash cannot produce one).

    Raises:
        RecordFileError: ``<where>: <what is wrong>``.
    """
    lines = read_lines(path)
    out = Parsed(path=lines.path, torn_at=lines.torn_at, whole_bytes=lines.whole_bytes)
    if lines.torn_at is not None:
        if strict:
            raise RecordFileError(
                f"{lines.path}: the last gzip member (at byte {lines.torn_at}) is torn (a write cut "
                "by a killed run): resume the run (--resume runs that unit again)"
            )
        out.cut_lines += 1
    compact = is_compact(lines.path)
    for line in lines.lines:
        try:
            out.values.append((line.where, json.loads(line.text)))
        except json.JSONDecodeError as error:
            if strict or compact:
                raise RecordFileError(
                    f"{line.where}: not JSON ({error.msg}, column {error.colno})"
                    + ("; a line cut by a killed run: resume the run or remove the line" if not compact else
                       "; a whole gzip member holds text that is not JSON: the file was damaged")
                ) from None
            out.cut_lines += 1
    return out


# ------------------------------------------------------------------------- writing


def record_line(record: Mapping[str, Any], *, sort_keys: bool = True) -> str:
    """A record as one line of JSON text (the harness sorts keys; a re-scoring keeps its
    source's order)."""
    return json.dumps(record, sort_keys=sort_keys) + "\n"


def append_member(path: str | Path, lines: Iterable[str]) -> int:
    """Append ``lines`` (each ending in a newline) to the compact file ``path`` as one gzip
    member and ``fsync`` it; returns the bytes written (0 and nothing written for no lines).
    A new file's folder is ``fsync``'d too, so that the file's name survives a crash."""
    text = "".join(lines)
    if not text:
        return 0
    path = Path(path)
    new = not path.exists()
    member = gzip.compress(text.encode("utf-8"), compresslevel=COMPRESS_LEVEL, mtime=0)
    with open(path, "ab") as sink:
        sink.write(member)
        sink.flush()
        os.fsync(sink.fileno())
    if new:
        _fsync_folder(path.parent)
    return len(member)


def _fsync_folder(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # pragma: no cover - a platform that cannot open a folder
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - a file system that cannot sync a folder
        pass
    finally:
        os.close(fd)


def drop_torn_member(path: str | Path) -> int | None:
    """Truncate a compact file to its whole members (a resume, before it appends); returns the
    offset of the torn member dropped, or None when there was none."""
    lines = read_lines(path)
    if lines.torn_at is None:
        return None
    with open(lines.path, "r+b") as handle:
        handle.truncate(lines.torn_at)
        handle.flush()
        os.fsync(handle.fileno())
    return lines.torn_at


def write_records(path: str | Path, records: Sequence[Mapping[str, Any]], *, sort_keys: bool = True,
                  unit_of=None) -> None:
    """Write ``records`` to a new compact file (an existing one is replaced), one member per
    run of consecutive records of the same unit (``unit_of(record)``; default: planner,
    hand, object, the harness's unit)."""
    path = Path(path)
    unit_of = unit_of or (lambda r: (r.get("planner"), r.get("hand"), r.get("object")))
    partial = path.with_name(path.name + ".partial")
    partial.unlink(missing_ok=True)
    group: list[str] = []
    last = object()
    for record in records:
        unit = unit_of(record)
        if group and unit != last:
            append_member(partial, group)
            group = []
        group.append(record_line(record, sort_keys=sort_keys))
        last = unit
    append_member(partial, group)
    if not partial.exists():
        partial.write_bytes(b"")
    os.replace(partial, path)
    _fsync_folder(path.parent)


# ------------------------------------------------------------------------- re-scorings


def canonical_line(record: Mapping[str, Any]) -> str:
    """A record's layout-independent text: keys sorted, no spaces."""
    return json.dumps(record, sort_keys=True, separators=(",", ":"))


def records_digest(records: Iterable[Mapping[str, Any]]) -> str:
    """sha256 of the records' values in file order (:func:`canonical_line`, one per line):
    the same for a run in either layout."""
    digest = hashlib.sha256()
    for record in records:
        digest.update(canonical_line(record).encode("utf-8") + b"\n")
    return digest.hexdigest()


def difference(record: Mapping[str, Any], source: Mapping[str, Any]) -> dict[str, Any]:
    """``record`` as the diff form stores it against ``source`` (same ``episode_key``): the
    key, each field whose value differs or that ``source`` lacks, and :data:`ABSENT` (sorted)
    for the fields of ``source`` that ``record`` lacks. Values compare as their JSON text, so
    ``1`` and ``1.0`` (or ``True``) are different values."""
    out: dict[str, Any] = {"episode_key": record["episode_key"]}
    for key, value in record.items():
        if key == "episode_key":
            continue
        if key not in source or json.dumps(source[key], sort_keys=True) != json.dumps(value, sort_keys=True):
            out[key] = value
    absent = sorted(set(source) - set(record))
    if absent:
        out[ABSENT] = absent
    return out


def joined(diff: Mapping[str, Any], source: Mapping[str, Any]) -> dict[str, Any]:
    """The re-scored record ``diff`` stands for: the source record's fields (in its order),
    those of ``diff`` over them, then the fields only ``diff`` has."""
    absent = set(diff.get(ABSENT, ()))
    out = {k: v for k, v in source.items() if k not in absent}
    for key, value in diff.items():
        if key != ABSENT:
            out[key] = value
    return out


@dataclass(frozen=True)
class RescoredFrom:
    """A re-scoring folder's ``rescored_from.json``.

    Attributes:
        source: the source run (its folder, or its records file), relative to the root.
        folder: this re-scoring folder, relative to the same root (how a reader finds the root).
        source_records: the number of records of the source.
        source_sha256: :func:`records_digest` of the source's records.
    """

    source: str
    folder: str
    source_records: int
    source_sha256: str

    def to_json(self) -> dict[str, Any]:
        return {
            "layout": DIFF_LAYOUT,
            "about": "records here store episode_key and the fields that differ from the source "
                     "record with that key; readers join them (cotograsp_gym.record_files)",
            "source": self.source,
            "folder": self.folder,
            "source_records": self.source_records,
            "source_sha256": self.source_sha256,
        }


def root_for(folder: Path, source: Path, repository: Path | None = None) -> Path:
    """The root that ``rescored_from.json`` paths are relative to: ``repository`` when it holds
    both folders, else the folders' deepest common ancestor."""
    folder, source = Path(folder).resolve(), Path(source).resolve()
    if repository is not None:
        repository = Path(repository).resolve()
        if folder.is_relative_to(repository) and source.is_relative_to(repository):
            return repository
    return Path(os.path.commonpath([folder, source]))


def write_rescored_from(folder: Path, source: Path, *, repository: Path | None = None) -> RescoredFrom:
    """Write ``folder/rescored_from.json`` naming ``source`` (a run folder or its records file)
    and the digest of its records as they are now; returns it."""
    meta = make_rescored_from(folder, source, repository=repository)
    save_rescored_from(folder, meta)
    return meta


def save_rescored_from(folder: Path, meta: RescoredFrom) -> None:
    text = json.dumps(meta.to_json(), indent=2) + "\n"
    (Path(folder) / RESCORED_FROM).write_text(text, encoding="utf-8")


def make_rescored_from(folder: Path, source: Path, *, repository: Path | None = None) -> RescoredFrom:
    """The ``rescored_from.json`` of re-scoring ``folder`` against ``source`` as it is now."""
    folder, source = Path(folder), Path(source)
    records = source_records(source)
    root = root_for(folder, source, repository)
    if source.name in (PLAIN, COMPACT):
        source = source.parent  # the folder: still valid once its file changes layout
    meta = RescoredFrom(
        source=source.resolve().relative_to(root).as_posix(),
        folder=folder.resolve().relative_to(root).as_posix(),
        source_records=len(records),
        source_sha256=records_digest(records),
    )
    return meta


def read_rescored_from(folder: str | Path) -> RescoredFrom | None:
    """``folder/rescored_from.json``, or None when the folder stores whole records.

    Raises:
        RecordFileError: a file that is not a ``rescored_from.json`` of this layout.
    """
    path = Path(folder) / RESCORED_FROM
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        if data.get("layout") != DIFF_LAYOUT:
            raise ValueError(f"layout {data.get('layout')!r}, expected {DIFF_LAYOUT!r}")
        return RescoredFrom(str(data["source"]), str(data["folder"]), int(data["source_records"]),
                            str(data["source_sha256"]))
    except (ValueError, KeyError, TypeError, AttributeError) as error:
        raise RecordFileError(f"{path}: not a readable {RESCORED_FROM} ({error})") from None


_SOURCE_CACHE: dict[tuple, list[dict[str, Any]]] = {}


def source_records(source: str | Path) -> list[dict[str, Any]]:
    """The records of a source run (lenient: the records with an ``episode_key``; joined
    when the source is itself a re-scoring), cached per file state."""
    path = records_file(source)
    if not path.is_file():
        raise RecordFileError(f"{path}: the source records of a re-scoring are missing")
    stat = path.stat()
    key = (str(path.resolve()), stat.st_mtime_ns, stat.st_size)
    if key not in _SOURCE_CACHE:
        parsed = parse(path)
        records = [v for _, v in parsed.values if isinstance(v, dict) and isinstance(v.get("episode_key"), str)]
        _SOURCE_CACHE.clear()  # one source at a time: a source of 10 MB is ~100 MB of dicts
        _SOURCE_CACHE[key] = join_rescored(path.parent, records)
    return _SOURCE_CACHE[key]


def source_path(folder: str | Path, meta: RescoredFrom) -> Path:
    """The source that ``meta`` (of re-scoring ``folder``) names, found from the folder."""
    folder = Path(folder).resolve()
    parts = Path(meta.folder).parts
    if tuple(folder.parts[len(folder.parts) - len(parts):]) != tuple(parts) or len(parts) >= len(folder.parts):
        raise RecordFileError(
            f"{folder / RESCORED_FROM}: it was written for folder {meta.folder!r} (relative to its root) "
            f"but lies in {folder}: a re-scoring folder moves with its source, or is converted back "
            "to whole records first (benchmarks/harness/convert_records.py --whole)"
        )
    root = Path(*folder.parts[: len(folder.parts) - len(parts)])
    return root / meta.source


def join_rescored(folder: str | Path, records: list[dict[str, Any]],
                  meta: RescoredFrom | None = None) -> list[dict[str, Any]]:
    """The whole records of a re-scoring folder stored as differences (others: ``records``).
    ``meta``: its ``rescored_from.json`` (default: read from ``folder``; the converter passes
    the one it is about to write, to check the join before it writes it).

    Raises:
        RecordFileError: the source is missing, its records changed since the re-scoring was
            stored (digest), or a record's key is not in the source.
    """
    folder = Path(folder)
    meta = meta or read_rescored_from(folder)
    if meta is None:
        return records
    source = source_path(folder, meta)
    if not records_file(source).is_file():
        raise RecordFileError(
            f"{folder}: its records are stored as differences from {meta.source}, which is missing "
            f"({records_file(source)}): restore that run folder to read this one"
        )
    base = source_records(source)
    digest = records_digest(base)
    if digest != meta.source_sha256 or len(base) != meta.source_records:
        raise RecordFileError(
            f"{folder}: its records are stored as differences from {meta.source}, whose records "
            f"changed since ({len(base)} records, sha256 {digest[:12]}..., expected "
            f"{meta.source_records} records, {meta.source_sha256[:12]}...): the join would give other "
            "records; restore the source as it was, or re-score it into a new folder"
        )
    by_key = {r["episode_key"]: r for r in base}
    out = []
    for record in records:
        key = record.get("episode_key")
        if key not in by_key:
            raise RecordFileError(f"{folder}: record {key!r} is not in its source {meta.source}")
        out.append(joined(record, by_key[key]))
    return out
