"""The CoToGrasp training data: handprints x templates, labelled on W once per template.

Every handprint is projected onto W once per template of the hand: only the template's
zones may label W (the aligned distance, contact value with threshold 0.8, as
``project_labels(zones=...)`` does, but in one pass per handprint: the per-zone minimum
aligned distance, then per template the minimum over its zones). Used by the trainer
(:mod:`cotograsp_gym.planners.cotograsp.train`) and by the calibration (:mod:`cotograsp_gym.planners.cotograsp.calibration`),
which regenerates the held-out handprints of a checkpoint.
"""

from __future__ import annotations

import torch

from cotograsp_gym.hands import load_hand
from cotograsp_gym.taxonomy import get_topology
from cotograsp_gym.planners.pipeline.aligned import (
    CONTACT_THRESHOLD,
    GAMMA,
    _chunks,
    aligned_distance,
    contact_value,
)
from cotograsp_gym.planners.pipeline.training import prepare_handprints

LABEL_CHUNK = 32  # ours: handprints per projection call (the (B, Z + 1, M) buffer bounds memory)


def template_sampling_weights(hand: str, balance: str = "group") -> torch.Tensor:
    """(T,) probabilities of drawing each template of the hand (per-hand index order) in a step.

    ``"uniform"``: 1 / T each. ``"group"``: every functional group (Power, Precision,
    Object-Specific; :mod:`cotograsp_gym.taxonomy`) gets the same share, split evenly among
    its templates, so the small-contact Precision templates are drawn as often as a group as
    the Power wraps (Shadow: 9 Power, 7 Precision, 5 Object-Specific templates).
    """
    spec = load_hand(hand)
    if balance == "uniform":
        return torch.full((len(spec.topology_ids),), 1.0 / len(spec.topology_ids))
    if balance != "group":
        raise ValueError(f"unknown template balance {balance!r}; valid: uniform, group")
    groups = [get_topology(t).group for t in spec.topology_ids]
    counts = {g: groups.count(g) for g in set(groups)}
    weights = torch.tensor([1.0 / (len(counts) * counts[g]) for g in groups])
    return weights / weights.sum()


def template_groups(hand: str) -> list[str]:
    """The functional group of each template of the hand (per-hand index order)."""
    return [get_topology(t).group for t in load_hand(hand).topology_ids]


def template_membership(hand: str) -> torch.Tensor:
    """(T, zones + 1) bool: which zones each template of the hand (per-hand index order) has."""
    spec = load_hand(hand)
    member = torch.zeros(len(spec.topology_ids), spec.n_zones + 1, dtype=torch.bool)
    for t, topology in enumerate(spec.topology_ids):
        member[t, list(spec.template_zones(topology))] = True
    return member


@torch.no_grad()
def project_template_labels(points, normals, zones, workspace, membership, threshold: float = CONTACT_THRESHOLD, gamma: float = GAMMA):
    """(B, T, M) labels: for every template, what ``project_labels(..., zones=template)`` gives.

    One dense pass per chunk: per W point the minimum aligned distance within each zone
    (B, Z + 1, M) and the zone's arg-min source; per template the minimum over its zones.
    """
    b, n, _ = points.shape
    m = workspace.shape[0]
    n_zones = membership.shape[1]
    zone_min = torch.full((b, n_zones, m), float("inf"))
    y = workspace[None].expand(b, -1, -1)
    for part in _chunks(b, n, m):
        a = aligned_distance(points, normals, y[:, part], gamma)  # (B, N, m)
        for z in range(1, n_zones):
            mask = zones == z
            if mask.any():
                zone_min[:, z, part] = a[:, mask].min(dim=1).values
    out = torch.zeros(b, membership.shape[0], m, dtype=torch.long)
    for t in range(membership.shape[0]):
        allowed = zone_min.masked_fill(~membership[t][None, :, None], float("inf"))
        a_min, zone = allowed.min(dim=1)  # (B, M): the nearest template point's zone
        finite = torch.isfinite(a_min)
        c = contact_value(torch.where(finite, a_min, torch.full_like(a_min, 1e3)))
        out[:, t] = torch.where((c >= threshold) & finite, zone, torch.zeros_like(zone))
    return out


def prepare(hand: str, n_configs: int, held_out: int, n_workspace: int, n_input: int, seed: int, workspace=None):
    """Data set, W, inputs (n, N_P, 6), labels (n, T, N_W) per template, n_train
    (= n - held_out). ``workspace``: a given (M, 3) W (a warm start's) instead of a new one."""
    membership = template_membership(hand)

    def project(points, normals, zones, workspace):
        return project_template_labels(points, normals, zones, workspace, membership).to(torch.int8)

    return prepare_handprints(hand, n_configs, held_out, n_workspace, n_input, seed, project, LABEL_CHUNK, workspace)
