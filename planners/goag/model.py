"""The GOAG-style model: :class:`~planners.pipeline.nets.ContactMapCVAE` without a topology
condition, predicting the full zone label map over W from an input surface."""

from __future__ import annotations

from pathlib import Path

import torch

from cotograsp_gym.hands import load_hand
from planners.pipeline.nets import PAPER_CONFIG, SMALL_CPU_CONFIG, ContactMapCVAE, NetConfig

CHECKPOINT_DIR = Path(__file__).parent / "checkpoints"
CONFIGS = {"small": SMALL_CPU_CONFIG, "paper": PAPER_CONFIG}


def goag_config(hand: str, size: str = "small") -> NetConfig:
    """The unconditioned config for a hand: classes = zones + 1, no topology embedding."""
    if size not in CONFIGS:
        raise ValueError(f"unknown config {size!r}; valid: {', '.join(CONFIGS)}")
    return CONFIGS[size].with_(n_classes=load_hand(hand).n_zones + 1, n_topologies=0)


def build_model(hand: str, workspace: torch.Tensor, size: str = "small") -> ContactMapCVAE:
    return ContactMapCVAE(goag_config(hand, size), workspace)


def checkpoint_path(hand: str) -> Path:
    return CHECKPOINT_DIR / f"{hand}.pt"


def train_command(hand: str) -> str:
    return f"python -m planners.goag.train --hand {hand} --seed 0"
