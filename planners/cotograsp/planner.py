"""The ``cotograsp`` planner (the paper's method) and its three check ablations.

Per call (``plan(obs, n, seed)``) for the requested template T, at most ``max_rounds``
rounds of:

1. **Topology-conditioned pose sampling** (paper supp. E, reference 6.2-6.3): a template
   with a palm zone gets convex-hull palm poses (palm facing the object, 1.5 cm out), any
   other template distal poses placing the object in the truncated sub-workspace of T's
   zones (collision-free against the open hand). ``2 x (still needed)`` poses per round,
   at least ``candidates``.
2. **Network**: the object in each palm frame, normals flipped inward (a negative mould of
   the hand, reference 6.1), N_P random points, with T's embedding -> Phi once per pose;
   ``z_samples`` latents z ~ N(0, I) per pose go through the (cheap) AdaLN decoder ->
   label maps hat Lambda over W, decoded with the checkpoint's calibrated background
   threshold (``planners.cotograsp.calibration``; ours) or argmax (paper).
3. **Label-consistency check** (``label_check``): accept if
   |U(Lambda_T) sym-diff U(hat Lambda)| <= 1 (at most one missing or extra zone).
4. **Force-closure check** (``fc_check``): per-zone barycentres snapped to the object
   (<= 3 cm), mu = 0.3, 8 distinct friction-cone edges, the origin strictly inside the
   wrench hull (the reference's multi-GPU script overwrote this mask with True: not here).
5. Candidates failing a check are resampled (new poses, new z) up to ``max_rounds`` = 20
   (paper; the reference stops at 15).
6. **Optimisation** of the accepted candidates' joints (pose fixed) with E_dist + E_pen +
   E_spen + E_joints + E_rep (paper weights), targets = the predicted W points of T's zones
   (reference: E_dist is masked to the template's active zones).

With both checks off (``cotograsp-no-check``) the first candidate is accepted. If nothing
passes within ``max_rounds``, the candidates closest to passing (smallest symmetric
difference, then most zones) are optimised anyway, so the planner always answers; they are
counted in ``last_stats['fallback']``. ``last_timing_ms`` holds the per-stage time split of
the last call in ms per returned grasp.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from scipy.spatial import cKDTree

from cotograsp_gym.grasp import Grasp
from planners.base import Planner, PlanRequest, unit_seed
from planners.cotograsp.calibration import LABEL_TOLERANCE
from planners.cotograsp.calibration import background_threshold as calibrated_threshold
from planners.cotograsp.calibration import decode_labels
from planners.cotograsp.model import checkpoint_path, conditioned_features, projected_features, train_command
from planners.pipeline.checkpoint import load_checkpoint
from planners.pipeline.force_closure import check_label_force_closure
from planners.pipeline.optimiser import JointOptimiser, OptimiserConfig
from planners.pipeline.pose_sampling import Poses, PoseSampler

CANDIDATES = 4  # ours: at least this many poses per round (reference: 2 x still needed)
Z_SAMPLES = 4  # ours: latents per pose per round (decoder only; Phi is computed once per pose)
MAX_ROUNDS = 20  # paper: at most 20 resampling rounds
# ours: poses per network call in plan_unit; predict_labels costs 14 / 16 / 24 ms per pose at
# 4 / 32 / 128 poses per call (Shadow, 2 threads, issue 14), so larger calls cost more per pose
NETWORK_CHUNK = 32
STAGES = ("pose_sampling", "network", "label_check", "force_closure", "optimisation")


def predicted_zones(labels: np.ndarray) -> frozenset[int]:
    labels = np.asarray(labels)
    return frozenset(int(z) for z in np.unique(labels[labels > 0]))


def label_mismatch(labels: np.ndarray, template_zones) -> int:
    """|U(Lambda_T) sym-diff U(hat Lambda)|: zones missing from or extra to the template."""
    return len(predicted_zones(labels) ^ frozenset(int(z) for z in template_zones))


def label_consistent(labels: np.ndarray, template_zones, tolerance: int = LABEL_TOLERANCE) -> bool:
    """The label-consistency check (paper eq.; reference type_checker_vec)."""
    return label_mismatch(labels, template_zones) <= tolerance


class CoToGraspPlanner(Planner):
    """CoToGrasp (see the module docstring).

    Args:
        hand: hand id or spec.
        checkpoint: checkpoint path without suffix (default ``planners/cotograsp/checkpoints/<hand>``).
        label_check, fc_check: the two checks (the ablations switch them off).
        candidates: minimum poses per round.
        z_samples: latents decoded per pose per round.
        max_rounds: bound on resampling rounds.
        optimiser: optimiser settings.
        threads: torch threads (None leaves the process setting).
        background_threshold: decoding rule of the label maps (``planners.cotograsp.calibration``):
            "calibrated" (default) = the tau stored in the checkpoint (argmax if none),
            None = argmax (paper), or a tau in (0, 1).
    """

    name = "cotograsp"
    conditioned = True

    def __init__(self, hand, checkpoint=None, label_check: bool = True, fc_check: bool = True,
                 candidates: int = CANDIDATES, z_samples: int = Z_SAMPLES, max_rounds: int = MAX_ROUNDS,
                 optimiser: OptimiserConfig | None = None, threads: int | None = None, model=None,
                 background_threshold: float | str | None = "calibrated"):
        super().__init__(hand)
        if threads:
            torch.set_num_threads(threads)
        if model is not None:  # tests: an in-memory model
            self.model, self.metadata = model.eval(), {}
        else:
            self.model, self.metadata = load_checkpoint(checkpoint or checkpoint_path(self.hand.id), train_command(self.hand.id))
        if self.model.config.n_topologies != len(self.hand.topology_ids):
            raise ValueError(f"model has {self.model.config.n_topologies} topologies; hand {self.hand.id} has {len(self.hand.topology_ids)}")
        self.workspace = self.model.workspace.numpy().astype(np.float64)
        if background_threshold == "calibrated":
            background_threshold = calibrated_threshold(self.metadata)
        self.background_threshold = None if background_threshold is None else float(background_threshold)
        self.label_check, self.fc_check = bool(label_check), bool(fc_check)
        self.candidates, self.z_samples, self.max_rounds = int(candidates), int(z_samples), int(max_rounds)
        self.sampler = PoseSampler(self.hand)
        self.optimiser = JointOptimiser(self.hand, optimiser)
        self.last_timing_ms: dict[str, float] = {}
        self.last_stats: dict[str, Any] = {}

    # ------------------------------------------------------------------ pieces

    @torch.inference_mode()
    def predict_labels(self, surface: np.ndarray, topology_index, z_samples: int, generator: torch.Generator) -> np.ndarray:
        """(K, N_P, 6) palm-frame surfaces -> (K, z_samples, N_W) label maps.

        ``topology_index``: one template index for all K, or (K,) one per surface."""
        x = torch.as_tensor(surface, dtype=torch.float32)
        k = len(x)
        topology = torch.as_tensor(np.broadcast_to(np.asarray(topology_index, dtype=np.int64), (k,)).copy())
        phi = conditioned_features(self.model, projected_features(self.model, x), topology)
        phi = phi.repeat_interleave(z_samples, dim=0)
        z = torch.randn(k * z_samples, self.model.config.latent_dim, generator=generator)
        logits = self.model.decoder(phi, z)
        return decode_labels(logits, self.background_threshold).reshape(k, z_samples, -1).numpy()

    def accept(self, labels: np.ndarray, template_zones, local: np.ndarray, inward: np.ndarray, tree=None, timing=None) -> tuple[bool, int]:
        """Run the enabled checks on one label map; (accepted, mismatch)."""
        t0 = time.perf_counter()
        mismatch = label_mismatch(labels, template_zones)
        if self.label_check and mismatch > LABEL_TOLERANCE:
            if timing is not None:
                timing["label_check"] += time.perf_counter() - t0
            return False, mismatch
        t1 = time.perf_counter()
        if timing is not None:
            timing["label_check"] += t1 - t0
        if self.fc_check:
            ok = len(predicted_zones(labels)) >= 2 and check_label_force_closure(self.workspace, labels, local, inward, tree)[0]
            if timing is not None:
                timing["force_closure"] += time.perf_counter() - t1
            return ok, mismatch
        return True, mismatch

    # ------------------------------------------------------------------ plan

    def propose_candidates(self, obs: Mapping[str, Any], n: int, rng: np.random.Generator, generator: torch.Generator,
                   timing: dict[str, float] | None = None) -> tuple[list[tuple[np.ndarray, np.ndarray, np.ndarray]], dict[str, int]]:
        """Steps 1-5: up to ``n`` (R (3, 3), t (3,), hat Lambda (N_W,)) candidates that passed
        the enabled checks, topped up with the closest-to-passing ones, and their counts."""
        chosen, stats = self.propose_many(obs, [(int(obs["topology_index"]), int(n))], rng, generator, timing)
        return chosen[0], stats[0]

    def propose_many(self, obs: Mapping[str, Any], wanted: list[tuple[int, int]], rng: np.random.Generator,
                     generator: torch.Generator, timing: dict[str, float] | None = None):
        """Steps 1-5 for several requests on one object at once.

        Each round samples poses for every request that still lacks candidates, runs the
        network once over all of them (in chunks of ``NETWORK_CHUNK`` poses, each pose with
        its own template), and checks each pose's label maps against its own template; a
        request that has its ``n`` candidates is not resampled. With one request this is
        exactly the single-request loop (same random draws).

        Args:
            obs: an observation of the object.
            wanted: per request (topology index, number of candidates).

        Returns:
            Per request: its chosen candidates [(R, t, labels)] and its counts (rounds,
            tried, accepted, fallback).
        """
        timing = timing if timing is not None else dict.fromkeys(STAGES, 0.0)
        templates = [self.hand.template_zones(self.hand.topology_ids[index]) for index, _ in wanted]
        template_sets = [frozenset(t) for t in templates]
        points = np.asarray(obs["points"], dtype=np.float64)
        normals = np.asarray(obs["normals"], dtype=np.float64)
        normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
        n_input = self.model.config.n_input_points
        count = len(wanted)
        accepted: list[list] = [[] for _ in range(count)]  # (R, t, labels)
        fallback: list[list] = [[] for _ in range(count)]
        rounds, tried = [0] * count, [0] * count
        for _ in range(self.max_rounds):
            pending = [r for r in range(count) if len(accepted[r]) < wanted[r][1]]
            if not pending:
                break
            t0 = time.perf_counter()
            parts, owners = [], []
            for r in pending:
                rounds[r] += 1
                need = wanted[r][1] - len(accepted[r])
                poses = self.sampler.sample(points, templates[r], max(self.candidates, 2 * need), rng)
                if len(poses):
                    parts.append(poses)
                    owners.append(np.full(len(poses), r))
            t1 = time.perf_counter()
            timing["pose_sampling"] += t1 - t0
            if not parts:
                continue
            poses = Poses.concat(parts)
            owner = np.concatenate(owners)
            local, local_normals = poses.object_in_palm(points, normals)
            subset = rng.choice(len(points), size=min(n_input, len(points)), replace=False)
            surface = np.concatenate([local[:, subset], -local_normals[:, subset]], axis=-1)
            topology_rows = np.array([wanted[r][0] for r in owner])
            labels = np.concatenate([
                self.predict_labels(surface[c : c + NETWORK_CHUNK], topology_rows[c : c + NETWORK_CHUNK], self.z_samples, generator)
                for c in range(0, len(surface), NETWORK_CHUNK)
            ])
            timing["network"] += time.perf_counter() - t1
            for i in range(len(poses)):
                r = int(owner[i])
                if len(accepted[r]) >= wanted[r][1]:
                    continue
                tree = cKDTree(local[i]) if self.fc_check else None
                for j in range(labels.shape[1]):
                    tried[r] += 1
                    ok, mismatch = self.accept(labels[i, j], template_sets[r], local[i], -local_normals[i], tree, timing)
                    if ok:
                        accepted[r].append((poses.rotations[i], poses.translations[i], labels[i, j]))
                        break  # one label map per pose
                    fallback[r].append(((mismatch, -len(predicted_zones(labels[i, j]))), poses.rotations[i], poses.translations[i], labels[i, j]))
        chosen_all, stats_all = [], []
        for r, (_, n) in enumerate(wanted):
            chosen = accepted[r][:n]
            n_fallback = 0
            if len(chosen) < n:
                fallback[r].sort(key=lambda item: item[0])
                extra = [item[1:] for item in fallback[r][: n - len(chosen)]]
                n_fallback = len(extra)
                chosen += extra
            chosen_all.append(chosen)
            stats_all.append({"rounds": rounds[r], "tried": tried[r], "accepted": len(accepted[r]), "fallback": n_fallback})
        return chosen_all, stats_all

    def contact_targets(self, labels: np.ndarray, template_zones) -> tuple[np.ndarray, np.ndarray]:
        """E_dist targets of one label map: the W points (K, 3) carrying the template's zones
        and their zones (K,) (all predicted contacts if none carries one)."""
        keep = np.isin(labels, list(template_zones))
        if not keep.any():
            keep = labels > 0
        return self.workspace[keep], labels[keep]

    def plan(self, obs: Mapping[str, Any], n: int = 1, seed: int | None = None) -> list[Grasp]:
        rng = np.random.default_rng(seed)
        generator = torch.Generator().manual_seed(int(rng.integers(2**31)))
        template = self.hand.template_zones(self.hand.topology_ids[int(obs["topology_index"])])
        timing = dict.fromkeys(STAGES, 0.0)
        chosen, stats = self.propose_candidates(obs, n, rng, generator, timing)
        t3 = time.perf_counter()
        grasps: list[Grasp] = []
        if chosen:
            targets = [self.contact_targets(lab, template) for _, _, lab in chosen]
            points = np.asarray(obs["points"], dtype=np.float64)
            normals = np.asarray(obs["normals"], dtype=np.float64)
            normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
            result = self.optimiser.optimise(
                np.stack([c[0] for c in chosen]), np.stack([c[1] for c in chosen]), points, normals, targets,
            )
            grasps = result.grasps
            stats["final_energy"] = {k: float(v.mean()) for k, v in result.final.items()}
        self.last_stats = stats
        timing["optimisation"] += time.perf_counter() - t3
        per = max(1, len(grasps))
        self.last_timing_ms = {k: 1000.0 * v / per for k, v in timing.items()}
        self.last_timing_ms["total"] = sum(self.last_timing_ms.values())
        return grasps


    def plan_unit(self, requests: Sequence[PlanRequest]) -> list[list[Grasp]]:
        """All requests of a unit (one object, any templates) at once: one pose-sampling /
        network / check loop over the unit's templates (each template's attempts pooled)
        that resamples only the templates still lacking candidates, then one optimisation of
        every chosen candidate. Geometry comes from the first request's observation (all
        requests observe the same object surface)."""
        requests = list(requests)
        if not requests:
            return []
        rng = np.random.default_rng(unit_seed(requests))
        generator = torch.Generator().manual_seed(int(rng.integers(2**31)))
        obs = requests[0].obs
        # The attempts of one template are one request for all their grasps, as the paper
        # plans n grasps per call (2 x still-needed poses a round): a round's surplus for one
        # attempt serves the next instead of being thrown away.
        topology_of = [int(r.obs["topology_index"]) for r in requests]
        order = sorted(set(topology_of), key=topology_of.index)
        wanted = [(t, sum(max(0, int(r.n)) for r, tr in zip(requests, topology_of) if tr == t)) for t in order]
        timing = dict.fromkeys(STAGES, 0.0)
        pooled, stats = self.propose_many(obs, wanted, rng, generator, timing)
        pools = {t: list(cands) for (t, _), cands in zip(wanted, pooled)}
        chosen = []
        for request, t in zip(requests, topology_of):
            n = max(0, int(request.n))
            chosen.append(pools[t][:n])
            pools[t] = pools[t][n:]
        t3 = time.perf_counter()
        rows = [(r, c) for r, cands in enumerate(chosen) for c in cands]
        out: list[list[Grasp]] = [[] for _ in requests]
        if rows:
            targets = [
                self.contact_targets(lab, self.hand.template_zones(self.hand.topology_ids[topology_of[r]]))
                for r, (_, _, lab) in rows
            ]
            points = np.asarray(obs["points"], dtype=np.float64)
            normals = np.asarray(obs["normals"], dtype=np.float64)
            normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
            result = self.optimiser.optimise(
                np.stack([c[0] for _, c in rows]), np.stack([c[1] for _, c in rows]), points, normals, targets,
            )
            for (r, _), grasp in zip(rows, result.grasps):
                out[r].append(grasp)
        timing["optimisation"] += time.perf_counter() - t3
        per = max(1, len(rows))
        self.last_timing_ms = {k: 1000.0 * v / per for k, v in timing.items()}
        self.last_timing_ms["total"] = sum(self.last_timing_ms.values())
        self.last_stats = {
            "rounds": float(np.mean([st["rounds"] for st in stats])),
            "tried": int(sum(st["tried"] for st in stats)),
            "accepted": int(sum(st["accepted"] for st in stats)),
            "fallback": int(sum(st["fallback"] for st in stats)),
            "requests": len(requests),
            "per_topology": {self.hand.topology_ids[t]: st for (t, _), st in zip(wanted, stats)},
        }
        return out


class CoToGraspNoLabelCheck(CoToGraspPlanner):
    """Ablation: force-closure check only."""

    name = "cotograsp-no-label-check"

    def __init__(self, hand, **kwargs):
        kwargs.setdefault("label_check", False)
        super().__init__(hand, **kwargs)


class CoToGraspNoFC(CoToGraspPlanner):
    """Ablation: label-consistency check only."""

    name = "cotograsp-no-fc"

    def __init__(self, hand, **kwargs):
        kwargs.setdefault("fc_check", False)
        super().__init__(hand, **kwargs)


class CoToGraspNoCheck(CoToGraspPlanner):
    """Ablation: no check (the first candidate is optimised)."""

    name = "cotograsp-no-check"

    def __init__(self, hand, **kwargs):
        kwargs.setdefault("label_check", False)
        kwargs.setdefault("fc_check", False)
        super().__init__(hand, **kwargs)
