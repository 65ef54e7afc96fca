"""Network blocks of the learned contact-map planners and the shared contact-map CVAE.

- :class:`StaticGraphDGCNN`: kNN graph computed once on the 6-D input (xyz + normal), edge
  feature concat(neighbour, centre), a chain of 1x1 layers with a max over neighbours after
  each, global mean feature tiled, fused by a last layer (docs/sources.md#ref-network, DRO-Grasp).
- :class:`TransformerEncoder`: pre-LN blocks with sinusoidal positional encoding by token
  index (computed on the fly, never a 653 MB buffer), full attention (paper) or windowed
  attention along the space-filling-curve order with shifted windows on odd layers (CPU
  variant, docs/sources.md#cpu-budget; a documented deviation).
- :class:`MAB`, :class:`PMA`, :class:`SAB`: Set-Transformer pooling.
- :class:`LatentEncoder` (ResNet FC -> mu, logvar) and :class:`AdaLNDecoder`.
- :class:`ContactMapCVAE`: input surface -> DGCNN -> kNN projection onto W -> (optional
  topology embedding concatenated to every token) -> transformer -> Phi; training posterior
  q(z | Phi, labels) by label embedding + PMA + SAB; AdaLN decoder(Phi, z) -> per-W-point
  zone logits. ``n_topologies = 0`` gives the unconditioned (GOAG-style) model.

Configs: :data:`PAPER_CONFIG` (supplementary Table of hyperparameters) and
:data:`SMALL_CPU_CONFIG` (trains in minutes on 2 cores).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import torch
import torch.nn.functional as F
from torch import nn

from cotograsp_gym.planners.pipeline.aligned import knn_project


@dataclass(frozen=True)
class NetConfig:
    """Sizes of :class:`ContactMapCVAE` (every field has its source in the config tables)."""

    n_classes: int = 23  # zones + 1 (Shadow 23, Allegro 21)
    n_topologies: int = 21  # 0 = unconditioned (GOAG-style)
    n_input_points: int = 2048  # N_P fed to the DGCNN
    n_workspace: int = 8192  # N_W
    dgcnn_k: int = 16
    dgcnn_widths: tuple[int, ...] = (64, 64, 128, 256, 512)
    feature_dim: int = 1024
    topology_dim: int = 64
    n_layers: int = 4
    n_heads: int = 8
    mlp_ratio: int = 4
    window: int = 0  # 0 = full attention; else windowed attention of this many tokens
    label_dims: tuple[int, int] = (128, 64)
    pool_heads: int = 8
    global_dim: int = 1024  # Z
    latent_hidden: int = 512
    latent_dim: int = 64  # psi
    decoder_hidden: int = 256
    knn_k: int = 5
    knn_scale_m: float = 1.0  # exp(-A / scale) weights; 1.0 = reference
    beta: float = 0.01  # reference beta_fixed (paper table says 0.1); from the first epoch

    @property
    def token_dim(self) -> int:
        return self.feature_dim + (self.topology_dim if self.n_topologies > 0 else 0)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> NetConfig:
        data = dict(data)
        for key in ("dgcnn_widths", "label_dims"):
            if key in data:
                data[key] = tuple(data[key])
        return cls(**data)

    def with_(self, **changes) -> NetConfig:
        return replace(self, **changes)


PAPER_CONFIG = NetConfig()  # supplementary Table; docs/sources.md#ref-network (89 M parameters for Shadow)
SMALL_CPU_CONFIG = NetConfig(  # ours: sized by measurements like docs/sources.md#cpu-budget on 2 shared cores
    n_input_points=256,
    n_workspace=1024,
    dgcnn_widths=(32, 32, 64),
    feature_dim=64,
    topology_dim=32,
    n_layers=2,
    n_heads=4,
    mlp_ratio=2,
    window=128,
    label_dims=(64, 32),
    pool_heads=4,
    global_dim=96,
    latent_hidden=96,
    latent_dim=16,
    decoder_hidden=96,
    knn_scale_m=0.05,
)


# --------------------------------------------------------------------------- DGCNN


class StaticGraphDGCNN(nn.Module):
    """(B, N, 6) -> (B, N, out_dim) point features on a graph built once from the input."""

    def __init__(self, widths=(64, 64, 128, 256, 512), out_dim: int = 1024, k: int = 16, in_dim: int = 6):
        super().__init__()
        self.k = k
        layers, previous = [], 2 * in_dim
        for width in widths:
            layers.append(nn.ModuleDict({"lin": nn.Linear(previous, width, bias=False), "bn": nn.BatchNorm1d(width)}))
            previous = width
        self.layers = nn.ModuleList(layers)
        self.fuse = nn.Linear(sum(widths) + widths[-1], out_dim, bias=False)
        self.fuse_bn = nn.BatchNorm1d(out_dim)

    @staticmethod
    def _bn(bn: nn.BatchNorm1d, x: torch.Tensor) -> torch.Tensor:
        shape = x.shape
        return bn(x.reshape(-1, shape[-1])).reshape(shape)

    def graph(self, x: torch.Tensor) -> torch.Tensor:
        """(B, N, 6) -> (B, N, k) indices of each point's k nearest neighbours in the 6-D input.

        The distance between two (point, normal) rows is unchanged by a rigid motion of
        both (points rotated and shifted, normals rotated, or all normals flipped), so the
        graph of an object surface is the same in every palm frame: a caller that feeds
        one point subset under many poses computes it once (:meth:`forward`'s ``index``)."""
        with torch.no_grad():
            return torch.cdist(x, x).topk(min(self.k, x.shape[1]), dim=-1, largest=False).indices

    def forward(self, x: torch.Tensor, index: torch.Tensor | None = None) -> torch.Tensor:
        """``index``: (B, N, k) or (1, N, k) (shared by the batch) neighbour indices from
        :meth:`graph`; None builds them from ``x``.

        The first layer acts on concat(neighbour, centre), so it is linear in each half:
        W [x_j; x_i] = W_a x_j + W_b x_i. Both halves are applied per point and only the
        neighbour half gathered per edge (k times fewer multiplications than applying W to
        every edge; the same numbers up to float rounding)."""
        batch, n, c = x.shape
        index = self.graph(x) if index is None else index.expand(batch, -1, -1)
        k = index.shape[-1]
        first = self.layers[0]["lin"].weight  # (width, 2c): neighbour columns, then centre columns
        neighbour_part = x @ first[:, :c].T  # (B, N, width)
        centre_part = x @ first[:, c:].T
        gathered = torch.gather(neighbour_part, 1, index.reshape(batch, -1, 1).expand(-1, -1, neighbour_part.shape[-1]))
        h = gathered.reshape(batch, n, k, -1) + centre_part[:, :, None]
        per_point = []
        for i, layer in enumerate(self.layers):
            if i:
                h = layer["lin"](h)
            h = F.leaky_relu(self._bn(layer["bn"], h), 0.2)
            per_point.append(h.max(dim=2).values)
        global_feature = per_point[-1].mean(dim=1, keepdim=True).expand(-1, n, -1)
        fused = self.fuse(torch.cat(per_point + [global_feature], dim=-1))
        return F.leaky_relu(self._bn(self.fuse_bn, fused), 0.2)


# --------------------------------------------------------------------------- transformer


def sinusoidal_encoding(length: int, dim: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """(length, dim) sinusoidal positional encoding by token index (Vaswani et al.)."""
    position = torch.arange(length, device=device, dtype=torch.float32)[:, None]
    half = (dim + 1) // 2
    frequency = torch.exp(torch.arange(half, device=device, dtype=torch.float32) * (-math.log(10000.0) / half))
    angles = position * frequency
    encoding = torch.cat([torch.sin(angles), torch.cos(angles)], dim=-1)[:, :dim]
    return encoding.to(dtype)


class Attention(nn.Module):
    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim, bias=False)
        self.out = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        q, k, v = self.qkv(x).reshape(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        y = F.scaled_dot_product_attention(q, k, v)
        return self.out(y.transpose(1, 2).reshape(b, n, d))


class TransformerBlock(nn.Module):
    """Pre-LN block; ``window > 0`` attends within windows of that many tokens, shifted by
    half a window when ``shift`` (so information crosses window borders every other layer)."""

    def __init__(self, dim: int, heads: int, mlp_ratio: int = 4, window: int = 0, shift: bool = False):
        super().__init__()
        self.norm1, self.norm2 = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.attention = Attention(dim, heads)
        self.mlp = nn.Sequential(nn.Linear(dim, mlp_ratio * dim), nn.GELU(), nn.Linear(mlp_ratio * dim, dim))
        self.window, self.shift = window, shift

    def _attend(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        w = self.window
        if w <= 0 or w >= n:
            return self.attention(x)
        if n % w:
            raise ValueError(f"windowed attention needs a token count divisible by the window {w}; got {n}")
        offset = w // 2 if self.shift else 0
        if offset:
            x = torch.roll(x, -offset, dims=1)
        y = self.attention(x.reshape(b * n // w, w, d)).reshape(b, n, d)
        return torch.roll(y, offset, dims=1) if offset else y

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self._attend(self.norm1(x))
        return x + self.mlp(self.norm2(x))


class TransformerEncoder(nn.Module):
    """(B, M, d) tokens + sinusoidal PE -> pre-LN blocks -> final LayerNorm."""

    def __init__(self, dim: int, layers: int, heads: int, mlp_ratio: int = 4, window: int = 0):
        super().__init__()
        self.blocks = nn.ModuleList(
            TransformerBlock(dim, heads, mlp_ratio, window, shift=bool(i % 2)) for i in range(layers)
        )
        self.norm = nn.LayerNorm(dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + sinusoidal_encoding(x.shape[1], x.shape[2], x.device, x.dtype)
        for block in self.blocks:
            x = block(x)
        return self.norm(x)


# --------------------------------------------------------------------------- set pooling


class MAB(nn.Module):
    """Multi-head attention block: LN(q), LN(kv) -> attention -> (+ q if dims match) -> LN -> FFN."""

    def __init__(self, dim_q: int, dim_kv: int, dim_out: int, heads: int, ffn_ratio: int = 4):
        super().__init__()
        self.heads = heads
        self.norm_q, self.norm_kv = nn.LayerNorm(dim_q), nn.LayerNorm(dim_kv)
        self.q, self.k, self.v = nn.Linear(dim_q, dim_out), nn.Linear(dim_kv, dim_out), nn.Linear(dim_kv, dim_out)
        self.o = nn.Linear(dim_out, dim_out)
        self.residual = dim_q == dim_out
        self.norm_out = nn.LayerNorm(dim_out)
        self.ffn = nn.Sequential(nn.Linear(dim_out, ffn_ratio * dim_out), nn.GELU(), nn.Linear(ffn_ratio * dim_out, dim_out))

    def forward(self, query: torch.Tensor, keys: torch.Tensor) -> torch.Tensor:
        b, nq, _ = query.shape
        kv = self.norm_kv(keys)
        q, k, v = self.q(self.norm_q(query)), self.k(kv), self.v(kv)
        h = self.heads

        def split(t):
            return t.reshape(b, t.shape[1], h, -1).transpose(1, 2)

        y = F.scaled_dot_product_attention(split(q), split(k), split(v)).transpose(1, 2).reshape(b, nq, -1)
        y = self.o(y)
        if self.residual:
            y = y + query
        return y + self.ffn(self.norm_out(y))


class PMA(nn.Module):
    """Pooling by multi-head attention with ``seeds`` learnable seeds: (B, N, d) -> (B, seeds, d)."""

    def __init__(self, dim: int, heads: int, seeds: int = 1):
        super().__init__()
        self.seed = nn.Parameter(torch.empty(1, seeds, dim))
        nn.init.xavier_uniform_(self.seed)
        self.mab = MAB(dim, dim, dim, heads)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.mab(self.seed.expand(x.shape[0], -1, -1), x)


class SAB(nn.Module):
    """Set attention block MAB(X, X), optionally changing the width."""

    def __init__(self, dim_in: int, dim_out: int, heads: int):
        super().__init__()
        self.mab = MAB(dim_in, dim_in, dim_out, heads)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.mab(x, x)


# --------------------------------------------------------------------------- CVAE


def kl_per_dim(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """(latent,) KL(q(z | x) || N(0, I)) per latent dimension, averaged over the batch.

    Args:
        mu, logvar: (B, latent) posterior parameters (logvar clamped to [-10, 10] as the
            reference loss does).
    """
    logvar = logvar.clamp(-10.0, 10.0)
    return (-0.5 * (1.0 + logvar - mu.pow(2) - logvar.exp())).mean(dim=0)


def kl_penalty(mu: torch.Tensor, logvar: torch.Tensor, free_bits_nats: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """(penalised KL, raw KL): both the mean over latent dimensions of the batch-mean KL (the
    the authors' code's scale, so beta keeps its meaning). With ``free_bits_nats`` = lambda > 0 each
    dimension's term is max(KL_d, lambda): below the floor the KL has no gradient, so the
    encoder may put up to lambda nats per dimension into z for free (Kingma et al. 2016)."""
    per_dim = kl_per_dim(mu, logvar)
    raw = per_dim.mean()
    if free_bits_nats > 0.0:
        return per_dim.clamp(min=free_bits_nats).mean(), raw
    return raw, raw


class ResnetBlockFC(nn.Module):
    def __init__(self, dim_in: int, dim_out: int, hidden: int):
        super().__init__()
        self.fc0, self.fc1 = nn.Linear(dim_in, hidden), nn.Linear(hidden, dim_out)
        nn.init.zeros_(self.fc1.weight)
        self.shortcut = nn.Linear(dim_in, dim_out, bias=False) if dim_in != dim_out else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.shortcut(x) + self.fc1(F.relu(self.fc0(F.relu(x))))


class LatentEncoder(nn.Module):
    """Global descriptor Z -> (mu, logvar) of q(z | Z); logvar clamped to [-10, 9]."""

    def __init__(self, dim_in: int, hidden: int, latent: int):
        super().__init__()
        self.block = ResnetBlockFC(dim_in, hidden, hidden)
        self.mu, self.logvar = nn.Linear(hidden, latent), nn.Linear(hidden, latent)
        nn.init.xavier_uniform_(self.mu.weight)
        nn.init.xavier_uniform_(self.logvar.weight)

    def forward(self, z_global: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = F.leaky_relu(self.block(z_global), 0.2)
        return self.mu(h), self.logvar(h).clamp(-10.0, 9.0)


class AdaLNDecoder(nn.Module):
    """(Phi (B, M, d), z (B, latent)) -> logits (B, M, classes): LN(Phi)(1 + gamma(z)) + beta(z) -> MLP."""

    def __init__(self, dim: int, latent: int, hidden: int, classes: int):
        super().__init__()
        self.norm = nn.LayerNorm(dim, elementwise_affine=False)
        self.modulation = nn.Linear(latent, 2 * dim)
        self.head = nn.Sequential(nn.Linear(dim, hidden), nn.ReLU(), nn.Linear(hidden, classes))

    def forward(self, phi: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        gamma, beta = self.modulation(z)[:, None].chunk(2, dim=-1)
        return self.head(self.norm(phi) * (1.0 + gamma) + beta)

    def forward_repeated(self, phi: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Several latents per Phi: phi (B, M, d), z (B r, latent) -> logits (B r, M, classes),
        rows i r .. i r + r - 1 decoding phi[i]; the same as ``forward(phi.repeat_interleave(r, 0), z)``
        with the LayerNorm of each Phi computed once."""
        r = z.shape[0] // phi.shape[0]
        if r * phi.shape[0] != z.shape[0]:
            raise ValueError(f"z has {z.shape[0]} rows, not a multiple of phi's {phi.shape[0]}")
        gamma, beta = self.modulation(z)[:, None].chunk(2, dim=-1)
        normed = self.norm(phi).repeat_interleave(r, dim=0)
        return self.head(torch.addcmul(beta, normed, 1.0 + gamma))


class ContactMapCVAE(nn.Module):
    """Contact-map CVAE over a fixed workspace W (see the module docstring).

    Args:
        config: sizes.
        workspace: (N_W, 3) W points in their curve order, stored as a buffer (it travels
            with the weights; its hash is checked by :mod:`.checkpoint`).
    """

    def __init__(self, config: NetConfig, workspace: torch.Tensor):
        super().__init__()
        if workspace.shape != (config.n_workspace, 3):
            raise ValueError(f"workspace must be ({config.n_workspace}, 3); got {tuple(workspace.shape)}")
        self.config = config
        self.register_buffer("workspace", workspace.float().clone())
        self.encoder = StaticGraphDGCNN(config.dgcnn_widths, config.feature_dim, config.dgcnn_k)
        self.topology = nn.Embedding(config.n_topologies, config.topology_dim) if config.n_topologies > 0 else None
        d = config.token_dim
        self.transformer = TransformerEncoder(d, config.n_layers, config.n_heads, config.mlp_ratio, config.window)
        self.label_embedding = nn.Sequential(
            nn.Linear(config.n_classes, config.label_dims[0]), nn.ReLU(), nn.Linear(*config.label_dims)
        )
        pool_dim = d + config.label_dims[1]
        self.pma = PMA(pool_dim, config.pool_heads)
        self.sab = SAB(pool_dim, config.global_dim, config.pool_heads)
        self.latent = LatentEncoder(config.global_dim, config.latent_hidden, config.latent_dim)
        self.decoder = AdaLNDecoder(d, config.latent_dim, config.decoder_hidden, config.n_classes)

    # surface: (B, N, 6) xyz + unit normals pointing out of the surface into free space
    def features(self, surface: torch.Tensor, topology: torch.Tensor | None = None,
                 graph: torch.Tensor | None = None) -> torch.Tensor:
        """Phi (B, N_W, token_dim); ``graph``: the DGCNN's neighbour indices if known
        (:meth:`StaticGraphDGCNN.forward`)."""
        point_features = self.encoder(surface, graph)
        tokens = knn_project(
            surface[..., :3], surface[..., 3:], point_features, self.workspace, self.config.knn_k,
            scale_m=self.config.knn_scale_m,
        )
        if self.topology is not None:
            if topology is None:
                raise ValueError("this model is topology-conditioned: pass topology indices")
            emb = self.topology(topology.clamp(0, self.config.n_topologies - 1))
            tokens = torch.cat([tokens, emb[:, None].expand(-1, tokens.shape[1], -1)], dim=-1)
        return self.transformer(tokens)

    def posterior(self, phi: torch.Tensor, labels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        onehot = F.one_hot(labels, self.config.n_classes).to(phi.dtype)
        pooled = self.pma(torch.cat([phi, self.label_embedding(onehot)], dim=-1))
        return self.latent(self.sab(pooled)[:, 0])

    def forward(self, surface, labels, topology=None):
        """Training pass: (logits (B, M, C), mu, logvar)."""
        phi = self.features(surface, topology)
        mu, logvar = self.posterior(phi, labels)
        z = mu + torch.exp(0.5 * logvar) * torch.randn_like(mu)
        return self.decoder(phi, z), mu, logvar

    def loss(self, surface, labels, topology=None, beta: float | None = None,
             free_bits_nats: float = 0.0) -> tuple[torch.Tensor, dict[str, float]]:
        """CE over all W points + beta * KL (mean over batch and latent dims, docs/sources.md#ref-loss).

        ``beta`` None = ``config.beta``; ``free_bits_nats`` > 0 floors each dimension's KL
        (:func:`kl_penalty`). ``parts["kl"]`` is the raw KL either way.
        """
        logits, mu, logvar = self(surface, labels, topology)
        ce = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), labels.reshape(-1))
        penalised, kl = kl_penalty(mu, logvar, free_bits_nats)
        total = ce + (self.config.beta if beta is None else beta) * penalised
        return total, {"loss": float(total.detach()), "ce": float(ce.detach()), "kl": float(kl.detach())}

    @torch.no_grad()
    def sample(self, surface, topology=None, generator: torch.Generator | None = None, phi=None) -> torch.Tensor:
        """Inference: z ~ N(0, I) -> argmax labels (B, N_W)."""
        phi = self.features(surface, topology) if phi is None else phi
        z = torch.randn(phi.shape[0], self.config.latent_dim, generator=generator, dtype=phi.dtype)
        return self.decoder(phi, z).argmax(dim=-1)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
