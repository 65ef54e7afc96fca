"""Episode record files: the compact layout (gzip members), the plain one, torn and damaged
files, and re-scorings stored as differences from their source (cotograsp_gym.record_files)."""

from __future__ import annotations

import gzip
import json
import shutil
from pathlib import Path

import pytest

from cotograsp_gym import record_files
from cotograsp_gym.benchmarks.harness import convert_records, run_folder
from cotograsp_gym.benchmarks import report
from cotograsp_gym.record_files import COMPACT, PLAIN, RESCORED_FROM, RecordFileError
from cotograsp_gym.records import EpisodeRecord

# floats whose shortest round-trip text is long, or that are near the ends of float64
AWKWARD = [0.1 + 0.2, 1e-17, 2.5e-308, 1.7976931348623157e308, -0.0, 1 / 3]


def make_records(planner: str = "p", n_objects: int = 3, per_object: int = 2) -> list[dict]:
    """Whole records of units (planner, hand, object), ``per_object`` each, with awkward floats."""
    out = []
    for o in range(n_objects):
        for a in range(per_object):
            i = o * per_object + a
            record = EpisodeRecord(
                episode_key=f"{planner}|shadow|obj{o}|m3|{a}", planner=planner, hand="shadow", object=f"obj{o}",
                requested_topology="m3", attempt=a, seed=i, protocol="paper", n_templates=21,
                grasp={"rotation": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                       "translation_m": [AWKWARD[i % len(AWKWARD)], 0.02, -0.03],
                       "joint_angles_rad": [AWKWARD[(i + k) % len(AWKWARD)] for k in range(4)]},
                displacement_m=AWKWARD[(i + 1) % len(AWKWARD)], is_success=i % 2 == 0,
            ).to_json_dict()
            out.append(record)
    return out


def write_members(path: Path, records: list[dict]) -> list[int]:
    """One member per unit, as the harness appends them; returns each member's offset."""
    offsets = []
    for o in sorted({r["object"] for r in records}):
        offsets.append(path.stat().st_size if path.exists() else 0)
        run_folder.append_unit(path, [r for r in records if r["object"] == o])
    return offsets


# ------------------------------------------------------------------ the two layouts


def test_compact_layout_reads_back_the_same_values_and_is_plain_text_gzipped(tmp_path):
    records = make_records()
    offsets = write_members(tmp_path / COMPACT, records)
    assert len(offsets) == 3 and offsets[0] == 0 < offsets[1] < offsets[2]
    found = run_folder.read_episode_file(tmp_path)
    assert found.records == records and found.skipped == 0 and found.torn_at is None
    # the same floats, bit for bit (json writes the shortest round-trip text)
    assert [r["grasp"]["joint_angles_rad"] for r in found.records] == [r["grasp"]["joint_angles_rad"] for r in records]
    assert json.dumps(found.records, sort_keys=True) == json.dumps(records, sort_keys=True)
    # every member is plain JSON Lines once decompressed (gzip -dc reads the whole file)
    text = gzip.decompress((tmp_path / COMPACT).read_bytes()).decode()
    assert text == "".join(json.dumps(r, sort_keys=True) + "\n" for r in records)
    # every reader accepts the folder, the plain name (which finds the .gz) and the .gz name
    assert run_folder.read_records(tmp_path / PLAIN) == records
    assert run_folder.read_records_strict(tmp_path / COMPACT) == records
    assert report.load_episodes(tmp_path) == (records, 0)


def test_plain_layout_still_reads(tmp_path):
    records = make_records()
    (tmp_path / PLAIN).write_text("".join(json.dumps(r) + "\n" for r in records) + '{"episode_key": "cu')
    found = run_folder.read_episode_file(tmp_path / PLAIN)
    assert found.records == records and found.cut_lines == 1  # a cut line, as before
    assert report.load_episodes(tmp_path / PLAIN) == (records, 1)
    with pytest.raises(run_folder.ResultsFileError, match=rf"{PLAIN}:7: not JSON"):
        run_folder.read_records_strict(tmp_path)


def test_a_folder_with_both_layouts_is_refused(tmp_path):
    records = make_records()
    (tmp_path / PLAIN).write_text("".join(json.dumps(r) + "\n" for r in records))
    write_members(tmp_path / COMPACT, records)
    with pytest.raises(RecordFileError, match="holds both episodes.jsonl and episodes.jsonl.gz"):
        run_folder.read_records(tmp_path)


def test_a_new_run_appends_to_the_compact_file_and_an_old_one_keeps_its_layout(tmp_path):
    assert run_folder.writer_path(tmp_path) == tmp_path / COMPACT
    (tmp_path / PLAIN).write_text("")
    assert run_folder.writer_path(tmp_path) == tmp_path / PLAIN


# ------------------------------------------------------------------ torn and damaged


def test_torn_last_member_is_reported_like_a_cut_line_and_dropped_on_resume(tmp_path):
    records = make_records()
    path = tmp_path / COMPACT
    offsets = write_members(path, records)
    whole = path.read_bytes()
    path.write_bytes(whole[: offsets[2] + (len(whole) - offsets[2]) // 2])  # killed mid-write
    found = run_folder.read_episode_file(tmp_path)
    assert found.records == records[:4] and found.cut_lines == 1 and found.torn_at == offsets[2]
    assert f"torn last gzip member at byte {offsets[2]}" in found.skipped_message(path)
    with pytest.raises(run_folder.ResultsFileError, match=rf"last gzip member \(at byte {offsets[2]}\) is torn"):
        run_folder.read_records_strict(tmp_path)
    # a resume drops the torn member, then appends that unit again
    run_folder.tidy_for_resume(path, found)
    assert path.read_bytes() == whole[: offsets[2]]
    run_folder.append_unit(path, records[4:])
    assert path.read_bytes() == whole and run_folder.read_records_strict(tmp_path) == records


def test_a_member_cut_inside_its_header_is_torn_too(tmp_path):
    records = make_records()
    path = tmp_path / COMPACT
    offsets = write_members(path, records)
    path.write_bytes(path.read_bytes()[: offsets[2] + 2])
    assert run_folder.read_episode_file(tmp_path).torn_at == offsets[2]


@pytest.mark.parametrize("member", [0, 1])
def test_a_damaged_member_before_the_last_is_an_error_naming_its_offset(tmp_path, member):
    records = make_records()
    path = tmp_path / COMPACT
    offsets = write_members(path, records)
    data = bytearray(path.read_bytes())
    data[offsets[member] + 20] ^= 0xFF  # a byte of the member's deflate data
    path.write_bytes(bytes(data))
    with pytest.raises(RecordFileError, match=rf"{COMPACT}: damaged gzip member at byte {offsets[member]}"):
        run_folder.read_episode_file(tmp_path)
    with pytest.raises(run_folder.ResultsFileError, match=rf"damaged gzip member at byte {offsets[member]}"):
        run_folder.read_records_strict(tmp_path)


def test_bytes_that_are_not_a_member_are_an_error(tmp_path):
    path = tmp_path / COMPACT
    offsets = write_members(path, make_records())
    with open(path, "ab") as sink:
        sink.write(b"not gzip at all\n")
    size = path.stat().st_size - len(b"not gzip at all\n")
    assert size > offsets[-1]
    with pytest.raises(RecordFileError, match=rf"damaged at byte {size}: not the start of a gzip member"):
        run_folder.read_records(tmp_path)


def test_a_whole_member_whose_text_is_not_json_is_an_error(tmp_path):
    path = tmp_path / COMPACT
    record_files.append_member(path, [json.dumps(make_records()[0]) + "\n"])
    second = path.stat().st_size
    record_files.append_member(path, ['{"episode_key": "cut\n'])
    with pytest.raises(RecordFileError, match=rf"member at byte {second}, line 1: not JSON"):
        run_folder.read_records(tmp_path)


def test_resume_of_the_harness_reruns_the_unit_of_a_torn_member(tmp_path):
    from cotograsp_gym.benchmarks import run

    argv = ["--planners", "template", "--hands", "shadow", "--objects", "primitives/box_3cm,primitives/can",
            "--topologies", "m3", "--attempts", "1", "--no-report"]
    full = tmp_path / "full"
    assert run.main([*argv, "--out", str(full)]) == 0
    found = record_files.read_lines(full)
    first = [json.loads(line.text) for line in found.lines][:1]
    data = (full / COMPACT).read_bytes()
    # the second unit's member, torn: the first member is as long as it compresses to
    first_member = len(gzip.compress(record_files.record_line(first[0]).encode(), compresslevel=record_files.COMPRESS_LEVEL, mtime=0))
    killed = tmp_path / "killed"
    killed.mkdir()
    (killed / COMPACT).write_bytes(data[: first_member + 30])
    shutil.copy(full / "manifest.json", killed / "manifest.json")
    assert run_folder.read_episode_file(killed).torn_at == first_member
    assert run.main([*argv, "--out", str(killed), "--resume"]) == 0

    def without_times(folder):
        return [{k: v for k, v in r.items() if not k.endswith("_time_s")} for r in run_folder.read_records_strict(folder)]

    assert without_times(killed) == without_times(full)


# ------------------------------------------------------------------ re-scorings


def rescored(records: list[dict]) -> list[dict]:
    """The records re-scored under another protocol (the fields rescore.py replaces)."""
    return [dict(r, protocol="reference", squeeze_rule="none", is_success=not r["is_success"],
                 displacement_m=AWKWARD[i % len(AWKWARD)] * 3, sim_time_s=0.25 + i)
            for i, r in enumerate(records)]


@pytest.fixture()
def pair(tmp_path) -> tuple[Path, Path, list[dict]]:
    """(source run folder, re-scoring folder, the re-scored records) in the compact and the
    plain layouts, the re-scoring converted to the difference form."""
    root = tmp_path / "repo"
    source, folder = root / "results" / "run", root / "results" / "rescored" / "reference__own"
    source.mkdir(parents=True)
    folder.mkdir(parents=True)
    records = make_records()
    write_members(source / COMPACT, records)
    again = rescored(records)[::-1]  # a re-scoring's own order (units finish in any order)
    (folder / PLAIN).write_text("".join(json.dumps(r) + "\n" for r in again))
    done = convert_records.convert(folder, source=source, repository=root)  # as the repository's root
    assert done["form"] == "difference" and done["records"] == len(again)
    return source, folder, again


def test_a_rescoring_stores_only_what_differs_and_reads_back_whole(pair):
    source, folder, again = pair
    assert not (folder / PLAIN).exists() and (folder / COMPACT).is_file()
    stored = [json.loads(line.text) for line in record_files.read_lines(folder).lines]
    assert all(set(r) == {"episode_key", "protocol", "squeeze_rule", "is_success", "displacement_m", "sim_time_s"}
               for r in stored)
    assert run_folder.read_records(folder) == again
    assert run_folder.read_records_strict(folder) == again
    assert report.load_episodes(folder) == (again, 0)
    meta = json.loads((folder / RESCORED_FROM).read_text())
    assert (meta["source"], meta["folder"], meta["source_records"]) == ("results/run", "results/rescored/reference__own", 6)
    # converting the source to the other layout keeps the pair valid (the digest is of values)
    records = run_folder.read_records(source)
    (source / COMPACT).unlink()
    (source / PLAIN).write_text("".join(json.dumps(r) + "\n" for r in records))
    assert run_folder.read_records(folder) == again
    # the pair moves together: a copy of the whole tree still joins
    copy = source.parents[2] / "copy"
    shutil.copytree(source.parents[1], copy)
    assert run_folder.read_records(copy / "results" / "rescored" / "reference__own") == again


def test_a_join_with_a_changed_source_is_refused(pair):
    source, folder, _ = pair
    records = run_folder.read_records(source)
    records[2]["displacement_m"] = 0.5
    (source / COMPACT).unlink()
    write_members(source / COMPACT, records)
    with pytest.raises(RecordFileError, match="whose records changed since"):
        run_folder.read_records(folder)
    with pytest.raises(run_folder.ResultsFileError, match="whose records changed since"):
        run_folder.read_records_strict(folder)


def test_a_join_with_a_missing_source_is_refused(pair):
    source, folder, _ = pair
    shutil.rmtree(source)
    with pytest.raises(RecordFileError, match="results/run, which is missing"):
        run_folder.read_records(folder)


def test_a_rescoring_moved_away_from_its_source_is_refused_until_made_whole(pair, tmp_path):
    _, folder, again = pair
    moved = tmp_path / "elsewhere"
    shutil.copytree(folder, moved)
    with pytest.raises(RecordFileError, match="was written for folder 'results/rescored/reference__own'"):
        run_folder.read_records(moved)
    # --whole in place, then it moves freely
    assert convert_records.main([str(folder), "--whole"]) == 0
    assert not (folder / RESCORED_FROM).exists() and run_folder.read_records(folder) == again
    shutil.rmtree(moved)
    shutil.copytree(folder, moved)
    assert run_folder.read_records(moved) == again


def test_the_converter_refuses_a_folder_whose_records_it_would_change(tmp_path):
    source, folder = tmp_path / "src", tmp_path / "out"
    source.mkdir()
    folder.mkdir()
    records = make_records()
    (source / PLAIN).write_text("".join(json.dumps(r) + "\n" for r in records))
    (folder / PLAIN).write_text("".join(json.dumps(r) + "\n" for r in rescored(records)) + '{"episode_key": "c')
    with pytest.raises(convert_records.ConversionError, match="skipped 1 line"):
        convert_records.convert(folder, source=source)
    assert (folder / PLAIN).is_file() and not (folder / COMPACT).exists()  # nothing changed
    (folder / PLAIN).write_text(json.dumps(dict(records[0], episode_key="not|in|source")) + "\n")
    with pytest.raises(convert_records.ConversionError, match="not in the source"):
        convert_records.convert(folder, source=source)


def test_a_field_the_rescoring_lacks_is_listed_and_left_out(tmp_path):
    source = {"episode_key": "k", "a": 1, "b": [1, 2], "c": 1.0}
    record = {"episode_key": "k", "a": 1, "c": 1, "d": None}
    diff = record_files.difference(record, source)
    assert diff == {"episode_key": "k", "c": 1, "d": None, record_files.ABSENT: ["b"]}
    assert record_files.joined(diff, source) == record
    assert type(record_files.joined(diff, source)["c"]) is int  # 1 and 1.0 are different values


def test_converting_a_plain_run_gives_the_compact_layout_of_the_same_records(tmp_path):
    records = make_records()
    (tmp_path / PLAIN).write_text("".join(json.dumps(r) + "\n" for r in records))
    assert convert_records.main([str(tmp_path)]) == 0
    assert not (tmp_path / PLAIN).exists() and run_folder.read_records(tmp_path) == records
    assert len(record_files.read_lines(tmp_path).lines) == 6
    # one member per unit (planner, hand, object)
    assert record_files._members((tmp_path / COMPACT).read_bytes(), tmp_path)[1] is None
    assert len(record_files._members((tmp_path / COMPACT).read_bytes(), tmp_path)[0]) == 3
