"""Damaged members of a cached ``arrays.npz`` (docs/bad_input.md, "The object cache"): bad deflate data, a bad
CRC, an object array, a wrong dtype or shape are each a cache miss: the entry is rebuilt and
the object loads with the right arrays; never a crash (``zlib.error``, "Object arrays cannot
be loaded") and never a silent load of the damaged array. Each case corrupts a real entry
(a box mesh processed into a temporary cache)."""

from __future__ import annotations

import logging
import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest
import trimesh

from cotograsp_gym.objects import cache as object_cache
from cotograsp_gym.objects import open_object_set
from cotograsp_gym.objects import sources as objects_module


@pytest.fixture(autouse=True)
def _fresh_memo(monkeypatch):
    monkeypatch.setattr(objects_module, "_OBJECT_MEMO", {})


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> tuple[Path, Path, dict[str, np.ndarray]]:
    """(mesh folder, a pristine cache of it, the entry's arrays)."""
    root = tmp_path_factory.mktemp("cache_integrity")
    folder = root / "scans"
    folder.mkdir()
    trimesh.creation.box((0.05, 0.04, 0.03)).export(folder / "box.stl")
    open_object_set(folder, cache_dir=root / "cache")
    (entry,) = (root / "cache" / "objects").iterdir()
    with np.load(entry / "arrays.npz") as data:
        arrays = {name: np.array(data[name]) for name in data.files}
    return folder, root / "cache", arrays


def _copy_cache(built, tmp_path: Path) -> tuple[Path, Path, Path]:
    import shutil

    folder, cache, _ = built
    target = tmp_path / "cache"
    shutil.copytree(cache, target)
    (entry,) = (target / "objects").iterdir()
    return folder, target, entry


def _member_data_offset(npz: Path, member: str) -> tuple[int, int]:
    """(offset of the member's compressed data in the file, its compressed size)."""
    with zipfile.ZipFile(npz) as archive:
        info = archive.getinfo(member)
    raw = npz.read_bytes()
    start = info.header_offset
    name_len, extra_len = struct.unpack("<HH", raw[start + 26: start + 30])
    return start + 30 + name_len + extra_len, info.compress_size


def _reopen_and_check(folder: Path, cache: Path, arrays: dict[str, np.ndarray], caplog) -> None:
    with caplog.at_level(logging.WARNING):
        (obj,) = open_object_set(folder, cache_dir=cache).objects
        np.testing.assert_array_equal(obj.sdf.values_m, arrays["sdf_values_m"])
        np.testing.assert_array_equal(obj.surface_pool[0], arrays["pool_points_m"])
        np.testing.assert_array_equal(obj.mesh[1], arrays["mesh_faces"])
    assert any("unreadable cache entry" in r.message for r in caplog.records), [r.message for r in caplog.records]
    # rebuilt in place: the next open reads it without a warning
    (entry,) = (cache / "objects").iterdir()
    assert object_cache.open_entry(cache, entry.name) is not None


def test_item1_bad_deflate_data_in_a_member_is_a_miss(built, tmp_path, caplog):
    folder, cache, entry = _copy_cache(built, tmp_path)
    npz = entry / "arrays.npz"
    offset, _size = _member_data_offset(npz, "sdf_values_m.npy")
    raw = bytearray(npz.read_bytes())
    raw[offset] = 0xFF  # the first deflate block header: BTYPE 11, "invalid block type"
    npz.write_bytes(bytes(raw))
    with zipfile.ZipFile(npz) as archive, pytest.raises(Exception) as raw_error:
        archive.testzip()
    assert type(raw_error.value).__module__ == "zlib"  # the case of the report
    _reopen_and_check(folder, cache, built[2], caplog)


def test_item1_bytes_flipped_inside_a_member_are_a_miss(built, tmp_path, caplog):
    folder, cache, entry = _copy_cache(built, tmp_path)
    npz = entry / "arrays.npz"
    offset, size = _member_data_offset(npz, "sdf_values_m.npy")
    raw = bytearray(npz.read_bytes())
    for i in range(offset + size // 2, offset + size // 2 + 16):
        raw[i] ^= 0x5A  # inside the stream: a zlib error or a CRC mismatch
    npz.write_bytes(bytes(raw))
    _reopen_and_check(folder, cache, built[2], caplog)


def test_item1_a_bad_crc_is_a_miss(built, tmp_path, caplog):
    folder, cache, entry = _copy_cache(built, tmp_path)
    npz = entry / "arrays.npz"
    with zipfile.ZipFile(npz) as archive:
        info = archive.getinfo("pool_points_m.npy")
    raw = bytearray(npz.read_bytes())
    # the CRC-32 field of the member's central-directory record
    central = next(i for i in range(len(raw)) if raw[i: i + 4] == b"PK\x01\x02"
                   and struct.unpack("<I", raw[i + 42: i + 46])[0] == info.header_offset)
    raw[central + 16] ^= 0xFF
    npz.write_bytes(bytes(raw))
    _reopen_and_check(folder, cache, built[2], caplog)


def _rewrite(npz: Path, **replaced: np.ndarray) -> None:
    """Write ``npz`` again with some members replaced (names and checksums all valid)."""
    with np.load(npz) as data:
        arrays = {name: np.array(data[name]) for name in data.files}
    arrays.update(replaced)
    npz.unlink()
    np.savez_compressed(npz, **arrays)  # np.save pickles object arrays by default


@pytest.mark.parametrize(
    "replace",
    [
        pytest.param(lambda a: {"sdf_values_m": a["sdf_values_m"].astype(object)}, id="object-array"),
        pytest.param(lambda a: {"mesh_faces": a["mesh_faces"].astype(object)}, id="object-faces"),
        pytest.param(lambda a: {"sdf_values_m": a["sdf_values_m"].astype(np.float16)}, id="wrong-dtype"),
        pytest.param(lambda a: {"mesh_faces": a["mesh_faces"].astype(np.float64)}, id="float-faces"),
        pytest.param(lambda a: {"pool_points_m": a["pool_points_m"][:, :2]}, id="wrong-shape"),
        pytest.param(lambda a: {"sdf_values_m": a["sdf_values_m"].ravel()}, id="flat-sdf"),
        pytest.param(lambda a: {"mesh_vertices_m": a["mesh_vertices_m"][:-1]}, id="fewer-vertices"),
        pytest.param(lambda a: {"piece_sizes": a["piece_sizes"] + 1}, id="piece-sizes"),
        pytest.param(lambda a: {"pool_normals": a["pool_normals"][:-1]}, id="pool-mismatch"),
        pytest.param(lambda a: {"sdf_origin_m": np.array(["0", "0", "0"])}, id="string-origin"),
    ],
)
def test_item2_a_member_of_the_wrong_kind_is_a_miss_not_a_crash(built, tmp_path, caplog, replace):
    folder, cache, entry = _copy_cache(built, tmp_path)
    _rewrite(entry / "arrays.npz", **replace(built[2]))
    with zipfile.ZipFile(entry / "arrays.npz") as archive:
        assert archive.testzip() is None  # names and checksums fine: only the content is wrong
    assert object_cache.open_entry(cache, entry.name) is None
    _reopen_and_check(folder, cache, built[2], caplog)


def test_an_intact_entry_is_read_without_a_rebuild(built, tmp_path, caplog):
    folder, cache, _entry = _copy_cache(built, tmp_path)
    with caplog.at_level(logging.WARNING):
        (obj,) = open_object_set(folder, cache_dir=cache).objects
        np.testing.assert_array_equal(obj.sdf.values_m, built[2]["sdf_values_m"])
    assert not caplog.records
