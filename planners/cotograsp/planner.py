"""The ``cotograsp`` planner (the paper's method, plus our verification) and its ablations.

Per call (``plan(obs, n, seed)``) for the requested template T, at most ``max_rounds``
rounds of:

1. **Topology-conditioned pose sampling** (paper supp. E, docs/sources.md#ref-pose-sampling and docs/sources.md#ref-palm-pose-sampling): a template
   with a palm zone gets convex-hull palm poses (palm facing the object, 1.5 cm out), any
   other template distal poses placing the object in the truncated sub-workspace of T's
   zones (collision-free against the open hand). ``2 x (still needed)`` poses per round,
   at least ``candidates``.
2. **Network**: the object in each palm frame, normals flipped inward (a negative mould of
   the hand, docs/sources.md#ref-object-input), N_P random points, with T's embedding -> Phi once per pose;
   ``z_samples`` latents z ~ N(0, I) per pose go through the (cheap) AdaLN decoder ->
   label maps hat Lambda over W, decoded with the checkpoint's calibrated background
   threshold (``cotograsp_gym.planners.cotograsp.calibration``; ours) or argmax (paper).
3. **Label-consistency check** (``label_check``): accept if
   |U(Lambda_T) sym-diff U(hat Lambda)| <= 1 (at most one missing or extra zone).
4. **Force-closure check** (``fc_check``): per-zone barycentres snapped to the object
   (<= 3 cm), mu = 0.3, 8 distinct friction-cone edges, the origin strictly inside the
   wrench hull (the authors' code's multi-GPU script overwrote this mask with True: not here).
5. Candidates failing a check are resampled (new poses, new z) up to ``max_rounds`` = 20
   (paper; the authors' code stops at 15).
6. **Optimisation** of the accepted candidates' joints (pose fixed) with E_dist + E_pen +
   E_spen + E_joints + E_rep (paper weights), targets = the predicted W points of T's zones
   (reference: E_dist is masked to the template's active zones).
7. **Verification** (ours, ``verify_candidates`` = 3; 1 = the paper): steps 1-6 give k
   optimised candidates per grasp and the planner keeps the one whose own contact estimate
   (its learning handprint against the observed point cloud, 5 mm; no simulator) carries
   the requested label, then the highest Tversky score, then the lowest energy. The
   requested label is mostly lost in the optimiser, not in the predicted map
   (``benchmarks/rescoring/compliance_stages.py``).
8. **Q_s*** (paper supp. J; ``supply_squeeze``, on by default since commit 707b693): each grasp
   carries the squeezed configuration (the template's digits moved toward the centroid of
   the observed points, :mod:`cotograsp_gym.planners.cotograsp.squeezed`) as its planner-supplied squeeze
   target, which the protocols execute instead of their own squeeze rule.

Ablations: ``cotograsp-no-label-check``, ``cotograsp-no-fc``, ``cotograsp-no-check`` (each
removes one thing and keeps the rest, verification included) and ``cotograsp-no-verify``
(the paper's pipeline). With both checks off (``cotograsp-no-check``) the first candidate is accepted. If nothing
passes within ``max_rounds``, the candidates closest to passing (smallest symmetric
difference, then most zones) are optimised anyway, so the planner always answers; they are
counted in the result's ``stats['fallback']``. Steps 1-6 are the shared candidate pipeline
(:mod:`cotograsp_gym.planners.pipeline.candidates`) with template-conditioned sampling and network;
``plan`` / ``plan_unit`` return a :class:`~cotograsp_gym.planners.base.PlanResult` /
:class:`~cotograsp_gym.planners.base.UnitPlan` whose ``timing_ms`` is the call's per-stage time
split in ms per returned grasp.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import torch

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.topology import TopologyConfig, classify, tversky
from cotograsp_gym.planners.base import PlanRequest, PlanResult, UnitPlan, unit_seed
from cotograsp_gym.planners.cotograsp.model import (
    checkpoint_path,
    conditioned_features,
    projected_features,
    train_command,
)
from cotograsp_gym.planners.cotograsp.squeezed import BarycentreSqueeze, TemplateChainSqueeze
from cotograsp_gym.planners.pipeline.candidates import (
    LABEL_TOLERANCE,
    MAX_ROUNDS,
    STAGES,
    ContactMapPlanner,
    label_mismatch,
    predicted_zones,
    timing_ms_per_grasp,
    unit_normals,
)
from cotograsp_gym.planners.pipeline.checkpoint import load_checkpoint
from cotograsp_gym.planners.pipeline.decoding import background_threshold as calibrated_threshold
from cotograsp_gym.planners.pipeline.decoding import decode_labels
from cotograsp_gym.planners.pipeline.optimiser import OptimiserConfig
from cotograsp_gym.planners.pipeline.pose_sampling import PALM_ANCHORS, Poses

CANDIDATES = 4  # ours: at least this many poses per round (reference: 2 x still needed)
Z_SAMPLES = 4  # ours: latents per pose per round (decoder only; Phi is computed once per pose)
# ours: optimised candidates per returned grasp, the best by the planner's own
# contact estimate. On 16 default objects x all topologies (paper protocol, stage-5
# checkpoints, results/reference/cotograsp_verify/) 3 against 1 raised the planned-grasp TC
# 21.1 -> 31.8 % (Shadow) / 24.4 -> 44.4 % (Allegro) and TC per attempt 5.4 -> 6.0 / 7.2 ->
# 16.6 %; planning costs 1.8x (Shadow) / 2.5x (Allegro) (benchmarks/measurements/bench_stages.py, back to
# back, 1 thread, 2026-12-16); 1 = the paper
VERIFY_CANDIDATES = 3
# The paper's Q_s* (supp. J: the executed grasp converges on the squeezed configuration) as
# the planner-supplied squeeze, on by default since commit 707b693. Measured on the same 16
# default objects x all topologies (verify 3, paper protocol, the recorded grasps re-scored
# with benchmarks/rescoring/rescore.py --squeeze-rules own,barycentre, 2026-12-16): Shadow TC per
# attempt 5.95 [3.9, 8.3] -> 11.3 [8.3, 14.3] %, TC (paper's) 13.0 -> 30.0 %, H_TC 0.63 ->
# 0.72, SR 52.4 -> 35.4 %; Allegro TC per attempt 16.6 -> 16.6 %, SR 47.2 -> 55.3 %, H_TC
# 0.831 -> 0.834. Before verification (acceptance grasps) it had cut Shadow's SR at an
# equal TC, hence off until then. Under the `reference` protocol's stiff hold (kp 10,000)
# a position squeeze becomes the actuators' full force (results/reference/protocols/);
# False scores the planned joints alone.
SUPPLY_SQUEEZE = "barycentre"
# ours: rounds after which a template with no candidate passing the checks stops
# resampling; None = every round up to MAX_ROUNDS (the paper). 4 measured on every 4th default
# object, paired (results/reference/cotograsp_variants/): Shadow TC per attempt -2.4 [-5.4,
# +0.6], TC paper -9.5 [-16.9, -2.5]; Allegro saves almost no time. Hence off
GIVE_UP_ROUNDS = None
# the palm point a palm template's poses put over the hull point: "hand" (the hand's
# palm_contact_point_m, the paper's sampler) or "template" (ours: the template's palm zones'
# centroid). "template" measured as above: Shadow H_TC +0.055 [+0.004, +0.105], SR +4.2, TC
# per attempt +1.2 [-1.9, +4.6]; the paper's until the whole-default runs are re-made with it
PALM_ANCHOR = "hand"


def label_consistent(labels: np.ndarray, template_zones, tolerance: int = LABEL_TOLERANCE) -> bool:
    """The label-consistency check (paper eq.; the authors' type_checker_vec)."""
    return label_mismatch(labels, template_zones) <= tolerance


SQUEEZERS = {"barycentre": BarycentreSqueeze, "template-chain": TemplateChainSqueeze}


def make_squeezer(hand, supply_squeeze: bool | str):
    """The planner-supplied squeeze of ``supply_squeeze``: False = none (the protocol's
    rule), True or "barycentre" = Q_s*, "template-chain" = :class:`TemplateChainSqueeze`."""
    if supply_squeeze is False or supply_squeeze is None:
        return None
    name = "barycentre" if supply_squeeze is True else supply_squeeze
    if name not in SQUEEZERS:
        raise ValueError(f"supply_squeeze must be False, True or one of {sorted(SQUEEZERS)}; got {supply_squeeze!r}")
    return SQUEEZERS[name](hand)


class CoToGraspPlanner(ContactMapPlanner):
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
        model: an in-memory model instead of a checkpoint (tests).
        background_threshold: decoding rule of the label maps (``cotograsp_gym.planners.cotograsp.calibration``):
            "calibrated" (default) = the tau stored in the checkpoint (argmax if none),
            None = argmax (paper), or a tau in (0, 1).
        supply_squeeze: "barycentre" (default; True is the same) attaches the paper's
            squeezed configuration Q_s* (supp. J, :mod:`cotograsp_gym.planners.cotograsp.squeezed`) to
            every grasp as its planner-supplied squeeze; "template-chain" attaches
            :class:`TemplateChainSqueeze`; False leaves the squeeze to the protocol. The
            default is :data:`SUPPLY_SQUEEZE` (see there for the measurement).
        verify_candidates: k >= 1 (ours). With k > 1 every returned grasp is the best of k
            optimised candidates by the planner's own contact estimate of the optimised grasp
            (its learning handprint against the observed point cloud, 5 mm, no simulator):
            the requested label first, then the Tversky score against the template, then the
            lower energy. 1 is the paper's pipeline (``cotograsp-no-verify``). Costs k x the
            optimisation and more rounds to find the candidates (measured 1.8x / 2.5x the
            planning time at k = 3, Shadow / Allegro).
        palm_anchor: "hand" or "template" (:meth:`PoseSampler.sample`); the default is
            :data:`PALM_ANCHOR` (see there for the measurement).
        give_up_rounds: a template none of whose candidates has passed the checks after
            this many rounds stops resampling and takes the closest-to-passing candidates
            (``ContactMapPlanner``); None = always up to ``max_rounds`` (the paper). The
            default is :data:`GIVE_UP_ROUNDS` (see there for the measurement).
    """

    name = "cotograsp"
    conditioned = True

    def __init__(self, hand, checkpoint=None, label_check: bool = True, fc_check: bool = True,
                 candidates: int = CANDIDATES, z_samples: int = Z_SAMPLES, max_rounds: int = MAX_ROUNDS,
                 optimiser: OptimiserConfig | None = None, threads: int | None = None, model=None,
                 background_threshold: float | str | None = "calibrated", supply_squeeze: bool | str = SUPPLY_SQUEEZE,
                 verify_candidates: int = VERIFY_CANDIDATES, give_up_rounds: int | None = GIVE_UP_ROUNDS,
                 palm_anchor: str = PALM_ANCHOR):
        if threads:
            torch.set_num_threads(threads)
        hand = self.resolve_hand(hand)
        if model is not None:  # tests: an in-memory model
            model, metadata = model.eval(), {}
        else:
            model, metadata = load_checkpoint(checkpoint or checkpoint_path(hand.id), train_command(hand.id))
        if model.config.n_topologies != len(hand.topology_ids):
            raise ValueError(f"model has {model.config.n_topologies} topologies; hand {hand.id} has {len(hand.topology_ids)}")
        super().__init__(hand, model, metadata, label_check=label_check, fc_check=fc_check, candidates=candidates,
                         max_rounds=max_rounds, optimiser=optimiser, give_up_rounds=give_up_rounds)
        if background_threshold == "calibrated":
            background_threshold = calibrated_threshold(self.metadata)
        self.background_threshold = None if background_threshold is None else float(background_threshold)
        self.z_samples = int(z_samples)
        self.squeezer = make_squeezer(self.hand, supply_squeeze)
        if isinstance(verify_candidates, bool) or not isinstance(verify_candidates, (int, np.integer)) or verify_candidates < 1:
            raise ValueError(f"verify_candidates must be an integer >= 1, got {verify_candidates!r}")
        self.verify_candidates = int(verify_candidates)
        if palm_anchor not in PALM_ANCHORS:
            raise ValueError(f"palm_anchor must be one of {', '.join(PALM_ANCHORS)}; got {palm_anchor!r}")
        self.palm_anchor = palm_anchor

    def _supplied(self, grasps: list[Grasp], topology_index: int, obs: Mapping[str, Any]) -> list[Grasp]:
        """``grasps`` with Q_s* attached when ``supply_squeeze`` is on (the object's centre
        is its observed surface points' mean)."""
        if self.squeezer is None:
            return grasps
        centre = np.asarray(obs["points"], dtype=np.float64).mean(axis=0)
        zones = self.template_of(topology_index)
        return [self.squeezer.supply(g, zones, centre) for g in grasps]

    def plan(self, obs: Mapping[str, Any], n: int = 1, seed: int | None = None) -> PlanResult:
        if self.verify_candidates > 1:  # the verification lives in the unit path
            seed = int(np.random.default_rng(seed).integers(2**63)) if seed is None else seed
            return self.plan_unit([PlanRequest(obs, seed, n)]).single()
        result = super().plan(obs, n, seed)
        return replace(result, grasps=tuple(self._supplied(list(result.grasps), int(obs["topology_index"]), obs)))

    # ------------------------------------------------------------------ pipeline parts

    def sample_poses(self, points, template_zones, k, rng) -> Poses:
        """Palm poses for a template with a palm zone, else distal poses (``PoseSampler.sample``,
        the palm anchored as ``palm_anchor`` says)."""
        return self.sampler.sample(points, template_zones, k, rng, palm_anchor=self.palm_anchor)

    @torch.inference_mode()
    def predict_labels(self, surface: np.ndarray, topology_index, generator: torch.Generator,
                       same_points: bool = False) -> np.ndarray:
        """(K, N_P, 6) palm-frame surfaces -> (K, z_samples, N_W) label maps: Phi once per
        surface, ``z_samples`` latents z ~ N(0, I) through the decoder.

        ``topology_index``: one template index for all K, or (K,) one per surface.
        ``same_points``: the K surfaces are one point subset under K rigid motions (the
        candidate pipeline's input), so the DGCNN graph, the same in every palm frame
        (``StaticGraphDGCNN.graph``), is built once from the first."""
        x = torch.as_tensor(surface, dtype=torch.float32)
        k = len(x)
        topology = torch.as_tensor(np.broadcast_to(np.asarray(topology_index, dtype=np.int64), (k,)).copy())
        graph = self.model.encoder.graph(x[:1]) if same_points and k else None
        phi = conditioned_features(self.model, projected_features(self.model, x, graph), topology)
        z = torch.randn(k * self.z_samples, self.model.config.latent_dim, generator=generator)
        logits = self.model.decoder.forward_repeated(phi, z)
        return decode_labels(logits, self.background_threshold).reshape(k, self.z_samples, -1).numpy()

    # ------------------------------------------------------------------ a whole unit

    def plan_unit(self, requests: Sequence[PlanRequest]) -> UnitPlan:
        """All requests of a unit (one object, any templates) at once: one pose-sampling /
        network / check loop over the unit's templates (each template's attempts pooled)
        that resamples only the templates still lacking candidates, then one optimisation of
        every chosen candidate (and, with ``verify_candidates`` > 1, the verification).
        The result's ``grasp_info`` holds, per request and returned grasp, the candidate's
        ``predicted_zones`` and whether it ``passed_checks`` (False: a fallback), for the
        compliance diagnostic (``benchmarks/rescoring/compliance_stages.py``); ``stats`` the unit's
        counts, ``timing_ms`` its stage times. Geometry comes from the first request's
        observation (all requests observe the same object surface)."""
        requests = list(requests)
        if not requests:
            return UnitPlan(())
        rng = np.random.default_rng(unit_seed(requests))
        generator = torch.Generator().manual_seed(int(rng.integers(2**31)))
        obs = requests[0].obs
        # The attempts of one template are one request for all their grasps, as the paper
        # plans n grasps per call (2 x still-needed poses a round): a round's surplus for one
        # attempt serves the next instead of being thrown away.
        topology_of = [int(r.obs["topology_index"]) for r in requests]
        order = sorted(set(topology_of), key=topology_of.index)
        k = self.verify_candidates
        wanted = [(t, k * sum(max(0, int(r.n)) for r, tr in zip(requests, topology_of) if tr == t)) for t in order]
        timing = dict.fromkeys(STAGES, 0.0)
        pooled, stats = self.propose_many(obs, wanted, rng, generator, timing)
        pools = {t: list(cands) for (t, _), cands in zip(wanted, pooled)}
        # a pool lists its accepted candidates first, then the fallbacks (propose_many)
        passed = {t: [i < st["accepted"] for i in range(len(pools[t]))] for (t, _), st in zip(wanted, stats)}
        chosen, chosen_passed = [], []
        for request, t in zip(requests, topology_of):
            n = k * max(0, int(request.n))
            chosen.append(pools[t][:n])
            chosen_passed.append(passed[t][:n])
            pools[t], passed[t] = pools[t][n:], passed[t][n:]
        t3 = time.perf_counter()
        rows = [(r, c) for r, cands in enumerate(chosen) for c in cands]
        result = self.optimise_candidates(obs, [(c, self.template_of(topology_of[r])) for r, c in rows])
        timing["optimisation"] += time.perf_counter() - t3
        t4 = time.perf_counter()
        keep = self._verified(obs, requests, topology_of, rows, result) if k > 1 else list(range(len(rows)))
        timing["verification"] += time.perf_counter() - t4
        out: list[list[Grasp]] = [[] for _ in requests]
        candidates: list[list[dict]] = [[] for _ in requests]
        offsets = np.cumsum([0] + [len(c) for c in chosen])
        for i in keep:
            r, candidate = rows[i]
            out[r].append(result.grasps[i])
            candidates[r].append({"predicted_zones": sorted(predicted_zones(candidate[2])),
                                  "passed_checks": bool(chosen_passed[r][i - offsets[r]])})
        out = [self._supplied(grasps, t, obs) for grasps, t in zip(out, topology_of)]
        unit_stats = {
            "rounds": float(np.mean([st["rounds"] for st in stats])),
            "tried": int(sum(st["tried"] for st in stats)),
            "accepted": int(sum(st["accepted"] for st in stats)),
            "fallback": int(sum(st["fallback"] for st in stats)),
            "gave_up": int(sum(st["gave_up"] for st in stats)),
            "requests": len(requests),
            "per_topology": {self.hand.topology_ids[t]: st for (t, _), st in zip(wanted, stats)},
        }
        return UnitPlan(tuple(tuple(g) for g in out), tuple(tuple(c) for c in candidates), unit_stats,
                        timing_ms_per_grasp(timing, len(keep)))

    def _verified(self, obs, requests, topology_of, rows, result) -> list[int]:
        """Indices (into ``rows``) of the grasps kept: per request its ``n`` best of the
        ``verify_candidates x n`` optimised ones, by the planner's own contact estimate
        (:meth:`JointOptimiser.contact_zones`, no simulator): the requested label first,
        then the Tversky score against the template, then the lower final energy."""
        if result is None:
            return []
        points = np.asarray(obs["points"], dtype=np.float64)
        zones = self.optimiser.contact_zones(result.joint_angles_rad, np.stack([g.rotation for g in result.grasps]),
                                             np.stack([g.translation_m for g in result.grasps]), points, unit_normals(obs["normals"]))
        weights = self.optimiser.config.weights
        energy = sum(weights[t] * result.final[t] for t in weights)
        library, config = self.hand.library, TopologyConfig()
        by_request: dict[int, list[tuple]] = {}
        for i, ((r, _), achieved) in enumerate(zip(rows, zones)):
            topology = self.hand.topology_ids[topology_of[r]]
            label = classify(achieved, library, config).label
            score = tversky(achieved, library[topology], config.alpha, config.beta)
            by_request.setdefault(r, []).append(((label != topology, -score, float(energy[i])), i))
        keep = []
        for r, request in enumerate(requests):
            ranked = sorted(by_request.get(r, []))
            keep += sorted(i for _, i in ranked[: max(0, int(request.n))])
        return sorted(keep)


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


class CoToGraspNoVerify(CoToGraspPlanner):
    """Ablation: no verification of the optimised grasp (the paper's pipeline exactly)."""

    name = "cotograsp-no-verify"

    def __init__(self, hand, **kwargs):
        kwargs.setdefault("verify_candidates", 1)
        super().__init__(hand, **kwargs)


class CoToGraspNoCheck(CoToGraspPlanner):
    """Ablation: no check (the first candidate is optimised)."""

    name = "cotograsp-no-check"

    def __init__(self, hand, **kwargs):
        kwargs.setdefault("label_check", False)
        kwargs.setdefault("fc_check", False)
        super().__init__(hand, **kwargs)
