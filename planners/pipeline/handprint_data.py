"""Handprint data set: random valid joint configurations and their labelled handprints.

The paper draws 10,000 self-collision-free configurations uniformly inside the joint limits
(docs/sources.md#ref-workspace) and stores each 2048-point labelled handprint. Posing a handprint is a
deterministic forward kinematics of the fixed body-local handprint, so we store only the
joint vectors and pose on demand (2048 x 7 floats per configuration are recomputed in
~0.1 ms each, batched); the content hash covers the joint vectors *and* the handprint they
are posed with, so any change to either changes the hash.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from numpy.typing import NDArray

from cotograsp_gym.hands import HandSpec, load_hand
from cotograsp_gym.hands.handprint import Handprint, load_handprint
from cotograsp_gym.hands.kinematics import hand_kinematics
from cotograsp_gym.hands.self_collision import sample_valid_joint_angles

PAPER_N_CONFIGS = 10_000  # docs/sources.md#ref-workspace
POSE_BATCH = 256  # ours: configurations posed per FK call (memory ~ 256 x 2048 x 6 floats)


def handprint_hash(handprint: Handprint) -> str:
    digest = hashlib.sha256()
    for array in (handprint.body_index, handprint.points_body_m, handprint.normals_body, handprint.zone):
        digest.update(np.ascontiguousarray(array).tobytes())
    digest.update("|".join(handprint.body_names).encode())
    return digest.hexdigest()


@dataclass(frozen=True, eq=False)
class HandprintDataset:
    """Joint vectors of valid configurations of one hand, posable into labelled handprints.

    Attributes:
        hand_id: the hand.
        joint_angles_rad: (n, n_joints) float64.
        seed: the generator seed.
        handprint_points: N_H of the handprint the hash covers.
    """

    hand_id: str
    joint_angles_rad: NDArray[np.float64]
    seed: int
    handprint_points: int = 2048

    def __len__(self) -> int:
        return len(self.joint_angles_rad)

    @property
    def handprint(self) -> Handprint:
        return load_handprint(self.hand_id, "learning", self.handprint_points)

    @property
    def content_hash(self) -> str:
        digest = hashlib.sha256(self.hand_id.encode())
        digest.update(np.ascontiguousarray(self.joint_angles_rad, dtype=np.float64).tobytes())
        digest.update(handprint_hash(self.handprint).encode())
        return digest.hexdigest()

    def split(self, n_held_out: int) -> tuple[HandprintDataset, HandprintDataset]:
        """(train, held-out): the last ``n_held_out`` configurations are held out."""
        q = self.joint_angles_rad
        return (
            HandprintDataset(self.hand_id, q[: len(q) - n_held_out], self.seed, self.handprint_points),
            HandprintDataset(self.hand_id, q[len(q) - n_held_out :], self.seed, self.handprint_points),
        )

    def pose(self, indices=None, handprint: Handprint | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Posed handprints (palm frame): points (B, N, 3), unit normals (B, N, 3), zones (N,)."""
        handprint = handprint or self.handprint
        q = self.joint_angles_rad if indices is None else self.joint_angles_rad[np.asarray(indices)]
        kinematics = hand_kinematics(self.hand_id)
        points, normals = [], []
        with torch.no_grad():
            for start in range(0, len(q), POSE_BATCH):
                p, n = kinematics.pose_handprint(torch.as_tensor(q[start : start + POSE_BATCH], dtype=torch.float32), handprint)
                points.append(p)
                normals.append(n)
        return torch.cat(points), torch.cat(normals), torch.as_tensor(handprint.zone)

    def save(self, path: str | Path) -> None:
        np.savez_compressed(
            path, hand_id=self.hand_id, joint_angles_rad=self.joint_angles_rad, seed=self.seed,
            handprint_points=self.handprint_points, content_hash=self.content_hash,
        )

    @classmethod
    def load(cls, path: str | Path) -> HandprintDataset:
        with np.load(path) as data:
            dataset = cls(str(data["hand_id"]), data["joint_angles_rad"], int(data["seed"]), int(data["handprint_points"]))
            if str(data["content_hash"]) != dataset.content_hash:
                raise ValueError(f"{path}: content hash mismatch (the handprint or the file changed)")
        return dataset


def generate_handprint_dataset(
    hand: str | HandSpec, n_configs: int = PAPER_N_CONFIGS, seed: int = 0, handprint_points: int = 2048
) -> HandprintDataset:
    """``n_configs`` self-collision-free joint vectors drawn uniformly in the limits (seeded)."""
    spec = hand if isinstance(hand, HandSpec) else load_hand(hand)
    q = sample_valid_joint_angles(spec, int(n_configs), np.random.default_rng(seed))
    return HandprintDataset(spec.id, q, int(seed), int(handprint_points))
