"""The `training` object set: registered, reproducible from its script, and disjoint from the
`default` evaluation set in parameters and in shape."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from cotograsp_gym._toml import load_toml
from cotograsp_gym.objects import available_object_sets
from cotograsp_gym.objects.generators import generate_pieces

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("make_training_objects", ROOT / "benchmarks/scripts/make_training_objects.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _entries(name):
    return {e["name"]: e for e in load_toml(ROOT / "objects" / f"{name}.toml")["object"]}


def test_registered_with_its_quick_subset():
    assert {"training", "training-quick"} <= set(available_object_sets())


def test_file_is_what_the_script_writes():
    assert _script().main(["--check"]) == 0


def test_no_training_object_repeats_an_evaluation_object():
    default, training = _entries("default"), _entries("training")
    assert len(training) == len(default) == 64
    assert not set(default) & set(training)
    evaluation = {(e["kind"], repr(sorted(e["params"].items())), e.get("seed")) for e in default.values()}
    for entry in training.values():
        assert (entry["kind"], repr(sorted(entry["params"].items())), entry.get("seed")) not in evaluation


def _extent_m(entry):
    pieces = generate_pieces(entry["name"], entry["kind"], entry["params"], entry.get("seed", 0))
    points = np.concatenate(pieces)
    return np.sort(points.max(axis=0) - points.min(axis=0))


@pytest.mark.parametrize("name", ["cube_01", "mug_01", "bottle_02", "pebble_01", "t_shape_01", "washer_01", "banana_01"])
def test_sibling_differs_in_size_from_its_evaluation_object(name):
    base, number = name.rsplit("_", 1)
    default, training = _entries("default")[name], _entries("training")[f"{base}_t{number}"]
    assert training["kind"] == default["kind"]
    ratio = _extent_m(training) / _extent_m(default)
    assert np.max(np.abs(ratio - 1.0)) > 0.1, ratio  # at least 10 % off along some axis


def test_walls_stay_resolvable():
    for entry in _entries("training").values():
        for key in ("wall_m", "base_m", "floor_m", "thickness_m"):
            if key in entry["params"]:
                assert entry["params"][key] >= 0.004 - 1e-12, (entry["name"], key)
