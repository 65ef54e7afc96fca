"""The candidate pipeline of the contact-map planners (goag and cotograsp configure it).

Per request (a template's zones, or none for an unconditioned planner, and how many
candidates it wants), at most ``max_rounds`` rounds of:

1. **Pose sampling** (:meth:`ContactMapPlanner.sample_poses`, the planner's): ``2 x (still
   needed)`` palm poses, at least ``candidates``, for every request still lacking candidates;
   where the env shows a table (``obs["table_plane"]``), poses whose open hand reaches into
   it are dropped (:meth:`PoseSampler.off_table`), unless that leaves a request none.
2. **Network** (:meth:`ContactMapPlanner.predict_labels`, the planner's): the object in each
   palm frame with its normals flipped inward (:func:`palm_frame_surface`), in chunks of
   ``network_chunk`` poses -> one or more label maps hat Lambda over W per pose.
3. **Checks**, each switched on or off: label consistency against the template
   (|U(Lambda_T) sym-diff U(hat Lambda)| <= ``LABEL_TOLERANCE``; only for a template) and
   force closure of the per-zone barycentres snapped to the object (at least
   ``MIN_ZONES`` zones). A pose's first label map that passes is its candidate.
4. A request that has no candidate passing after ``give_up_rounds`` rounds (None: never)
   is not resampled any more: on this object the template is taken as one that cannot
   pass, and the rounds it would take are saved.
5. If a request has too few candidates after ``max_rounds``, the closest to passing
   (smallest mismatch, then most zones) fill it, so the planner always answers.
6. **Optimisation** of every chosen candidate's joints (pose fixed) toward the W points of
   its predicted contacts (the template's zones where it has one).

``plan`` returns a :class:`~cotograsp_gym.planners.base.PlanResult`: the grasps, the call's
counts (``stats``) and its per-stage time split (``timing_ms``: :data:`STAGES` + ``total``, ms
per returned grasp).
"""

from __future__ import annotations

import time
from abc import abstractmethod
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands import HandSpec
from cotograsp_gym.planners.base import Planner, PlanResult
from cotograsp_gym.planners.common.table_clearance import table_plane
from cotograsp_gym.planners.pipeline.force_closure import check_label_force_closure
from cotograsp_gym.planners.pipeline.optimiser import JointOptimiser, OptimiserConfig
from cotograsp_gym.planners.pipeline.pose_sampling import Poses, PoseSampler

# "verification": cotograsp's check of its optimised grasps (0 where a planner has none)
STAGES = ("pose_sampling", "network", "label_check", "force_closure", "optimisation", "verification")
LABEL_TOLERANCE = 1  # paper / docs/sources.md#ref-checks: at most one missing or extra zone
MIN_ZONES = 2  # ours: fewer than two contacts cannot be force closure
MAX_ROUNDS = 20  # paper: at most 20 resampling rounds (the authors' code stops at 15)
# ours: poses per network call; cotograsp's predict_labels costs 14 / 16 / 24 ms per pose at
# 4 / 32 / 128 poses per call (Shadow, 2 threads, measured), so larger calls cost more per pose
NETWORK_CHUNK = 32

Candidate = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]  # R (3, 3), t (3,), labels (N_W,)


def unit_normals(normals) -> NDArray[np.float64]:
    """(M, 3) normals scaled to unit length, float64."""
    normals = np.asarray(normals, dtype=np.float64)
    return normals / np.linalg.norm(normals, axis=1, keepdims=True)


def palm_frame_surface(poses: Poses, points: NDArray[np.float64], normals: NDArray[np.float64], n_input: int,
                       rng: np.random.Generator) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The network's input: the object seen from each palm, a negative mould of the hand.

    Args:
        poses: K palm poses in the object frame.
        points, normals: (M, 3) object surface and unit outward normals (object frame).
        n_input: the model's N_P; ``min(N_P, M)`` points are drawn once for all poses.

    Returns:
        (local (K, M, 3) object points in each palm frame, inward (K, M, 3) flipped normals,
        surface (K, N_P, 6) the drawn points with their inward normals).
    """
    local, local_normals = poses.object_in_palm(points, normals)
    inward = -local_normals
    subset = rng.choice(len(points), size=min(n_input, len(points)), replace=False)
    return local, inward, np.concatenate([local[:, subset], inward[:, subset]], axis=-1)


def predicted_zones(labels: np.ndarray) -> frozenset[int]:
    """The zones a (N_W,) label map predicts (its non-zero labels)."""
    labels = np.asarray(labels)
    return frozenset(int(z) for z in np.unique(labels[labels > 0]))


def label_mismatch(labels: np.ndarray, template_zones) -> int:
    """|U(Lambda_T) sym-diff U(hat Lambda)|: zones missing from or extra to the template."""
    return len(predicted_zones(labels) ^ frozenset(int(z) for z in template_zones))


class ContactMapPlanner(Planner):
    """A planner made of the candidate pipeline (see the module docstring).

    Subclasses set ``name`` and ``conditioned``, load their model and implement
    :meth:`sample_poses` and :meth:`predict_labels`.

    Args:
        hand: hand spec.
        model: the contact-map model (its ``workspace`` is W, ``config.n_input_points`` N_P).
        metadata: the checkpoint's metadata.
        label_check, fc_check: the two checks (the label check needs a template).
        candidates: minimum poses per round and request.
        max_rounds: bound on resampling rounds.
        optimiser: optimiser settings.
        network_chunk: poses per network call.
        give_up_rounds: a request none of whose candidates has passed after this many
            rounds stops resampling (step 4); None = never (the paper: ``max_rounds`` always).
    """

    def __init__(self, hand: HandSpec, model: torch.nn.Module, metadata: Mapping[str, Any], label_check: bool,
                 fc_check: bool, candidates: int, max_rounds: int = MAX_ROUNDS, optimiser: OptimiserConfig | None = None,
                 network_chunk: int = NETWORK_CHUNK, give_up_rounds: int | None = None):
        super().__init__(hand)
        self.model, self.metadata = model, dict(metadata)
        self.workspace = self.model.workspace.numpy().astype(np.float64)
        self.label_check, self.fc_check = bool(label_check), bool(fc_check)
        self.candidates, self.max_rounds, self.network_chunk = int(candidates), int(max_rounds), int(network_chunk)
        if give_up_rounds is not None and (isinstance(give_up_rounds, bool) or not isinstance(give_up_rounds, (int, np.integer))
                                           or give_up_rounds < 1):
            raise ValueError(f"give_up_rounds must be None or an integer >= 1, got {give_up_rounds!r}")
        self.give_up_rounds = None if give_up_rounds is None else int(give_up_rounds)
        self.sampler = PoseSampler(self.hand)
        self.optimiser = JointOptimiser(self.hand, optimiser)

    # ------------------------------------------------------------------ the planner's parts

    @abstractmethod
    def sample_poses(self, points: NDArray[np.float64], template_zones: frozenset[int] | None, k: int,
                     rng: np.random.Generator) -> Poses:
        """Up to ``k`` palm poses for one request (``template_zones`` None: unconditioned)."""

    @abstractmethod
    def predict_labels(self, surface: np.ndarray, topology_index, generator: torch.Generator,
                       same_points: bool = False) -> np.ndarray:
        """(K, N_P, 6) palm-frame surfaces -> (K, Z, N_W) label maps (Z per pose).

        ``topology_index``: (K,) the template index of each surface's request (None entries
        for an unconditioned planner). ``same_points``: the K surfaces are one point subset
        under K rigid motions (as :meth:`propose_many` calls it), so whatever depends only
        on the distances between the points (the DGCNN graph) may be computed once."""

    # ------------------------------------------------------------------ shared steps

    def template_of(self, topology_index: int | None) -> frozenset[int] | None:
        """The zones of the hand's template ``topology_index`` (None: no template)."""
        if topology_index is None:
            return None
        return frozenset(self.hand.template_zones(self.hand.topology_ids[int(topology_index)]))

    def accept(self, labels: np.ndarray, template_zones, local: np.ndarray, inward: np.ndarray, tree=None,
               timing=None) -> tuple[bool, int]:
        """Run the enabled checks on one (N_W,) label map; (accepted, mismatch).

        ``local``, ``inward``: (M, 3) object points and inward normals in the palm frame.
        Without a template the mismatch is 0 and the label check passes."""
        t0 = time.perf_counter()
        mismatch = 0 if template_zones is None else label_mismatch(labels, template_zones)
        if self.label_check and mismatch > LABEL_TOLERANCE:
            if timing is not None:
                timing["label_check"] += time.perf_counter() - t0
            return False, mismatch
        t1 = time.perf_counter()
        if timing is not None:
            timing["label_check"] += t1 - t0
        if self.fc_check:
            ok = len(predicted_zones(labels)) >= MIN_ZONES and check_label_force_closure(self.workspace, labels, local, inward, tree)[0]
            if timing is not None:
                timing["force_closure"] += time.perf_counter() - t1
            return ok, mismatch
        return True, mismatch

    def propose_candidates(self, obs: Mapping[str, Any], n: int, rng: np.random.Generator, generator: torch.Generator,
                           timing: dict[str, float] | None = None) -> tuple[list[Candidate], dict[str, int]]:
        """Steps 1-4 for the observation's request: up to ``n`` candidates and their counts."""
        index = int(obs["topology_index"]) if self.conditioned else None
        chosen, stats = self.propose_many(obs, [(index, int(n))], rng, generator, timing)
        return chosen[0], stats[0]

    def propose_many(self, obs: Mapping[str, Any], wanted: Sequence[tuple[int | None, int]], rng: np.random.Generator,
                     generator: torch.Generator, timing: dict[str, float] | None = None):
        """Steps 1-4 for several requests on one object at once.

        Each round samples poses for every request that still lacks candidates, runs the
        network once over all of them (each pose with its own template) and checks each
        pose's label maps against its own template; a request that has its ``n``
        candidates is not resampled. With one request this is the single-request loop.

        Args:
            obs: an observation of the object.
            wanted: per request (topology index or None, number of candidates).

        Returns:
            Per request: its chosen candidates [(R, t, labels)] and its counts (rounds,
            tried, accepted, fallback, gave_up: stopped by ``give_up_rounds``).
        """
        timing = timing if timing is not None else dict.fromkeys(STAGES, 0.0)
        templates = [self.template_of(index) for index, _ in wanted]
        points = np.asarray(obs["points"], dtype=np.float64)
        normals = unit_normals(obs["normals"])
        plane = table_plane(obs)  # None unless the env shows the table
        count = len(wanted)
        accepted: list[list] = [[] for _ in range(count)]
        fallback: list[list] = [[] for _ in range(count)]
        rounds, tried = [0] * count, [0] * count
        give_up = self.give_up_rounds
        for _ in range(self.max_rounds):
            pending = [r for r in range(count) if len(accepted[r]) < wanted[r][1]
                       and not (give_up is not None and rounds[r] >= give_up and not accepted[r])]
            if not pending:
                break
            t0 = time.perf_counter()
            parts, owners = [], []
            for r in pending:
                rounds[r] += 1
                need = wanted[r][1] - len(accepted[r])
                poses = self.sample_poses(points, templates[r], max(self.candidates, 2 * need), rng)
                if plane is not None:
                    clear = self.sampler.off_table(poses, plane)
                    # a request is always answered: a round whose every pose is into the table
                    # (a thin object lying flat under the open hand) keeps them
                    poses = clear if len(clear) else poses
                if len(poses):
                    parts.append(poses)
                    owners.append(np.full(len(poses), r))
            t1 = time.perf_counter()
            timing["pose_sampling"] += t1 - t0
            if not parts:
                continue
            poses = Poses.concat(parts)
            owner = np.concatenate(owners)
            local, inward, surface = palm_frame_surface(poses, points, normals, self.model.config.n_input_points, rng)
            topology_rows = [wanted[r][0] for r in owner]
            chunk = self.network_chunk
            labels = np.concatenate([
                self.predict_labels(surface[c : c + chunk], topology_rows[c : c + chunk], generator, same_points=True)
                for c in range(0, len(surface), chunk)
            ])
            timing["network"] += time.perf_counter() - t1
            for i in range(len(poses)):
                r = int(owner[i])
                if len(accepted[r]) >= wanted[r][1]:
                    continue
                tree = cKDTree(local[i]) if self.fc_check else None
                for j in range(labels.shape[1]):
                    tried[r] += 1
                    ok, mismatch = self.accept(labels[i, j], templates[r], local[i], inward[i], tree, timing)
                    if ok:
                        accepted[r].append((poses.rotations[i], poses.translations[i], labels[i, j]))
                        break  # one label map per pose
                    closeness = (mismatch, -len(predicted_zones(labels[i, j])))
                    fallback[r].append((closeness, poses.rotations[i], poses.translations[i], labels[i, j]))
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
            gave_up = give_up is not None and not accepted[r] and rounds[r] < self.max_rounds and n > 0
            stats_all.append({"rounds": rounds[r], "tried": tried[r], "accepted": len(accepted[r]), "fallback": n_fallback,
                              "gave_up": bool(gave_up)})
        return chosen_all, stats_all

    def contact_targets(self, labels: np.ndarray, template_zones) -> tuple[np.ndarray, np.ndarray]:
        """E_dist targets of one label map: the W points (K, 3) carrying the template's zones
        and their zones (K,) (all predicted contacts if none carries one, or no template)."""
        keep = np.isin(labels, list(template_zones or ()))
        if not keep.any():
            keep = labels > 0
        return self.workspace[keep], labels[keep]

    def optimise_candidates(self, obs: Mapping[str, Any], rows: Sequence[tuple[Candidate, frozenset[int] | None]]):
        """Step 5: one optimisation of every (candidate, template) row -> the optimiser's
        result (``grasps`` in row order, ``final`` energies), or None for no rows."""
        if not rows:
            return None
        targets = [self.contact_targets(candidate[2], template) for candidate, template in rows]
        points = np.asarray(obs["points"], dtype=np.float64)
        return self.optimiser.optimise(
            np.stack([c[0] for c, _ in rows]), np.stack([c[1] for c, _ in rows]), points, unit_normals(obs["normals"]), targets,
        )

    def plan(self, obs: Mapping[str, Any], n: int = 1, seed: int | None = None) -> PlanResult:
        """Steps 1-5 for one request -> its grasps, counts (rounds, tried, accepted, fallback,
        final_energy) and stage times."""
        rng = np.random.default_rng(seed)
        generator = torch.Generator().manual_seed(int(rng.integers(2**31)))
        template = self.template_of(int(obs["topology_index"])) if self.conditioned else None
        timing = dict.fromkeys(STAGES, 0.0)
        chosen, stats = self.propose_candidates(obs, n, rng, generator, timing)
        t3 = time.perf_counter()
        result = self.optimise_candidates(obs, [(c, template) for c in chosen])
        grasps: list[Grasp] = [] if result is None else result.grasps
        if result is not None:
            stats["final_energy"] = {k: float(v.mean()) for k, v in result.final.items()}
        timing["optimisation"] += time.perf_counter() - t3
        return PlanResult(tuple(grasps), stats=stats, timing_ms=timing_ms_per_grasp(timing, len(grasps)))


def timing_ms_per_grasp(timing_s: Mapping[str, float], n_grasps: int) -> dict[str, float]:
    """The stages' seconds of one call as ms per returned grasp, plus their ``total``."""
    per = max(1, n_grasps)
    out = {k: 1000.0 * v / per for k, v in timing_s.items()}
    out["total"] = sum(out.values())
    return out
