"""Self-collision of a hand and sampling of random valid joint configurations.

The check runs on a dedicated model of the hand alone (palm fixed) in which *every* pair of
collision geoms may collide, except pairs of bodies that are kinematically adjacent: a body
and its nearest ancestor that owns collision geoms (e.g. a proximal phalanx and the palm:
the knuckle between them has no geometry), plus the pairs the hand's MJCF already excludes.
The simulation model, by contrast, keeps the hand's own collision filtering (the Shadow
model only lets selected finger pairs touch), so this check is the stricter one.

Sampling is uniform inside the joint limits with rejection of self-colliding samples, as the
the authors' data generation does (docs/sources.md#ref-pipeline), with a bounded number of attempts.
"""

from __future__ import annotations

from functools import cached_property

import mujoco
import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.errors import CoToGraspError
from cotograsp_gym.hands.spec import HandSpec, load_hand

# Penetration a pose may have and still count as free: ~the steady-state soft-contact
# compliance seen between touching hand geoms in MuJoCo (0.2-0.6 mm, docs/sources.md#physics-prototype).
SELF_PENETRATION_TOLERANCE_M = 0.001
MAX_SAMPLING_ROUNDS = 1000  # bound on rejection-sampling rounds (each draws a full batch)


class SelfCollisionChecker:
    """Checks joint vectors of one hand for self-penetration.

    Args:
        hand: hand id or spec.
        tolerance_m: penetration depth above which a pose is self-colliding.
    """

    def __init__(self, hand: str | HandSpec, tolerance_m: float = SELF_PENETRATION_TOLERANCE_M):
        self.hand = hand if isinstance(hand, HandSpec) else load_hand(hand)
        self.tolerance_m = float(tolerance_m)
        self.model = self._build_model()
        self.data = mujoco.MjData(self.model)

    def _build_model(self) -> mujoco.MjModel:
        spec = self.hand.standalone_spec()
        for pair in list(spec.pairs):
            spec.delete(pair)
        for geom in spec.geoms:
            if geom.contype or geom.conaffinity:
                geom.contype, geom.conaffinity = 1, 1
        for first, second in self.ignored_body_pairs:
            spec.add_exclude(bodyname1=first, bodyname2=second)
        return spec.compile()

    @cached_property
    def ignored_body_pairs(self) -> tuple[tuple[str, str], ...]:
        """Body pairs (model names) never checked: collision-adjacent bodies and MJCF excludes."""
        model = self.hand.standalone_model
        has_geometry = np.zeros(model.nbody, dtype=bool)
        for g in self.hand.collision_geoms:
            has_geometry[model.geom_bodyid[g]] = True
        pairs: set[tuple[str, str]] = set()
        for body in range(1, model.nbody):
            if not has_geometry[body]:
                continue
            ancestor = int(model.body_parentid[body])
            while ancestor > 0 and not has_geometry[ancestor]:
                ancestor = int(model.body_parentid[ancestor])
            if ancestor > 0:
                pairs.add((model.body(ancestor).name, model.body(body).name))
        for e in range(model.nexclude):
            signature = int(model.exclude_signature[e])
            first, second = signature >> 16, signature & 0xFFFF
            pairs.add((model.body(first).name, model.body(second).name))
        return tuple(sorted(pairs))

    def penetration_m(self, joint_angles_rad: NDArray[np.float64]) -> NDArray[np.float64]:
        """Deepest self-penetration of each joint vector (0 if none).

        Args:
            joint_angles_rad: (B, n_joints) or (n_joints,).

        Returns:
            (B,) penetration depths in metres.
        """
        q = np.atleast_2d(np.asarray(joint_angles_rad, dtype=np.float64))
        if q.shape[1] != self.hand.n_joints:
            raise ValueError(
                f"joint vectors of hand {self.hand.id} have {self.hand.n_joints} entries; "
                f"got shape {q.shape}"
            )
        depth = np.zeros(len(q))
        for i, joint_vector in enumerate(q):
            self.data.qpos[:] = joint_vector
            mujoco.mj_kinematics(self.model, self.data)
            mujoco.mj_collision(self.model, self.data)
            if self.data.ncon:
                depth[i] = max(0.0, -float(self.data.contact.dist[: self.data.ncon].min()))
        return depth

    def colliding_pairs(self, joint_vector: NDArray[np.float64]) -> list[tuple[str, str, float]]:
        """(geom, geom, penetration m) of every penetrating pair at one joint vector."""
        self.penetration_m(joint_vector)
        out = []
        for c in range(self.data.ncon):
            contact = self.data.contact[c]
            if -contact.dist > self.tolerance_m:
                out.append(
                    (
                        self.model.geom(contact.geom1).name,
                        self.model.geom(contact.geom2).name,
                        -float(contact.dist),
                    )
                )
        return out

    def is_free(self, joint_angles_rad: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(B,) whether each joint vector is within limits and free of self-collision."""
        q = np.atleast_2d(np.asarray(joint_angles_rad, dtype=np.float64))
        in_limits = np.all(
            (q >= self.hand.joint_lower_rad) & (q <= self.hand.joint_upper_rad), axis=1
        )
        return in_limits & (self.penetration_m(q) <= self.tolerance_m)


def sample_valid_joint_angles(
    hand: str | HandSpec,
    n: int,
    rng: np.random.Generator,
    checker: SelfCollisionChecker | None = None,
    max_rounds: int = MAX_SAMPLING_ROUNDS,
) -> NDArray[np.float64]:
    """Random joint vectors, uniform in the joint limits, without self-collision.

    Args:
        hand: hand id or spec.
        n: number of joint vectors.
        rng: random generator (the only source of randomness).
        checker: a checker to reuse (built if None).
        max_rounds: bound on rejection rounds.

    Returns:
        (n, n_joints) joint angles in rad.

    Raises:
        CoToGraspError: if fewer than n valid samples were found within ``max_rounds``.
    """
    checker = checker or SelfCollisionChecker(hand)
    spec = checker.hand
    accepted: list[NDArray[np.float64]] = []
    count = 0
    for _ in range(max_rounds):
        batch = rng.uniform(spec.joint_lower_rad, spec.joint_upper_rad, size=(max(n - count, 8), spec.n_joints))
        good = batch[checker.is_free(batch)]
        accepted.append(good)
        count += len(good)
        if count >= n:
            return np.concatenate(accepted)[:n]
    raise CoToGraspError(
        f"hand {spec.id}: found only {count} of {n} self-collision-free samples in "
        f"{max_rounds} rounds"
    )
