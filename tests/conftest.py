"""Shared fixtures. Tests run single-threaded in torch: two OpenMP threads on a shared
2-core machine oversubscribe badly (docs/sources.md#torch-threads)."""

from __future__ import annotations

import pytest

HANDS = ("shadow", "allegro")


@pytest.fixture(autouse=True, scope="session")
def _single_thread_torch():
    try:
        import torch
    except ImportError:  # pragma: no cover - torch is a dependency
        return
    torch.set_num_threads(1)


@pytest.fixture(params=HANDS)
def hand_id(request) -> str:
    return request.param
