"""Hand structure read from the compiled model: digits, chains, body-frame points posed by FK.

Everything here is derived from the hand's standalone ``MjModel`` and its handprint (no hand
is named): a *digit* is the subtree under one child of the palm; a *palm zone* is a zone
with handprint points on the palm body; the palm group is every body carrying a palm zone.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch
from numpy.typing import NDArray

from cotograsp_gym.hands import HandSpec, load_hand
from cotograsp_gym.hands.handprint import Handprint, hand_body_names, load_handprint


@dataclass(frozen=True, eq=False)
class HandStructure:
    """Kinematic structure of one hand, bodies in :func:`hand_body_names` order (palm = 0).

    Attributes:
        body_names: (n_bodies,) body names.
        digit_of_body: (n_bodies,) digit index of each body, -1 for the palm.
        digit_roots: (n_digits,) body index of each digit's root (a child of the palm).
        chain_mask: (n_bodies, J) True where joint j moves body b (j's body is b or an
            ancestor of b).
        palm_zones: zones with handprint points on the palm body.
    """

    body_names: tuple[str, ...]
    digit_of_body: NDArray[np.int64]
    digit_roots: NDArray[np.int64]
    chain_mask: NDArray[np.bool_]
    palm_zones: frozenset[int]

    def body(self, name: str) -> int:
        if name not in self.body_names:
            raise ValueError(f"unknown body {name!r}; bodies: {', '.join(self.body_names)}")
        return self.body_names.index(name)


@lru_cache(maxsize=8)
def _structure(hand_id: str) -> HandStructure:
    hand = load_hand(hand_id)
    model = hand.standalone_model
    names = hand_body_names(hand)
    n = len(names)
    parent = np.array([int(model.body_parentid[b + 1]) - 1 for b in range(n)])  # palm's parent: -1
    digit_roots = np.array([b for b in range(1, n) if parent[b] == 0], dtype=np.int64)
    digit = np.full(n, -1, dtype=np.int64)
    for b in range(1, n):
        root = b
        while parent[root] != 0:
            root = parent[root]
        digit[b] = int(np.flatnonzero(digit_roots == root)[0])
    ancestors = np.zeros((n, n), dtype=bool)  # ancestors[b, a]: a is b or an ancestor of b
    for b in range(n):
        a = b
        while a >= 0:
            ancestors[b, a] = True
            a = parent[a]
    joint_body = np.array([int(model.jnt_bodyid[j]) - 1 for j in range(model.njnt)])
    chain = ancestors[:, joint_body]
    handprint = load_handprint(hand, kind="learning")
    palm_zones = frozenset(int(z) for z in np.unique(handprint.zone[handprint.body_index == 0]) if z > 0)
    return HandStructure(names, digit, digit_roots, chain, palm_zones)


def hand_structure(hand: HandSpec | str) -> HandStructure:
    """The (cached) :class:`HandStructure` of a hand."""
    return _structure(hand.id if isinstance(hand, HandSpec) else hand)


def group_name(structure: HandStructure, body: int, zone: int) -> str:
    """Body group of a contact: the palm group for palm zones, else the digit root's name."""
    if zone in structure.palm_zones or structure.digit_of_body[body] < 0:
        return structure.body_names[0]
    return structure.body_names[structure.digit_roots[structure.digit_of_body[body]]]


def zone_body_points(handprint: Handprint, zone: int) -> dict[int, NDArray[np.int64]]:
    """Handprint point indices of one zone, split by body: body index -> (k,) indices."""
    rows = np.flatnonzero(handprint.zone == zone)
    return {int(b): rows[handprint.body_index[rows] == b] for b in np.unique(handprint.body_index[rows])}


def pose_body_points(
    transforms: torch.Tensor, body_index: torch.Tensor, points_body: torch.Tensor, normals_body: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Pose body-frame points by body transforms.

    Args:
        transforms: (B, n_bodies, 4, 4) palm-frame body poses.
        body_index: (P,) or (B, P) body of each point.
        points_body: (P, 3) or (B, P, 3) body-frame points.
        normals_body: optional normals of the same shape (rotated only).

    Returns:
        (B, P, 3) points and (B, P, 3) normals (None without normals), palm frame.
    """
    if body_index.ndim == 1:
        selected = transforms[:, body_index]  # (B, P, 4, 4)
    else:
        selected = torch.gather(transforms, 1, body_index[..., None, None].expand(-1, -1, 4, 4))
    rotation, translation = selected[..., :3, :3], selected[..., :3, 3]
    if points_body.ndim == 2:
        points = torch.einsum("bpij,pj->bpi", rotation, points_body) + translation
        normals = None if normals_body is None else torch.einsum("bpij,pj->bpi", rotation, normals_body)
    else:
        points = torch.einsum("bpij,bpj->bpi", rotation, points_body) + translation
        normals = None if normals_body is None else torch.einsum("bpij,bpj->bpi", rotation, normals_body)
    return points, normals
