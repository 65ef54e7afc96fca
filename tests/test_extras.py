"""A missing optional dependency is an error that names the extra which installs it."""

from __future__ import annotations

import sys

import pytest

from cotograsp_gym import planners
from cotograsp_gym.extras import MissingExtraError, import_optional


def test_a_planner_without_its_extra_names_the_extra(monkeypatch):
    # None in sys.modules makes "import torch" raise ModuleNotFoundError(name="torch")
    for name in [m for m in sys.modules if m == "torch" or m.startswith("torch.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "torch", None)
    for name in [m for m in sys.modules if m.startswith("cotograsp_gym.planners.dfc")]:
        monkeypatch.delitem(sys.modules, name)
    with pytest.raises(MissingExtraError, match=r"planner 'dfc' needs 'torch'.*cotograsp-gym\[planners\]"):
        planners.planner_class("dfc")


def test_import_optional_names_the_extra_and_passes_other_errors(monkeypatch):
    monkeypatch.setitem(sys.modules, "coacd", None)
    with pytest.raises(MissingExtraError, match=r"cotograsp-gym\[meshes\]"):
        import_optional("coacd", "convex decomposition")
    with pytest.raises(ModuleNotFoundError) as error:
        import_optional("no_such_module_of_anyone", "a test")
    assert not isinstance(error.value, MissingExtraError)
