"""A contact-map model family: its network config per hand, its checkpoints and how to train one.

goag (unconditioned: no topology embedding) and cotograsp (a template embedding per W token)
are two families of :class:`~cotograsp_gym.planners.pipeline.nets.ContactMapCVAE`; each planner package
names its family once (``planners/<name>/model.py``) and this class derives the rest.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from cotograsp_gym.hands import load_hand
from cotograsp_gym.planners.pipeline.nets import PAPER_CONFIG, SMALL_CPU_CONFIG, ContactMapCVAE, NetConfig

CONFIGS = {"small": SMALL_CPU_CONFIG, "paper": PAPER_CONFIG}


@dataclass(frozen=True)
class ModelFamily:
    """One family of contact-map models.

    Attributes:
        planner: the planner package (``planners/<planner>/``), also its trainer's module.
        checkpoint_dir: where its shipped checkpoints are.
        conditioned: whether the model takes a topology (one embedding per template).
    """

    planner: str
    checkpoint_dir: Path
    conditioned: bool

    def config(self, hand: str, size: str = "small") -> NetConfig:
        """The config for a hand: classes = zones + 1; topologies = its templates (or 0)."""
        if size not in CONFIGS:
            raise ValueError(f"unknown config {size!r}; valid: {', '.join(CONFIGS)}")
        spec = load_hand(hand)
        return CONFIGS[size].with_(n_classes=spec.n_zones + 1, n_topologies=len(spec.topology_ids) if self.conditioned else 0)

    def build(self, hand: str, workspace: torch.Tensor, size: str = "small") -> ContactMapCVAE:
        """A fresh model of the hand over W ``workspace`` (M, 3)."""
        return ContactMapCVAE(self.config(hand, size), workspace)

    def checkpoint_path(self, hand: str) -> Path:
        """The shipped checkpoint of the hand."""
        return self.checkpoint_dir / f"{hand}.pt"

    def train_command(self, hand: str) -> str:
        """The command that trains the shipped checkpoint of the hand."""
        return f"python -m cotograsp_gym.planners.{self.planner}.train --hand {hand} --seed 0"
