"""GenDexGrasp's contact-map CVAE on an object point cloud (docs/sources.md#gendexgrasp-cvae).

- **Encoder** q(z | object, map): a PointNet (shared 1x1 layers with batch norm and ReLU, a
  max over points) over every point's [xyz, normal, contact value] -> mu, log var.
- **Decoder** p(map | object, z): a per-point PointNet branch over [xyz, normal], a global
  branch on top of it pooled by max, the global feature and z tiled onto every point, then
  shared layers down to one sigmoid value per point.
- **Loss** (GenDexGrasp ``VAEAttnCriterion``): ``w_recon`` x the attention-weighted RMS
  error, per sample sqrt(sum_i a_i (c_i - c^_i)^2 / sum_i a_i) with a_i = exp(alpha c_i),
  averaged over the batch, plus ``w_kl`` x the KL to N(0, I) (summed over latent dims,
  averaged over the batch); ``w_kl`` grows by ``kl_anneal_factor`` every
  ``kl_anneal_every_epochs`` epochs (GenDexGrasp: x 1.5 every 2 epochs).

*Ours:* the normals are inputs too (GenDexGrasp: xyz only): the map's value depends on
which side of a thin part faces the hand, which the normal says; the points are centred on
their mean (translation-invariant input; GenDexGrasp feeds object-frame xyz of objects
centred by their dataset).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import torch
import torch.nn.functional as F
from torch import nn


@dataclass(frozen=True)
class CVAEConfig:
    """Sizes and training settings of :class:`ContactCVAE` (sources in :data:`PAPER_CONFIG`
    and :data:`SMALL_CPU_CONFIG`)."""

    n_points: int = 2048
    use_normals: bool = True
    encoder_widths: tuple[int, ...] = (64, 128, 512)
    latent_dim: int = 128
    decoder_point_widths: tuple[int, ...] = (64, 64)
    decoder_global_widths: tuple[int, ...] = (128, 512)
    decoder_widths: tuple[int, ...] = (512, 64, 64)
    recon_weight: float = 1000.0
    kl_weight: float = 0.05
    kl_anneal_factor: float = 1.5
    kl_anneal_every_epochs: int = 2
    attention_alpha: float = 3.0
    learning_rate: float = 1e-4
    batch_size: int = 128
    epochs: int = 36
    jitter_m: float = 0.001
    rotate: bool = False

    @property
    def point_dim(self) -> int:
        return 6 if self.use_normals else 3

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> CVAEConfig:
        data = dict(data)
        for key in ("encoder_widths", "decoder_point_widths", "decoder_global_widths", "decoder_widths"):
            if key in data:
                data[key] = tuple(int(v) for v in data[key])
        return cls(**data)

    def with_(self, **changes) -> CVAEConfig:
        return replace(self, **changes)


# GenDexGrasp's released model (ckpts/SqrtFullRobots/command.txt and inf_cvae.py): latent 128,
# encoder [4, 64, 128, 512], decoder point [3, 64, 64], global [64, 128, 512],
# decoder [64 + 512 + 128, 512, 64, 64, 1]; batch 128, 36 epochs, Adam lr 1e-4,
# lw_recon 1000, lw_kld 0.05 x 1.5 every 2 epochs, attention alpha 3; 2048 object points
# (CMapDataset object_npts) jittered by 1 mm (disturbance_sigma). Not trained here.
PAPER_CONFIG = CVAEConfig(use_normals=False)
# ours, the shipped checkpoint (README, "Choosing the defaults"): a quarter of the points and
# half the widest layers, so that it trains in minutes on one thread; lr 1e-3 for the few
# epochs that fit; random rotations of object + grasp about the object centre
SMALL_CPU_CONFIG = CVAEConfig(
    n_points=512,
    encoder_widths=(64, 128, 256),
    latent_dim=64,
    decoder_point_widths=(64, 64),
    decoder_global_widths=(128, 256),
    decoder_widths=(256, 64, 64),
    learning_rate=1e-3,
    batch_size=32,
    epochs=8,
    rotate=True,
)


def _pointwise(widths: list[int]) -> nn.ModuleList:
    layers = nn.ModuleList()
    for a, b in zip(widths[:-1], widths[1:]):
        conv = nn.Conv1d(a, b, 1)
        nn.init.xavier_normal_(conv.weight)  # GenDexGrasp PointNetCVAE: xavier_normal_ per conv
        layers.append(nn.ModuleDict({"conv": conv, "bn": nn.BatchNorm1d(b)}))
    return layers


def _run(layers: nn.ModuleList, x: torch.Tensor, last_relu: bool = False) -> torch.Tensor:
    """(B, C, N) through conv + BN (+ ReLU on all layers but the last unless ``last_relu``)."""
    for i, layer in enumerate(layers):
        x = layer["bn"](layer["conv"](x))
        if i < len(layers) - 1 or last_relu:
            x = F.relu(x)
    return x


class ContactCVAE(nn.Module):
    """Contact map CVAE (see the module docstring).

    Args:
        config: sizes.
    """

    def __init__(self, config: CVAEConfig):
        super().__init__()
        self.config = config
        c = config
        self.encoder = _pointwise([c.point_dim + 1, *c.encoder_widths])
        self.mu = nn.Linear(c.encoder_widths[-1], c.latent_dim)
        self.logvar = nn.Linear(c.encoder_widths[-1], c.latent_dim)
        self.point_branch = _pointwise([c.point_dim, *c.decoder_point_widths])
        self.global_branch = _pointwise([c.decoder_point_widths[-1], *c.decoder_global_widths])
        head_in = c.decoder_point_widths[-1] + c.decoder_global_widths[-1] + c.latent_dim
        self.head = _pointwise([head_in, *c.decoder_widths, 1])

    def _input(self, points: torch.Tensor, normals: torch.Tensor) -> torch.Tensor:
        centred = points - points.mean(dim=1, keepdim=True)
        parts = [centred, normals] if self.config.use_normals else [centred]
        return torch.cat(parts, dim=-1).transpose(1, 2)  # (B, C, N)

    def posterior(self, points: torch.Tensor, normals: torch.Tensor, contact: torch.Tensor):
        """(B, N, 3), (B, N, 3), (B, N) -> mu (B, Z), log var (B, Z)."""
        x = torch.cat([self._input(points, normals), contact[:, None, :]], dim=1)
        feature = _run(self.encoder, x).max(dim=2).values
        return self.mu(feature), self.logvar(feature)

    def decode(self, points: torch.Tensor, normals: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """(B, N, 3), (B, N, 3), (B, Z) -> (B, N) contact values in (0, 1)."""
        x = self._input(points, normals)
        local = _run(self.point_branch, x)
        pooled = _run(self.global_branch, local).max(dim=2, keepdim=True).values
        n = x.shape[2]
        fused = torch.cat([local, pooled.expand(-1, -1, n), z[:, :, None].expand(-1, -1, n)], dim=1)
        return torch.sigmoid(_run(self.head, fused))[:, 0]

    def forward(self, points, normals, contact, generator: torch.Generator | None = None):
        """Reconstruction through the posterior: (map (B, N), mu, log var)."""
        mu, logvar = self.posterior(points, normals, contact)
        noise = torch.randn(mu.shape, generator=generator, dtype=mu.dtype, device=mu.device)
        return self.decode(points, normals, mu + noise * torch.exp(0.5 * logvar)), mu, logvar

    @torch.no_grad()
    def sample(self, points: torch.Tensor, normals: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """Maps from the prior z ~ N(0, I): (B, N, 3), (B, N, 3) -> (B, N)."""
        z = torch.randn(points.shape[0], self.config.latent_dim, generator=generator, dtype=points.dtype,
                        device=points.device)
        return self.decode(points, normals, z)


def weighted_rmse(target: torch.Tensor, predicted: torch.Tensor, alpha: float) -> torch.Tensor:
    """(B, N), (B, N) -> (B,) GenDexGrasp's attention-weighted RMS error (weights exp(alpha c))."""
    weight = torch.exp(alpha * target)
    return torch.sqrt(((predicted - target) ** 2 * weight).sum(dim=1) / weight.sum(dim=1) + 1e-12)


def kl_divergence(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """(B, Z), (B, Z) -> (B,) KL(q || N(0, I)) summed over the latent dims."""
    return -0.5 * (1.0 + logvar - mu.pow(2) - logvar.exp()).sum(dim=-1)


def kl_weight_at(config: CVAEConfig, epoch: int) -> float:
    """The KL weight in (0-based) ``epoch``: GenDexGrasp's ``lw_kld`` x ``ann_temp`` after every
    ``ann_per_epochs`` epochs (0.05 x 1.5 every 2 epochs)."""
    return config.kl_weight * config.kl_anneal_factor ** (int(epoch) // max(1, config.kl_anneal_every_epochs))


def cvae_loss(model: ContactCVAE, points, normals, contact, kl_weight: float,
              generator: torch.Generator | None = None) -> tuple[torch.Tensor, dict[str, float]]:
    """The training loss of one batch and its parts."""
    predicted, mu, logvar = model(points, normals, contact, generator)
    recon = weighted_rmse(contact, predicted, model.config.attention_alpha).mean()
    kl = kl_divergence(mu, logvar).mean()
    loss = model.config.recon_weight * recon + kl_weight * kl
    return loss, {"loss": float(loss.detach()), "recon_rmse": float(recon.detach()), "kl": float(kl.detach()), "kl_weight": kl_weight}
