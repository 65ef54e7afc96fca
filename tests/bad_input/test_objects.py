"""Bad input to the object pipeline: each test builds the
case from scratch (synthetic meshes in a temporary folder) and asserts what happens now.
Add a case as one more test here: a fixture folder, the bad input, the expected outcome.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
import pytest
import trimesh

from cotograsp_gym.errors import AssetNotFoundError
from cotograsp_gym.objects import (
    build_object_set,
    get_object,
    load_object_set,
    open_object_set,
    resolve_objects,
    scan_folder,
)
from cotograsp_gym.objects import cache as object_cache
from cotograsp_gym.objects import sources as objects_module


@pytest.fixture(autouse=True)
def _fresh_memo(monkeypatch):
    """Each case reads the disk, not specs remembered from another test."""
    monkeypatch.setattr(objects_module, "_OBJECT_MEMO", {})


def _box(path: Path, size=(0.05, 0.04, 0.03)) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    trimesh.creation.box(size).export(path)
    return path


def _only_entry(cache: Path) -> Path:
    (entry,) = [p for p in (cache / "objects").iterdir() if not p.name.startswith(".")]
    return entry


# ------------------------------------------------------------------ 1: corrupt cache entries


@pytest.mark.parametrize("victim", ["arrays.npz", "meta.json"])
def test_a_truncated_cache_entry_is_rebuilt_in_place(tmp_path, victim, caplog):
    folder = tmp_path / "scans"
    _box(folder / "box.stl")
    cache = tmp_path / "cache"
    first = open_object_set(folder, cache_dir=cache)
    assert len(first.objects) == 1
    entry = _only_entry(cache)
    data = (entry / victim).read_bytes()
    (entry / victim).write_bytes(data[: len(data) // 2])  # a killed writer / a full disk

    objects_module._OBJECT_MEMO.clear()
    with caplog.at_level(logging.WARNING):
        again = open_object_set(folder, cache_dir=cache)  # no BadZipFile, no AttributeError
    assert [o.id for o in again.objects] == [o.id for o in first.objects] and not again.skipped
    assert any("unreadable cache entry" in r.message for r in caplog.records)
    np.testing.assert_array_equal(again.objects[0].sdf.values_m, first.objects[0].sdf.values_m)
    # the bad folder was replaced: later opens read it without rebuilding
    assert object_cache.open_entry(cache, entry.name) is not None
    assert not [p for p in (cache / "objects").iterdir() if p.name.startswith(".")]
    objects_module._OBJECT_MEMO.clear()
    records = build_object_set(folder, cache_dir=cache)
    assert [r.cached for r in records] == [True]


def test_an_entry_folder_without_its_files_is_rebuilt(tmp_path):
    folder = tmp_path / "scans"
    _box(folder / "box.stl")
    cache = tmp_path / "cache"
    open_object_set(folder, cache_dir=cache)
    entry = _only_entry(cache)
    for child in entry.iterdir():
        child.unlink()  # an empty folder, as a half-finished manual clean-up
    objects_module._OBJECT_MEMO.clear()
    assert len(open_object_set(folder, cache_dir=cache).objects) == 1
    assert (entry / "arrays.npz").is_file() and (entry / "meta.json").is_file()


# ------------------------------------------------------------------ 2: name collisions


def test_colliding_file_names_get_unique_ids_and_nothing_is_rejected(tmp_path):
    folder = tmp_path / "kitchen"
    _box(folder / "cup.obj", (0.05, 0.05, 0.05))
    _box(folder / "cup.stl", (0.06, 0.05, 0.05))
    _box(folder / "cup-stl.ply", (0.07, 0.05, 0.05))
    _box(folder / "plate.stl", (0.08, 0.05, 0.01))
    opened = open_object_set(folder, cache_dir=tmp_path / "cache")
    names = {o.id.rpartition("/")[2]: o for o in opened.objects}
    assert set(names) == {"cup.obj", "cup.stl", "cup-stl", "plate"} and not opened.skipped
    # each id is its own file
    assert 2 * names["cup.obj"].half_extent_m[0] == pytest.approx(0.05)
    assert 2 * names["cup.stl"].half_extent_m[0] == pytest.approx(0.06)
    assert 2 * names["cup-stl"].half_extent_m[0] == pytest.approx(0.07)
    assert get_object("folder:kitchen/cup.stl", cache_dir=tmp_path / "cache").id.endswith("cup.stl")


def test_a_name_that_still_collides_skips_only_that_file(tmp_path):
    folder = tmp_path / "shelf"
    _box(folder / "x-y.stl")  # named "x-y"
    _box(folder / "x" / "y.stl")  # a sub-folder of two meshes: "x-y" and "x-z"
    _box(folder / "x" / "z.stl")
    scan = scan_folder(folder)
    assert set(scan.meshes) == {"x-y.stl", "x-z"}
    ((_name, file, reason),) = scan.skipped  # the first in sorted order keeps the name
    kept = scan.meshes["x-y.stl"].relative_to(folder).as_posix()
    assert {file, kept} == {"x/y.stl", "x-y.stl"}
    assert f"already taken by {kept!r}" in reason and "rename the file" in reason
    opened = open_object_set(folder, cache_dir=tmp_path / "cache")
    assert len(opened.objects) == 2
    assert [(s.file, s.reason) for s in opened.skipped] == [(file, reason)]


# ------------------------------------------------------------------ 6: ambiguous units


def test_a_10_unit_box_is_not_silently_read_as_10_mm(tmp_path):
    folder = tmp_path / "big"
    _box(folder / "crate.stl", (10.0, 8.0, 6.0))  # 10 m (or 10 mm, or 10 cm?)
    opened = open_object_set(folder, cache_dir=tmp_path / "cache")
    assert not opened.objects
    (skipped,) = opened.skipped
    assert "ambiguous units" in skipped.reason and "units='mm'" in skipped.reason
    assert "1 cm if millimetres" in skipped.reason and "10 cm if centimetres" in skipped.reason
    # the user says which: centimetres gives a 10 cm crate
    (crate,) = open_object_set(folder, cache_dir=tmp_path / "cache", units="cm").objects
    assert 2 * crate.half_extent_m[0] == pytest.approx(0.10)
    assert crate.meta["units_warning"] == ""


def test_a_guessed_millimetre_unit_warns_and_is_recorded(tmp_path, caplog):
    folder = tmp_path / "mm"
    _box(folder / "mug.stl", (120.0, 80.0, 95.0))  # only millimetres makes sense
    with caplog.at_level(logging.WARNING, logger="cotograsp_gym.objects.meshes"):
        (mug,) = open_object_set(folder, cache_dir=tmp_path / "cache").objects
    assert 2 * mug.half_extent_m[0] == pytest.approx(0.12)
    assert "millimetres assumed" in mug.meta["units_warning"]
    assert any("millimetres assumed" in r.message for r in caplog.records)
    (record,) = build_object_set(folder, cache_dir=tmp_path / "cache")
    assert "millimetres assumed" in record.warning


# ------------------------------------------------------------------ 7: files not loaded


def test_other_formats_and_dangling_links_are_listed_as_skipped(tmp_path):
    folder = tmp_path / "mixed"
    _box(folder / "box.stl")
    (folder / "teapot.off").write_text("OFF\n0 0 0\n")
    (folder / "scene.glb").write_bytes(b"glTF")
    os.symlink(tmp_path / "elsewhere" / "gone.stl", folder / "gone.stl")
    (folder / "README.txt").write_text("scanned 2024")
    (folder / ".DS_Store").write_bytes(b"\0")
    opened = open_object_set(folder, cache_dir=tmp_path / "cache")
    assert [o.id for o in opened.objects] == ["folder:mixed/box"]
    reasons = {s.file: s.reason for s in opened.skipped}
    assert set(reasons) == {"teapot.off", "scene.glb", "gone.stl"}
    assert "mesh format '.off' is not read" in reasons["teapot.off"]
    assert ".obj, .stl, .ply" in reasons["scene.glb"]
    assert "dangling symbolic link" in reasons["gone.stl"]
    assert opened.ignored == (("README.txt", "not a mesh file (.txt)"),)  # hidden: not listed
    records = {r.id: r for r in build_object_set(folder, cache_dir=tmp_path / "cache")}
    assert "not read" in records["folder:mixed/teapot"].error


# ------------------------------------------------------------------ 11: missing folders


@pytest.mark.parametrize("path", ["/no/such/scans", "./no_such_scans", "~/no_such_dir/scans"])
def test_a_folder_that_does_not_exist_says_so_briefly(path):
    for call in (get_object, resolve_objects, open_object_set, load_object_set):
        with pytest.raises(AssetNotFoundError, match="does not exist") as error:
            call(path)
        message = str(error.value)
        assert path in message and len(message) < 200 and "valid choices" not in message


def test_a_mesh_file_given_as_the_folder_is_named_as_such(tmp_path):
    mesh = _box(tmp_path / "one" / "box.stl")
    with pytest.raises(AssetNotFoundError, match="is a file, not a folder"):
        resolve_objects(str(mesh))
    with pytest.raises(AssetNotFoundError, match="is a file"):
        open_object_set(mesh)


def test_a_mistyped_set_name_still_lists_the_choices():
    from cotograsp_gym.errors import UnknownObjectError

    with pytest.raises(UnknownObjectError, match="did you mean 'default/mug_01'"):
        get_object("defualt/mug_01")


def test_build_cache_of_a_missing_folder_prints_one_line(tmp_path, capsys):
    from cotograsp_gym.objects.figures import main

    assert main(["--cache-dir", str(tmp_path), "build-cache", "/no/such/scans"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "error: object folder '/no/such/scans' does not exist"
