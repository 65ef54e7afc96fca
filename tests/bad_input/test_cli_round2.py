"""Bad input to the command lines and the new file inputs, second round
(docs/bad_input.md: mesh files, the harness and re-scoring): each test reproduces one reported case and asserts the new behaviour."""

from __future__ import annotations

import gzip
import json
import subprocess
import sys
from pathlib import Path

import pytest
import trimesh

from cotograsp_gym.errors import AssetNotFoundError

REPO = Path(__file__).resolve().parents[2]
RESCORE = REPO / "benchmarks" / "rescoring" / "rescore.py"
# one episode: the cheapest run that writes a record
ONE = ["--planners", "template", "--hands", "shadow", "--objects", "primitives/box_3cm",
       "--topologies", "m3", "--attempts", "1", "--no-report"]


@pytest.fixture(scope="module")
def one_run(tmp_path_factory) -> Path:
    from cotograsp_gym.benchmarks import run

    out = tmp_path_factory.mktemp("cli_round2") / "one"
    assert run.main([*ONE, "--out", str(out)]) == 0
    return out


def _rescore(*argv: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(RESCORE), *argv], capture_output=True, text=True, cwd=cwd, check=False)


# ------------------------------------------------------------------ item 3


@pytest.mark.parametrize("attempts", ["x", "0,x", "-1", ","])
def test_item3_rescore_attempts_that_are_not_indices_are_a_usage_error(one_run, tmp_path, attempts):
    result = _rescore("--records", str(one_run), "--attempts", attempts, "--out", str(tmp_path / "o"))
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    assert f"--attempts {attempts!r}" in result.stderr and "attempt indices >= 0" in result.stderr
    assert result.stderr.splitlines()[0].startswith("usage: rescore.py")
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------ item 7


@pytest.mark.parametrize("content", ["notes: nothing here\n", '{"args": {"seed": 0}}\n', ""],
                         ids=["notes.txt", "manifest.json", "empty"])
def test_item7_rescore_of_a_file_without_records_says_so_and_writes_nothing(tmp_path, content):
    records = tmp_path / "notes.txt"
    records.write_text(content)
    result = _rescore("--records", str(records), "--out", str(tmp_path / "o"))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert f"--records {records} holds no episode records" in result.stderr
    assert "for these filters" not in result.stderr
    assert not (tmp_path / "o").exists()


def test_item7_filters_that_leave_nothing_still_say_so_without_an_out_folder(one_run, tmp_path):
    result = _rescore("--records", str(one_run), "--attempts", "5", "--out", str(tmp_path / "o"))
    assert result.returncode == 1 and "no scored grasps to re-score" in result.stderr
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------ item 14: rescore's cut last line


def test_item14_rescore_notes_a_cut_last_record(one_run, tmp_path):
    records = tmp_path / "episodes.jsonl"
    text = gzip.decompress((one_run / "episodes.jsonl.gz").read_bytes()).decode()
    records.write_text(text + text[: len(text) // 2])  # a second record cut by a kill
    result = _rescore("--records", str(records), "--out", str(tmp_path / "o"))
    assert result.returncode == 0, result.stderr
    assert f"{records}: skipped 1 line(s) that are not episode records (1 not JSON" in result.stdout


# ------------------------------------------------------------------ item 8


@pytest.fixture
def scans(tmp_path, monkeypatch) -> Path:
    """A folder of one box mesh, its cache in tmp_path (not the user cache)."""
    monkeypatch.setenv("COTOGRASP_CACHE", str(tmp_path / "cache"))
    folder = tmp_path / "scans"
    folder.mkdir()
    trimesh.creation.box((0.05, 0.04, 0.03)).export(folder / "box.stl")
    return folder


def test_item8_objects_mixes_folders_sets_and_ids(scans):
    from cotograsp_gym.benchmarks import run

    args = run.parse_args([*ONE[:4], "--objects", f"{scans},primitives/can", "--attempts", "1"])
    assert args.object_ids == ["folder:scans/box", "primitives/can"]
    args = run.parse_args([*ONE[:4], "--objects", f"primitives/can,{scans},primitives", "--attempts", "1"])
    assert args.object_ids[:2] == ["primitives/can", "folder:scans/box"]
    assert len(args.object_ids) > 3 and args.object_ids.count("primitives/can") == 1


def test_item8_a_missing_relative_folder_says_it_is_missing(tmp_path, monkeypatch):
    from cotograsp_gym.benchmarks import run

    monkeypatch.chdir(tmp_path)
    (tmp_path / "meshes").mkdir()
    for spec in ("meshes/nope", "primitives/can,meshes/nope", "nowhere/scans"):
        with pytest.raises(AssetNotFoundError) as caught:
            run.parse_args([*ONE[:4], "--objects", spec, "--attempts", "1"])
        message = str(caught.value)
        bad = spec.rpartition(",")[2]
        set_name = bad.partition("/")[0]
        assert message.startswith(f"--objects: {bad!r} is neither an object id (there is no object set {set_name!r}")
        assert message.endswith(f"nor a folder ({tmp_path / bad} does not exist)")
        assert "primitives/box_3cm" not in message and len(message) < 400
    from cotograsp_gym.errors import UnknownObjectError

    with pytest.raises(UnknownObjectError, match="did you mean 'default/mug_01'"):
        run.parse_args([*ONE[:4], "--objects", "defualt/mug_01", "--attempts", "1"])


def test_item8_workers_register_every_folder_of_the_list(scans):
    from cotograsp_gym.benchmarks.harness import units
    from cotograsp_gym.objects import sources

    saved = dict(sources._FOLDERS)
    sources._FOLDERS.clear()  # a fresh worker process knows no folder
    try:
        units.worker_setup("paper", f"primitives/can,{scans}")
        assert "folder:scans" in sources._FOLDERS
    finally:
        sources._FOLDERS.clear()
        sources._FOLDERS.update(saved)


# ------------------------------------------------------------------ item 14: mm scaling in the manifest


def test_item14_a_millimetre_mesh_is_in_the_manifest(tmp_path, monkeypatch):
    from cotograsp_gym.benchmarks import run
    from cotograsp_gym.benchmarks.harness.manifest import write_manifest

    monkeypatch.setenv("COTOGRASP_CACHE", str(tmp_path / "cache"))
    folder = tmp_path / "mm"
    folder.mkdir()
    trimesh.creation.box((120.0, 80.0, 95.0)).export(folder / "mug.stl")  # millimetres
    trimesh.creation.box((0.05, 0.04, 0.03)).export(folder / "box.stl")  # metres
    out = tmp_path / "run"
    args = run.parse_args([*ONE[:4], "--objects", str(folder), "--attempts", "1", "--out", str(out)])
    out.mkdir()
    write_manifest(out, args, 0)
    manifest = json.loads((out / "manifest.json").read_text())
    assert set(manifest["object_units"]) == {"folder:mm/mug"}
    assert "millimetres assumed" in manifest["object_units"]["folder:mm/mug"]
    assert "scaled by 0.001" in manifest["object_units"]["folder:mm/mug"]


# ------------------------------------------------------------------ item 10


@pytest.mark.parametrize("units", ["inch", "scale:abc", "scale:-1", "MM"])
def test_item10_build_cache_with_unknown_units_is_a_usage_error(tmp_path, units):
    folder = tmp_path / "scans"
    folder.mkdir()
    trimesh.creation.box((0.05, 0.04, 0.03)).export(folder / "box.stl")
    result = subprocess.run(
        [sys.executable, "-m", "cotograsp_gym", "objects", "--cache-dir", str(tmp_path / "c"), "build-cache",
         str(folder), "--units", units],
        capture_output=True, text=True, check=False,
    )
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert lines[0].startswith("usage: python -m cotograsp_gym objects")
    assert f"--units {units!r}" in lines[-1] and "'auto', 'm', 'cm', 'mm', 'scale:<factor>'" in lines[-1]
    assert not (tmp_path / "c").exists()


def test_item10_the_api_refuses_unknown_units_once_up_front(tmp_path):
    from cotograsp_gym.objects import build_object_set, open_object_set

    folder = tmp_path / "scans"
    folder.mkdir()
    trimesh.creation.box((0.05, 0.04, 0.03)).export(folder / "box.stl")
    for call in (open_object_set, build_object_set):
        with pytest.raises(ValueError, match="units 'inch' is not one of 'auto', 'm', 'cm', 'mm', 'scale:<factor>'"):
            call(folder, cache_dir=tmp_path / "c", units="inch")


# ------------------------------------------------------------------ item 9


def _damaged_stls(folder: Path) -> dict[str, str]:
    """file name -> what its reason must say."""
    box = trimesh.creation.box((0.05, 0.04, 0.03))
    binary = box.export(file_type="stl")
    ascii_text = box.export(file_type="stl_ascii")
    (folder / "cut.stl").write_bytes(binary[: len(binary) // 2])
    (folder / "garbage.stl").write_bytes(bytes((i * 37 + 11) % 256 for i in range(300)))
    (folder / "cut_ascii.stl").write_text(ascii_text[: len(ascii_text) // 2])
    (folder / "tiny.stl").write_bytes(b"\x01\x02\x03")
    return {
        "cut.stl": "binary STL cut short: its header declares 12 triangles (684 bytes), the file has 342 bytes",
        "garbage.stl": "not an STL file",
        "cut_ascii.stl": "ASCII STL cut short",
        "tiny.stl": "not an STL file: 3 bytes",
    }


@pytest.mark.parametrize("without_charset_normalizer", [False, True])
def test_item9_a_damaged_stl_gets_a_real_reason(tmp_path, monkeypatch, without_charset_normalizer):
    from cotograsp_gym.objects.meshes import read_mesh_file

    if without_charset_normalizer:
        monkeypatch.setitem(sys.modules, "charset_normalizer", None)  # import fails
    expected = _damaged_stls(tmp_path)
    for name, said in expected.items():
        with pytest.raises(ValueError) as caught:
            read_mesh_file(tmp_path / name)
        message = str(caught.value)
        assert said in message, (name, message)
        assert "charset_normalizer" not in message and "no triangles" not in message
    good = tmp_path / "good.stl"
    trimesh.creation.box((0.05, 0.04, 0.03)).export(good, file_type="stl_ascii")
    _vertices, faces = read_mesh_file(good)
    assert len(faces) == 12


def test_item9_charset_normalizer_is_a_core_dependency():
    from cotograsp_gym._toml import load_toml

    dependencies = load_toml(REPO / "pyproject.toml")["project"]["dependencies"]
    assert any(d.split(">")[0].split("=")[0].strip() == "charset-normalizer" for d in dependencies)


def test_item9_a_folder_scan_lists_the_reason(tmp_path):
    from cotograsp_gym.objects import open_object_set

    folder = tmp_path / "scans"
    folder.mkdir()
    expected = _damaged_stls(folder)
    opened = open_object_set(folder, cache_dir=tmp_path / "c")
    reasons = {s.file: s.reason for s in opened.skipped}
    assert set(reasons) == set(expected)
    for name, said in expected.items():
        assert said in reasons[name]
