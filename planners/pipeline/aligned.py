"""Aligned distance, label projection onto the workspace and kNN feature projection.

Aligned distance (docs/sources.md#ref-aligned-distance; GenDexGrasp): for a source point x with unit normal n_x
(pointing from the surface into free space) and a query point y,

    A(x, y) = exp(gamma * (1 - cos)) * ||y - x||,   cos = (y - x) . n_x / (||y - x|| + 1e-5)

with gamma = 2: a point in front of the surface counts at its Euclidean distance, a lateral
one e^2 = 7.4x farther and one behind e^4 = 55x farther.

Memory: the authors' code builds dense (B, N, M, 3) tensors (6 GiB at 32 x 2048 x 8192). Here
(y - x) . n_x = y . n_x - x . n_x is a matmul, so only (B, N, m) scalars exist at once, for a
chunk of m query points (``chunk`` bounds m so that B * N * m <= ``MAX_ELEMENTS``).
"""

from __future__ import annotations

import torch

GAMMA = 2.0  # docs/sources.md#ref-aligned-distance / paper Table (aligned-distance scaling)
DELTA_S = 0.1  # docs/sources.md#ref-label-projection: D = sqrt(min A / delta_s)
CONTACT_THRESHOLD = 0.8  # docs/sources.md#ref-label-projection / paper epsilon (a contact value, not a length)
KNN_K = 5  # paper Table (projection kNN)
MAX_ELEMENTS = 8_000_000  # ours: at most 32 MB of float32 distances per chunk


def _chunks(n_batch: int, n_source: int, n_query: int, max_elements: int = MAX_ELEMENTS):
    rows = max(1, max_elements // max(1, n_batch * n_source))
    for start in range(0, n_query, rows):
        yield slice(start, min(n_query, start + rows))


def aligned_distance(x: torch.Tensor, nx: torch.Tensor, y: torch.Tensor, gamma: float = GAMMA) -> torch.Tensor:
    """Raw aligned distance A, dense: (B, N, 3), (B, N, 3), (B, M, 3) -> (B, N, M) in metres.

    Use it for small N x M; :func:`aligned_min` and :func:`aligned_knn` chunk over M.
    """
    d = torch.cdist(x, y)  # (B, N, M)
    along = torch.einsum("bmc,bnc->bnm", y, nx) - (x * nx).sum(-1, keepdim=True)
    cos = along / (d + 1e-5)
    return d * torch.exp(gamma * (1.0 - cos))


def _as_batched(y: torch.Tensor, batch: int) -> torch.Tensor:
    return y.expand(batch, -1, -1) if y.ndim == 2 else y


def aligned_min(x, nx, y, gamma: float = GAMMA, source_mask: torch.Tensor | None = None):
    """For each query y, the smallest A over the sources and its index (chunked).

    Args:
        x, nx: (B, N, 3) source points and unit normals.
        y: (M, 3) or (B, M, 3) query points.
        source_mask: (B, N) bool, sources allowed (others never match).

    Returns:
        a_min (B, M) and argmin (B, M).
    """
    batch, n = x.shape[:2]
    y = _as_batched(y, batch)
    out_a = torch.empty(batch, y.shape[1], dtype=x.dtype, device=x.device)
    out_i = torch.empty(batch, y.shape[1], dtype=torch.long, device=x.device)
    for part in _chunks(batch, n, y.shape[1]):
        a = aligned_distance(x, nx, y[:, part], gamma)
        if source_mask is not None:
            a = a.masked_fill(~source_mask[:, :, None], float("inf"))
        out_a[:, part], out_i[:, part] = a.min(dim=1)
    return out_a, out_i


def aligned_knn(x, nx, y, k: int = KNN_K, gamma: float = GAMMA):
    """The k smallest A per query and their source indices: (B, M, k) each (chunked)."""
    batch, n = x.shape[:2]
    y = _as_batched(y, batch)
    k = min(k, n)
    out_a = torch.empty(batch, y.shape[1], k, dtype=x.dtype, device=x.device)
    out_i = torch.empty(batch, y.shape[1], k, dtype=torch.long, device=x.device)
    for part in _chunks(batch, n, y.shape[1]):
        a = aligned_distance(x, nx, y[:, part], gamma).transpose(1, 2)  # (B, m, N)
        out_a[:, part], out_i[:, part] = torch.topk(a, k, dim=-1, largest=False)
    return out_a, out_i


def contact_value(a_min: torch.Tensor, normalise: bool = True) -> torch.Tensor:
    """docs/sources.md#ref-label-projection: c = 1 - 2 (sigmoid(4 (D - 0.2)) - 0.5), D = sqrt(A / 0.1), in [0, 1].

    ``normalise`` min-max normalises c over the M query points of each sample, as the
    reference does (a no-op when some query is within A <= 4 mm and another is far).
    """
    d = torch.sqrt(a_min.clamp_min(0.0) / DELTA_S)
    c = (1.0 - 2.0 * (torch.sigmoid(4.0 * (d - 0.2)) - 0.5)).clamp(0.0, 1.0)
    if normalise:
        lo, hi = c.min(dim=-1, keepdim=True).values, c.max(dim=-1, keepdim=True).values
        c = torch.where(hi > lo, (c - lo) / (hi - lo).clamp_min(1e-12), c)
    return c


@torch.no_grad()
def project_labels(
    points: torch.Tensor,
    normals: torch.Tensor,
    labels: torch.Tensor,
    workspace: torch.Tensor,
    zones=None,
    threshold: float = CONTACT_THRESHOLD,
    normalise: bool = True,
    gamma: float = GAMMA,
) -> torch.Tensor:
    """Zone label map over W from labelled source points (docs/sources.md#ref-label-projection, paper Lambda_m).

    Args:
        points, normals: (B, N, 3) source surface (e.g. posed handprints, palm frame).
        labels: (B, N) or (N,) zone index per source point (0 = none).
        workspace: (M, 3) W points.
        zones: zones that may be projected (a template); None = every non-zero zone.
        threshold: contact-value threshold (0.8).

    Returns:
        (B, M) long: each W point takes the zone of its aligned-nearest target source point
        when the contact value reaches ``threshold``, else 0. A sample with no target point
        gets all zeros.
    """
    batch = points.shape[0]
    labels = labels.expand(batch, -1) if labels.ndim == 1 else labels
    target = labels > 0
    if zones is not None:
        target &= torch.isin(labels, torch.as_tensor(list(zones), dtype=labels.dtype, device=labels.device))
    a_min, index = aligned_min(points, normals, workspace, gamma, source_mask=target)
    finite = torch.isfinite(a_min)
    c = contact_value(torch.where(finite, a_min, torch.full_like(a_min, 1e3)), normalise)
    out = torch.gather(labels, 1, index)
    return torch.where((c >= threshold) & finite & target.any(dim=1, keepdim=True), out, torch.zeros_like(out))


def knn_project(
    points: torch.Tensor,
    normals: torch.Tensor,
    features: torch.Tensor,
    workspace: torch.Tensor,
    k: int = KNN_K,
    gamma: float = GAMMA,
    scale_m: float = 1.0,
) -> torch.Tensor:
    """Per-point features pulled onto W (docs/sources.md#ref-feature-projection, paper eq. features_projection).

    F_W[j] = (1 / k) sum_{i in kNN_A(w_j)} f_i exp(-A(p_i, w_j) / scale_m): unnormalised
    weights, so the features of W points far from the surface decay. ``scale_m = 1`` is the
    reference (A in metres, so the weights stay ~1: nearly a plain mean); a few cm makes the
    decay the paper describes actually happen (our small config). Neighbours are found
    without gradient; gradients flow to ``features``.

    Args:
        points, normals: (B, N, 3) input surface.
        features: (B, N, F).
        workspace: (M, 3).

    Returns:
        (B, M, F).
    """
    with torch.no_grad():
        a, index = aligned_knn(points, normals, workspace, k, gamma)
        weight = torch.exp(-a / scale_m) / a.shape[-1]  # (B, M, k)
    batch, m, kk = index.shape
    gathered = torch.gather(
        features, 1, index.reshape(batch, m * kk, 1).expand(-1, -1, features.shape[-1])
    ).reshape(batch, m, kk, -1)
    return (gathered * weight[..., None]).sum(dim=2)
