"""The D(R, O) network of DRO-Grasp (arXiv 2410.01702 Sec. III-B; ``model/network.py`` of
https://github.com/zhenyuwei2003/DRO-Grasp): per-point features of the robot cloud and of
the object cloud, cross-attention between the two sets, a CVAE latent z, and a kernel on
paired features that gives the N_R x N_O matrix of robot-object point distances.

- **encoders**: one DGCNN per cloud (xyz only), as DRO's ``model/encoder.py``;
- **cross-attention**: robot features attend to object features and the reverse, added as
  residuals (DRO ``model/transformer.py``, used as ``phi + transformer(phi, other)``); here one
  :class:`~cotograsp_gym.planners.pipeline.nets.MAB` block per direction;
- **CVAE**: in training the posterior sees the robot cloud *at the grasp* and the object
  (their xyz and cross-attended features), pooled to (mu, logvar); at inference z ~ N(0, I);
- **kernel**: an MLP on (robot feature + z, object feature + z) pairs with a softplus output
  (DRO ``model/mlp.py``: MLP [300, 100, 1], symmetrised over the pair order). Ours splits the
  first layer into a robot and an object half (W [a; b] = W_a a + W_b b, computed per point,
  then broadcast over pairs), which is the same function class as the concatenation, and
  does not symmetrise (robot and object features are different spaces here).

The checkpoint is weights only (``<hand>.pt``, ``torch.load(weights_only=True)``) plus
``<hand>.json`` metadata that records the weights' sha256, checked before loading.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from cotograsp_gym.planners.common.weights_checkpoint import load_weights, save_weights
from cotograsp_gym.planners.pipeline.checkpoint import CheckpointError  # noqa: F401 - what load_checkpoint raises
from cotograsp_gym.planners.pipeline.nets import MAB, LatentEncoder, StaticGraphDGCNN

CHECKPOINT_DIR = Path(__file__).resolve().parent / "checkpoints"


@dataclass(frozen=True)
class DROConfig:
    """Sizes of the D(R, O) network and of the clouds it reads.

    Attributes:
        n_robot_points: N_R.
        n_object_points: N_O.
        encoder_widths: DGCNN edge-convolution widths.
        encoder_k: DGCNN neighbours.
        emb_dim: per-point feature width.
        attention_heads: heads of the cross-attention blocks.
        latent_dim: CVAE latent width.
        kernel_hidden: hidden widths of the pair kernel.
    """

    n_robot_points: int
    n_object_points: int
    encoder_widths: tuple[int, ...]
    encoder_k: int
    emb_dim: int
    attention_heads: int
    latent_dim: int
    kernel_hidden: tuple[int, ...]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @staticmethod
    def from_dict(data: dict[str, Any]) -> DROConfig:
        fields = dict(data)
        for name in ("encoder_widths", "kernel_hidden"):
            fields[name] = tuple(int(v) for v in fields[name])
        return DROConfig(**fields)

    def with_(self, **changes: Any) -> DROConfig:
        return replace(self, **changes)


# DRO-Grasp's own sizes: 512 robot and 512 object points (data_utils/CMapDataset.py
# num_points), emb_dim 512 and latent_dim 64 (configs/model.yaml), kernel MLP [300, 100, 1]
# (model/mlp.py); DGCNN edge convolutions 64-64-128-256-512 on k = 32 neighbours
# (model/encoder.py Encoder); cross-attention of 1 block with 4 heads (model/transformer.py)
PAPER_CONFIG = DROConfig(
    n_robot_points=512, n_object_points=512, encoder_widths=(64, 64, 128, 256, 512), encoder_k=32,
    emb_dim=512, attention_heads=4, latent_dim=64, kernel_hidden=(300, 100),
)
# ours: sized to train in ~12 min per hand on one loaded CPU thread (README "Sizes"): 64
# robot and 64 object points, a step of 16 grasps 0.22 s against 0.83 s at 128 x 128
SMALL_CPU_CONFIG = DROConfig(
    n_robot_points=64, n_object_points=64, encoder_widths=(32, 32, 64), encoder_k=16,
    emb_dim=64, attention_heads=4, latent_dim=16, kernel_hidden=(64, 32),
)
CONFIGS = {"small": SMALL_CPU_CONFIG, "paper": PAPER_CONFIG}


class PairKernel(nn.Module):
    """(B, N_R, F), (B, N_O, F) -> (B, N_R, N_O) non-negative distances (softplus)."""

    def __init__(self, feature_dim: int, hidden: tuple[int, ...]):
        super().__init__()
        self.robot_in = nn.Linear(feature_dim, hidden[0])
        self.object_in = nn.Linear(feature_dim, hidden[0], bias=False)
        layers: list[nn.Module] = []
        for a, b in zip(hidden[:-1], hidden[1:]):
            layers += [nn.Linear(a, b), nn.ReLU()]
        layers.append(nn.Linear(hidden[-1], 1))
        self.head = nn.Sequential(*layers)

    def forward(self, robot: torch.Tensor, obj: torch.Tensor) -> torch.Tensor:
        pair = F.relu(self.robot_in(robot)[:, :, None, :] + self.object_in(obj)[:, None, :, :])
        return F.softplus(self.head(pair)[..., 0])


class PosteriorEncoder(nn.Module):
    """(B, N, 3 + F) points of the grasp (robot at the grasp + object) -> (mu, logvar)."""

    def __init__(self, feature_dim: int, latent_dim: int):
        super().__init__()
        width = 2 * latent_dim  # DRO model/network.py: CvaeEncoder output_channels = 2 x latent_dim
        self.points = nn.Sequential(nn.Linear(3 + feature_dim, feature_dim), nn.ReLU(), nn.Linear(feature_dim, width))
        # DRO model/network.py: LatentEncoder(in 2 x latent, hidden 4 x latent, out latent)
        self.latent = LatentEncoder(width, 4 * latent_dim, latent_dim)

    def forward(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.latent(self.points(points).max(dim=1).values)


class DRONetwork(nn.Module):
    """The D(R, O) CVAE (see the module docstring).

    Args:
        config: sizes.
    """

    def __init__(self, config: DROConfig):
        super().__init__()
        self.config = config
        c = config
        self.encoder_robot = StaticGraphDGCNN(c.encoder_widths, c.emb_dim, c.encoder_k, in_dim=3)
        self.encoder_object = StaticGraphDGCNN(c.encoder_widths, c.emb_dim, c.encoder_k, in_dim=3)
        self.attend_robot = MAB(c.emb_dim, c.emb_dim, c.emb_dim, c.attention_heads)
        self.attend_object = MAB(c.emb_dim, c.emb_dim, c.emb_dim, c.attention_heads)
        self.posterior = PosteriorEncoder(c.emb_dim, c.latent_dim)
        self.kernel = PairKernel(c.emb_dim + c.latent_dim, c.kernel_hidden)

    def features(self, robot_pc: torch.Tensor, object_pc: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, N_R, 3) robot cloud (centred inside), (B, N_O, 3) object -> cross-attended
        features (B, N_R, F), (B, N_O, F)."""
        robot_pc = robot_pc - robot_pc.mean(dim=1, keepdim=True)  # DRO configs/model.yaml center_pc: True
        robot = self.encoder_robot(robot_pc)
        obj = self.encoder_object(object_pc)
        return self.attend_robot(robot, obj), self.attend_object(obj, robot)

    def distances(self, robot: torch.Tensor, obj: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Features and z (B, latent) -> D (B, N_R, N_O) in metres."""
        zr = z[:, None, :].expand(-1, robot.shape[1], -1)
        zo = z[:, None, :].expand(-1, obj.shape[1], -1)
        return self.kernel(torch.cat([robot, zr], dim=-1), torch.cat([obj, zo], dim=-1))

    def forward(self, robot_pc: torch.Tensor, object_pc: torch.Tensor, target_pc: torch.Tensor,
                generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Training pass: (D, mu, logvar) with z drawn from the posterior of the grasp.

        Args:
            robot_pc: (B, N_R, 3) robot cloud at the initial configuration.
            object_pc: (B, N_O, 3) object cloud (object frame).
            target_pc: (B, N_R, 3) robot cloud at the grasp (object frame).
        """
        robot, obj = self.features(robot_pc, object_pc)
        grasp = torch.cat([torch.cat([target_pc, robot], dim=-1), torch.cat([object_pc, obj], dim=-1)], dim=1)
        mu, logvar = self.posterior(grasp)
        noise = torch.randn(mu.shape, generator=generator, dtype=mu.dtype)
        z = mu + torch.exp(0.5 * logvar) * noise
        return self.distances(robot, obj, z), mu, logvar

    @torch.no_grad()
    def sample(self, robot_pc: torch.Tensor, object_pc: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Inference: D (B, N_R, N_O) for given latents z (B, latent)."""
        robot, obj = self.features(robot_pc, object_pc)
        return self.distances(robot, obj, z)


def kl_divergence(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """(B, latent) -> (B,) KL(q(z | grasp) || N(0, I)) summed over the latent dimensions."""
    return -0.5 * (1.0 + logvar - mu.pow(2) - logvar.exp()).sum(dim=-1)


def checkpoint_path(hand_id: str) -> Path:
    """The shipped checkpoint of a hand (``.pt``; its metadata is the ``.json`` beside it)."""
    return CHECKPOINT_DIR / f"{hand_id}.pt"


def train_command(hand_id: str) -> str:
    """The command that trains the shipped checkpoint of a hand."""
    return f"python -m cotograsp_gym.planners.dro_style.train --hand {hand_id} --seed 0"


def save_checkpoint(model: DRONetwork, path: str | Path, metadata: dict[str, Any]) -> None:
    """Write ``<path>.pt`` (weights) and ``<path>.json`` (metadata + config + weights sha256)."""
    save_weights(model, model.config.to_dict(), path, metadata)


def load_checkpoint(path: str | Path, command: str) -> tuple[DRONetwork, dict[str, Any]]:
    """(model in eval mode, metadata) of ``<path>.pt`` + ``<path>.json``
    (:func:`~cotograsp_gym.planners.common.weights_checkpoint.load_weights`: a missing file
    names itself and ``command``; a damaged one or weights of another config are refused)."""
    return load_weights(path, lambda config: DRONetwork(DROConfig.from_dict(config)), command, "dro-style checkpoint")
