"""Annealed Metropolis-adjusted gradient steps with contact resampling (DexGraspNet / DFC).

One iteration, batched over B grasps (docs/sources.md#dexgraspnet-annealing, DexGraspNet's "Annealing"):

1. **Gradient proposal.** ``v <- mu * mean_batch(g^2) + (1 - mu) * v`` (mu = 0.98) and
   ``x' = x - s_t * g / (sqrt(v) + 1e-6)``: an RMSProp-normalised step, so every coordinate
   moves about s_t per iteration (metres for t, radians for q). Optionally plus Gaussian
   noise ``noise * s_t * N(0, 1)`` (DFC's Langevin term, docs/sources.md#dfc-langevin; DexGraspNet: none).
2. **Contact resampling.** Each of the K contact indices is redrawn uniformly with
   probability ``switch_probability`` (DexGraspNet 0.5, its allegro branch 0.1; ours 0.1:
   with 0.5, 94 % of the proposals move a contact, most are rejected and the pose step with
   them, which a 300-iteration run cannot afford; SR 75 % vs 55 %, README).
3. **Metropolis acceptance.** The proposal (pose and contacts together) is accepted where
   ``u < exp((E - E') / T_t)``; rejected grasps keep their state and gradient.

Schedules: ``s_t = s_0 decay^(t / (step_period n_iter))`` and
``T_t = T_0 decay^(t / (temperature_period n_iter))``: periods are fractions of the run, so a
shorter run keeps the shape of the schedule. DexGraspNet: s_0 = 0.005, T_0 = 18, decay 0.95
every 50 (step) and 30 (temperature) of its 6000 iterations, i.e. fractions 0.0083 and 0.005.
We keep the temperature fraction and s_0, and decay the step 12x slower (fraction 0.1): in a
few hundred iterations DexGraspNet's fraction shrinks the step 100-fold before the contacts
reach the surface (SR 55 % vs 75 % on default-quick, README). Decay is applied continuously
(``t / period``, not ``floor``: with periods of a few iterations the staircase would be an
artefact). One energy and gradient evaluation per iteration (the proposal's, which is the
next state's if accepted).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from cotograsp_gym.planners.dfc.energy import EnergyTerms


@dataclass(frozen=True)
class AnnealingConfig:
    """Optimiser settings (sources in the module docstring and planners/dfc/README.md)."""

    n_iter: int = 300  # ours: SR 57 / 75 / 75 % at 200 / 300 / 600 (README); DexGraspNet 6000
    step_size: float = 0.005  # DexGraspNet s_0
    step_period: float = 0.1  # ours (README); DexGraspNet stepsize_period 50 / 6000 = 0.0083
    starting_temperature: float = 18.0  # DexGraspNet T_0 (Shadow; allegro branch 3)
    temperature_period: float = 30 / 6000  # DexGraspNet annealing_period 30 of n_iter 6000
    decay: float = 0.95  # DexGraspNet temperature_decay (also the step-size decay)
    mu: float = 0.98  # DexGraspNet RMSProp mu
    switch_probability: float = 0.1  # ours (README); DexGraspNet 0.5 (its allegro branch 0.1)
    noise: float = 0.0  # DexGraspNet: no Langevin noise; DFC: noise_size 0.1 (relative here)
    history_every: int = 1  # record the energy curve every this many iterations

    def step_at(self, t: int) -> float:
        return self.step_size * self.decay ** (t / (self.step_period * self.n_iter))

    def temperature_at(self, t: int) -> float:
        return self.starting_temperature * self.decay ** (
            t / (self.temperature_period * self.n_iter)
        )


@dataclass
class OptimizationResult:
    """Final state of every grasp and the energy curve.

    Attributes:
        pose: (B, 9 + J) final pose vectors.
        contacts: (B, K) final contact indices.
        terms: final :class:`EnergyTerms` (detached).
        history: per recorded iteration: iteration, step size, temperature, acceptance
            rate and the batch min / median / mean of the total and of every term.
    """

    pose: torch.Tensor
    contacts: torch.Tensor
    terms: EnergyTerms
    history: list[dict[str, float]]


EnergyFunction = Callable[[torch.Tensor, torch.Tensor], EnergyTerms]


def _evaluate(
    energy: EnergyFunction, pose: torch.Tensor, contacts: torch.Tensor
) -> tuple[EnergyTerms, torch.Tensor]:
    pose = pose.detach().requires_grad_(True)
    terms = energy(pose, contacts)
    (grad,) = torch.autograd.grad(terms.total.sum(), pose)
    # A non-finite gradient of one grasp would poison the batch-wide RMSProp average.
    return terms.detach(), torch.nan_to_num(grad, nan=0.0, posinf=0.0, neginf=0.0)


def _record(
    t: int, step: float, temperature: float, accept_rate: float, terms: EnergyTerms
) -> dict[str, float]:
    row = {
        "iteration": t,
        "step_size": step,
        "temperature": temperature,
        "accept_rate": accept_rate,
    }
    for name, value in terms._asdict().items():
        value = value.double()
        row[f"{name}_min"] = float(value.min())
        row[f"{name}_median"] = float(value.median())
        row[f"{name}_mean"] = float(value.mean())
    return row


def anneal(
    energy: EnergyFunction,
    pose: torch.Tensor,
    contacts: torch.Tensor,
    n_candidates: int,
    config: AnnealingConfig,
    generator: torch.Generator,
) -> OptimizationResult:
    """Minimise ``energy`` from (pose, contacts) by annealed Metropolis-adjusted steps.

    Args:
        energy: (B, 9 + J) poses, (B, K) contacts -> EnergyTerms.
        pose: (B, 9 + J) initial poses.
        contacts: (B, K) initial contact indices in [0, n_candidates).
        n_candidates: number of contact candidates.
        config: optimiser settings.
        generator: source of every random draw (seeded by the caller).
    """
    device = pose.device
    pose, contacts = pose.detach().clone(), contacts.clone()
    terms, grad = _evaluate(energy, pose, contacts)
    ema = torch.zeros(pose.shape[1], dtype=pose.dtype, device=device)
    history = [_record(0, config.step_at(0), config.temperature_at(0), 1.0, terms)]
    for t in range(config.n_iter):
        step = config.step_at(t)
        ema = config.mu * (grad * grad).mean(dim=0) + (1.0 - config.mu) * ema
        proposal = pose - step * grad / (ema.sqrt() + 1e-6)
        if config.noise > 0.0:
            proposal = proposal + config.noise * step * torch.randn(
                pose.shape, generator=generator, dtype=pose.dtype, device=device
            )
        switch = (
            torch.rand(contacts.shape, generator=generator, device=device)
            < config.switch_probability
        )
        redrawn = torch.randint(n_candidates, contacts.shape, generator=generator, device=device)
        proposed_contacts = torch.where(switch, redrawn, contacts)
        new_terms, new_grad = _evaluate(energy, proposal, proposed_contacts)

        temperature = config.temperature_at(t + 1)
        u = torch.rand(len(pose), generator=generator, dtype=pose.dtype, device=device)
        with torch.no_grad():
            log_ratio = ((terms.total - new_terms.total) / temperature).clamp(max=0.0)
            accept = (u < log_ratio.exp()) & torch.isfinite(new_terms.total)
        pose = torch.where(accept[:, None], proposal.detach(), pose)
        contacts = torch.where(accept[:, None], proposed_contacts, contacts)
        grad = torch.where(accept[:, None], new_grad, grad)
        terms = EnergyTerms(*(torch.where(accept, new, old) for new, old in zip(new_terms, terms)))
        if (t + 1) % config.history_every == 0 or t + 1 == config.n_iter:
            history.append(_record(t + 1, step, temperature, float(accept.double().mean()), terms))
    return OptimizationResult(pose, contacts, terms, history)
