"""Force-closure check on contact points (paper supp. D, docs/sources.md#ref-checks item 3).

Each contact i at b_i with inward unit normal n_i (into the object) gets a linearised
friction cone of ``N_EDGES`` distinct edges f = normalise(mu cos(th) t1 + mu sin(th) t2 + n),
th = 2 pi j / N_EDGES (the authors' code's linspace repeats its end point: 7 distinct edges of 8;
we use 8 distinct ones). Wrenches (f, (b - c) x f / r_max) about the contact centroid c, with
torque arms divided by the largest contact-to-centre distance. The grasp is force closure
when the origin lies strictly inside the convex hull of all wrenches (Qhull); the epsilon
quality is the distance from the origin to the nearest hull facet (0 when not inside).
Fewer than two contacts, or a degenerate (flat) hull, is not force closure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, QhullError, cKDTree

MU = 0.3  # paper supp. D / docs/sources.md#ref-checks
N_EDGES = 8  # docs/sources.md#ref-checks (8 requested; here all distinct)
SNAP_DISTANCE_M = 0.03  # docs/sources.md#ref-checks: barycentres farther than 3 cm from the object are dropped
INSIDE_TOLERANCE = 1e-9  # ours: facet offsets must be below -tol (strict interior)


def _tangents(normals: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    helper = np.where(np.abs(normals[:, :1]) > 0.9, np.array([[0.0, 1.0, 0.0]]), np.array([[1.0, 0.0, 0.0]]))
    t1 = np.cross(normals, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return t1, np.cross(normals, t1)


def contact_wrenches(
    points: NDArray[np.float64], inward_normals: NDArray[np.float64], centre=None, mu: float = MU, n_edges: int = N_EDGES
) -> NDArray[np.float64]:
    """(K * n_edges, 6) primitive wrenches of K frictional point contacts."""
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(inward_normals, dtype=np.float64)
    normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    centre = points.mean(axis=0) if centre is None else np.asarray(centre, dtype=np.float64)
    t1, t2 = _tangents(normals)
    theta = 2.0 * np.pi * np.arange(n_edges) / n_edges
    forces = normals[:, None] + mu * (np.cos(theta)[None, :, None] * t1[:, None] + np.sin(theta)[None, :, None] * t2[:, None])
    forces /= np.linalg.norm(forces, axis=-1, keepdims=True)  # (K, E, 3)
    arms = points - centre
    scale = max(float(np.linalg.norm(arms, axis=1).max()), 1e-9)
    torques = np.cross((arms / scale)[:, None], forces)
    return np.concatenate([forces, torques], axis=-1).reshape(-1, 6)


def force_closure_quality(points, inward_normals, centre=None, mu: float = MU, n_edges: int = N_EDGES) -> tuple[bool, float]:
    """(is force closure, epsilon quality) of frictional point contacts."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) < 2:
        return False, 0.0
    wrenches = contact_wrenches(points, inward_normals, centre, mu, n_edges)
    try:
        hull = ConvexHull(wrenches)
    except (QhullError, ValueError):  # flat in wrench space: cannot contain the origin strictly
        return False, 0.0
    offsets = hull.equations[:, -1]  # facet: normal . x + offset <= 0 inside
    if np.all(offsets < -INSIDE_TOLERANCE):
        return True, float(np.min(-offsets))
    return False, 0.0


@dataclass(frozen=True)
class Contacts:
    """Per-zone contacts of a label map: zone ids, snapped points, inward normals (object frame of the caller)."""

    zones: NDArray[np.int64]
    points: NDArray[np.float64]
    inward_normals: NDArray[np.float64]


def label_contacts(
    workspace: NDArray, labels: NDArray, object_points: NDArray, object_inward_normals: NDArray,
    tree: cKDTree | None = None, snap_distance_m: float = SNAP_DISTANCE_M,
) -> Contacts:
    """Barycentre of the W points of each predicted zone, snapped to the nearest object point.

    All arrays in the same frame (the hand frame at inference). Zone 0 and barycentres
    farther than ``snap_distance_m`` from the object are dropped.
    """
    labels = np.asarray(labels)
    zones = np.unique(labels[labels > 0])
    if len(zones) == 0:
        return Contacts(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)))
    workspace = np.asarray(workspace, dtype=np.float64)
    centres = np.stack([workspace[labels == z].mean(axis=0) for z in zones])
    tree = tree or cKDTree(object_points)
    distance, index = tree.query(centres)
    keep = distance <= snap_distance_m
    return Contacts(zones[keep].astype(np.int64), np.asarray(object_points)[index[keep]], np.asarray(object_inward_normals)[index[keep]])


def check_label_force_closure(workspace, labels, object_points, object_inward_normals, tree=None, mu: float = MU) -> tuple[bool, float, Contacts]:
    """Force closure of a predicted label map (contacts from :func:`label_contacts`, wrenches
    about the object centre = mean of its points, as the authors' code does)."""
    contacts = label_contacts(workspace, labels, object_points, object_inward_normals, tree)
    ok, epsilon = force_closure_quality(contacts.points, contacts.inward_normals, np.asarray(object_points).mean(axis=0), mu)
    return ok, epsilon, contacts
