"""Where a grasp in progress starts: a palm pose and palm-frame contact targets.

A *proposal source* is any object with ``propose(obs, topology, rng) -> Proposal``. The
refinement env and the ``cotograsp-rl`` planner only see this protocol.

:class:`CoToGraspProposals` is the CoToGrasp planner's steps 1-5 (pose sampling, network,
label-consistency and force-closure checks, resampling): its accepted pose and the W points
of its predicted contact map that carry the template's zones, i.e. exactly what the planner
hands its own optimiser.

:class:`TemplateProposals` (the default; what the shipped policy was trained on) conditions on the requested topology
without learning: the topology-conditioned pose sampler (palm or distal, paper supp. E)
places the palm, and each zone of the requested template is projected onto the object: the
``points_per_zone`` observed surface points (palm frame) nearest to that zone's
sub-workspace (every place a handprint point of that zone can reach) become its targets.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from cotograsp_gym.hands import HandSpec, load_hand
from cotograsp_gym.planners.pipeline.pose_sampling import PoseSampler

POINTS_PER_ZONE = 4  # ours: a few targets per zone, like a predicted contact patch


@dataclass(frozen=True)
class Proposal:
    rotation: NDArray[np.float64]  # (3, 3) palm axes in the object frame
    translation: NDArray[np.float64]  # (3,)
    target_points: NDArray[np.float64]  # (K, 3) palm frame
    target_zones: NDArray[np.int64]  # (K,) zone of each target (> 0)


class ProposalSource(Protocol):
    def propose(self, obs: dict[str, Any], topology: str, rng: np.random.Generator) -> Proposal: ...


class TemplateProposals:
    """Topology-conditioned pose + the template's zones projected onto the object."""

    name = "template"

    def __init__(self, hand: str | HandSpec, points_per_zone: int = POINTS_PER_ZONE):
        self.hand = hand if isinstance(hand, HandSpec) else load_hand(hand)
        self.sampler = PoseSampler(self.hand)
        self.points_per_zone = int(points_per_zone)
        self._trees: dict[int, cKDTree | None] = {}

    def _tree(self, zone: int) -> cKDTree | None:
        if zone not in self._trees:
            workspace = self.sampler.sub_workspace([zone], truncated=False)
            self._trees[zone] = cKDTree(workspace) if len(workspace) else None
        return self._trees[zone]

    def propose(self, obs, topology, rng) -> Proposal:
        points = np.asarray(obs["points"], dtype=np.float64)
        normals = np.asarray(obs["normals"], dtype=np.float64)
        zones = tuple(int(z) for z in self.hand.library[topology])
        poses = self.sampler.sample(points, zones, 1, rng)
        if len(poses) == 0:  # the distal sampler found no free pose: fall back to a palm pose
            poses = self.sampler.palm(points, 1, rng)
        local, _ = poses.object_in_palm(points, normals)
        local = local[0]
        target_points, target_zones = [], []
        for zone in zones:
            tree = self._tree(zone)
            if tree is None:
                continue
            distance, _ = tree.query(local)
            chosen = np.argsort(distance)[: self.points_per_zone]
            target_points.append(local[chosen])
            target_zones.append(np.full(len(chosen), zone, dtype=np.int64))
        return Proposal(poses.rotations[0], poses.translations[0], np.concatenate(target_points), np.concatenate(target_zones))


class CoToGraspProposals:
    """The CoToGrasp planner's checked candidate as a proposal (see the module docstring).

    Args:
        hand: hand id or spec (ignored when ``planner`` is given).
        planner: a :class:`cotograsp_gym.planners.cotograsp.planner.CoToGraspPlanner` (default: the
            shipped checkpoint, all checks on).
    """

    name = "cotograsp"

    def __init__(self, hand: str | HandSpec, planner=None):
        if planner is None:
            from cotograsp_gym.planners.cotograsp.planner import CoToGraspPlanner

            planner = CoToGraspPlanner(hand)
        self.planner = planner
        self.hand = planner.hand

    def propose(self, obs, topology, rng) -> Proposal:
        import torch

        obs = dict(obs)
        obs["topology_index"] = self.hand.library_index[topology]
        generator = torch.Generator().manual_seed(int(rng.integers(2**31)))
        chosen, _ = self.planner.propose_candidates(obs, 1, rng, generator)
        if not chosen:
            raise RuntimeError(f"the CoToGrasp planner found no pose for {topology!r} on this object")
        rotation, translation, labels = chosen[0]
        points, zones = self.planner.contact_targets(labels, self.hand.template_zones(topology))
        return Proposal(np.asarray(rotation, dtype=np.float64), np.asarray(translation, dtype=np.float64),
                        np.asarray(points, dtype=np.float64), np.asarray(zones, dtype=np.int64))

    def propose_batch(self, obs, topologies, rng) -> list[Proposal]:
        """One proposal per requested topology (K,) on one object, all requests in one
        :meth:`propose_many` call (one network pass per round); a request with no pose gets
        the :class:`TemplateProposals` one (as the refinement env's fallback)."""
        import torch

        generator = torch.Generator().manual_seed(int(rng.integers(2**31)))
        wanted = [(self.hand.library_index[t], 1) for t in topologies]
        chosen, _ = self.planner.propose_many(obs, wanted, rng, generator)
        out = []
        for topology, candidates in zip(topologies, chosen):
            if not candidates:
                if getattr(self, "_fallback", None) is None:
                    self._fallback = TemplateProposals(self.hand)
                out.append(self._fallback.propose(obs, topology, rng))
                continue
            rotation, translation, labels = candidates[0]
            points, zones = self.planner.contact_targets(labels, self.hand.template_zones(topology))
            out.append(Proposal(np.asarray(rotation, dtype=np.float64), np.asarray(translation, dtype=np.float64),
                                np.asarray(points, dtype=np.float64), np.asarray(zones, dtype=np.int64)))
        return out


PROPOSAL_SOURCES = {"template": TemplateProposals, "cotograsp": CoToGraspProposals}


class PooledProposals:
    """Proposals drawn from a pool per (object, topology), filled on first use.

    The CoToGrasp source's network and checks cost more than the rest of an episode (measured
    in ``results/reference/rl_throughput/``), so batching the optimiser and the scoring alone
    cannot speed up rollouts from CoToGrasp starts by much; a pool pays that cost once per
    ``pool_size`` starts of a pair and reuses them (each draw is uniform over the pool, so an
    episode still sees every start of its pair). The pool is keyed by the object's id (the
    observation's ``object`` entry) and the topology; a pool entry was planned on one observed
    point cloud of the object and is reused on other clouds of the same object.

    Args:
        source: the proposal source that fills the pool.
        pool_size: starts per (object, topology) pair.
    """

    def __init__(self, source, pool_size: int):
        if int(pool_size) < 1:
            raise ValueError(f"pool_size must be >= 1, got {pool_size!r}")
        self.source, self.pool_size = source, int(pool_size)
        self.hand = source.hand
        self.pools: dict[tuple[str, str], list[Proposal]] = {}
        self.name = f"pooled-{getattr(source, 'name', type(source).__name__)}"

    def _pool(self, obs, topology, rng) -> list[Proposal]:
        if "object" not in obs:
            raise ValueError("PooledProposals keys its pools by the observation's 'object' id, which this observation "
                             "lacks (the refinement envs add it)")
        key = (str(obs["object"]), topology)
        if key not in self.pools:
            batch = getattr(self.source, "propose_batch", None)
            wanted = [topology] * self.pool_size
            self.pools[key] = batch(obs, wanted, rng) if batch else [self.source.propose(obs, t, rng) for t in wanted]
        return self.pools[key]

    def propose(self, obs, topology, rng) -> Proposal:
        pool = self._pool(obs, topology, rng)
        return pool[int(rng.integers(len(pool)))]

    def propose_batch(self, obs, topologies, rng) -> list[Proposal]:
        return [self.propose(obs, t, rng) for t in topologies]
