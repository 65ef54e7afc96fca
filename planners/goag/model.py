"""The GOAG-style model: :class:`~cotograsp_gym.planners.pipeline.nets.ContactMapCVAE` without a topology
condition, predicting the full zone label map over W from an input surface."""

from __future__ import annotations

from pathlib import Path

from cotograsp_gym.planners.pipeline.model_family import ModelFamily

CHECKPOINT_DIR = Path(__file__).parent / "checkpoints"
FAMILY = ModelFamily("goag", CHECKPOINT_DIR, conditioned=False)

goag_config = FAMILY.config  # (hand, size) -> NetConfig: classes = zones + 1, no topology embedding
build_model = FAMILY.build
checkpoint_path = FAMILY.checkpoint_path
train_command = FAMILY.train_command
