"""The CoToGrasp model: :class:`~cotograsp_gym.planners.pipeline.nets.ContactMapCVAE` with a topology
(template) embedding concatenated to every W token, predicting the zone label map over W of
the requested template.

Training shares the template-independent part per handprint (docs/sources.md#cpu-budget): the DGCNN features
and their kNN projection onto W are computed once per handprint; only the embedding
concatenation, the transformer, the posterior and the decoder run per (handprint, template).
:func:`template_batch_loss` does exactly that.
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F

from cotograsp_gym.planners.pipeline.aligned import knn_project
from cotograsp_gym.planners.pipeline.model_family import ModelFamily
from cotograsp_gym.planners.pipeline.nets import ContactMapCVAE, kl_penalty

CHECKPOINT_DIR = Path(__file__).parent / "checkpoints"
FAMILY = ModelFamily("cotograsp", CHECKPOINT_DIR, conditioned=True)

cotograsp_config = FAMILY.config  # (hand, size) -> NetConfig: classes = zones + 1, topologies = its templates
build_model = FAMILY.build
checkpoint_path = FAMILY.checkpoint_path
train_command = FAMILY.train_command


def projected_features(model: ContactMapCVAE, surface: torch.Tensor, graph: torch.Tensor | None = None) -> torch.Tensor:
    """Template-independent tokens (B, N_W, feature_dim): DGCNN -> kNN projection onto W.

    ``graph``: the DGCNN's (1 or B, N_P, k) neighbour indices when the caller has them (one
    point subset under many poses has one graph: ``StaticGraphDGCNN.graph``)."""
    cfg = model.config
    point_features = model.encoder(surface, graph)
    return knn_project(surface[..., :3], surface[..., 3:], point_features, model.workspace, cfg.knn_k, scale_m=cfg.knn_scale_m)


def conditioned_features(model: ContactMapCVAE, tokens: torch.Tensor, topology: torch.Tensor) -> torch.Tensor:
    """Phi (B, N_W, token_dim) from projected tokens and per-sample topology indices
    (the same computation as ``ContactMapCVAE.features`` after the projection)."""
    emb = model.topology(topology.clamp(0, model.config.n_topologies - 1))
    tokens = torch.cat([tokens, emb[:, None].expand(-1, tokens.shape[1], -1)], dim=-1)
    return model.transformer(tokens)


def template_batch_loss(model: ContactMapCVAE, surface: torch.Tensor, labels: torch.Tensor, topologies: torch.Tensor,
                        beta: float | None = None, free_bits_nats: float = 0.0):
    """CE + beta KL over H handprints x K templates, the encoder run once per handprint.

    ``beta`` None = ``config.beta``; ``free_bits_nats`` > 0 floors each latent dimension's
    KL (:func:`~cotograsp_gym.planners.pipeline.nets.kl_penalty`); ``parts["kl"]`` is the raw KL.

    Args:
        surface: (H, N_P, 6) handprints.
        labels: (H, K, N_W) long, target label map of each (handprint, template).
        topologies: (K,) or (H, K) template indices.

    Returns:
        (loss, parts) as :meth:`ContactMapCVAE.loss`; the logits are over H * K samples.
    """
    h, k, m = labels.shape
    tokens = projected_features(model, surface)  # (H, M, F): once per handprint
    tokens = tokens.repeat_interleave(k, dim=0)  # (H K, M, F)
    topo = topologies.expand(h, k) if topologies.ndim == 1 else topologies
    phi = conditioned_features(model, tokens, topo.reshape(-1))
    y = labels.reshape(h * k, m)
    mu, logvar = model.posterior(phi, y)
    z = mu + torch.exp(0.5 * logvar) * torch.randn_like(mu)
    logits = model.decoder(phi, z)
    ce = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), y.reshape(-1))
    penalised, kl = kl_penalty(mu, logvar, free_bits_nats)
    total = ce + (model.config.beta if beta is None else beta) * penalised
    return total, {"loss": float(total.detach()), "ce": float(ce.detach()), "kl": float(kl.detach())}
