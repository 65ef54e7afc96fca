"""The outcome of one scored grasp attempt: the one list of what a score reports.

Every value a score reports is a field of :class:`GraspOutcome` (units in the names: ``_m``
metres, ``_rad`` radians, ``_n`` newtons). Both other shapes of a score are derived from this
field list, not written out again: a field's name is its key in the env's ``info``
(:meth:`GraspOutcome.info`), and its ``record`` metadata (:class:`Recorded`) names the episode
record fields it fills and how (:func:`cotograsp_gym.records.score_fields`, which reads an
``info``: records are also made from infos that crossed a process). Adding a score field is one
field here, plus its type and default in the record schema
(:class:`cotograsp_gym.records.EpisodeRecord`) if it is recorded.

The env builds the outcome (:class:`cotograsp_gym.envs.cotograsp_env.CoToGraspEnv`) from the
scoring engine's :class:`cotograsp_gym.sim.scoring.GraspScore` and the request.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

# How an info value fills a record field (Recorded.rule; records.score_fields applies them).
RECORD_RULES = ("value", "flag", "finite", "if_requested", "score_if_requested", "matches_request", "entry")


@dataclasses.dataclass(frozen=True)
class Recorded:
    """One record field an info value fills.

    Attributes:
        key: the record field (:class:`cotograsp_gym.records.EpisodeRecord`).
        rule: "value" (as it is, a list copied), "flag" (a bool), "finite" (a float; None for
            None, NaN or an infinity, which JSON lacks), "if_requested" (a bool, False for a
            grasp no topology was requested of), "score_if_requested" (a float, None without
            a request), "matches_request" (whether the value is the requested topology) or
            "entry" (a list under ``entry`` of the record's dict field ``key``, which is
            there only when some entry is non-empty).
        entry: the dict entry of an "entry" rule.
    """

    key: str
    rule: str = "value"
    entry: str | None = None

    def __post_init__(self) -> None:
        if self.rule not in RECORD_RULES:
            raise ValueError(f"record rule {self.rule!r} not in {list(RECORD_RULES)}")
        if (self.rule == "entry") != (self.entry is not None):
            raise ValueError(f"record rule {self.rule!r}: entry {self.entry!r} is for 'entry' rules only")


def scored(*recorded: Recorded) -> Any:
    """A :class:`GraspOutcome` field that fills the record fields ``recorded`` (none: info only)."""
    return dataclasses.field(metadata={"record": recorded})


def _plain(value: Any) -> Any:
    """An outcome value as info holds it: tuples as lists, mappings as dicts (recursively)."""
    if isinstance(value, tuple):
        return [_plain(item) for item in value]
    if isinstance(value, Mapping):
        return {key: _plain(item) for key, item in value.items()}
    return value


@dataclasses.dataclass(frozen=True)
class GraspOutcome:
    """Everything the score of one grasp attempt reports, for one requested topology.

    Zone lists are sorted zone ids; "post-physics" values are read at the end of the shake,
    "pre" ones at the planned grasp (see the env's ``## Info``).

    Attributes:
        is_success: the shake test held the object.
        failure_reason: None, or why it failed ("penetration", "displacement", "rotation",
            "contact_force", "contact_lost", "unstable_simulation", the lift's
            "table_penetration", "table_collision", "slip", "not_lifted", "invalid_rotation",
            "targets_beyond_limits").
        object: the object id.
        requested_topology: the requested template id.
        attempt: the episode's attempt number.
        topology_label: post-physics label ("unknown" / "none" are named categories).
        topology_label_pre: label of the planned grasp's zones.
        topology_match: succeeded and labelled as requested.
        topology_ties: templates tied with the post-physics label.
        tversky: post-physics Tversky score against the requested template.
        tversky_pre: the same at the planned grasp.
        achieved_zones: post-physics zones.
        achieved_zones_pre: zones at the planned grasp.
        achieved_zones_mujoco: zones of MuJoCo's own contacts after the squeeze.
        achieved_zones_per_direction: direction name ("+x" ...) -> zones at its end.
        displacement_m: the judged displacement (worst direction; sequential directions:
            start to end).
        rotation_rad: the worst direction's rotation.
        displacement_per_direction_m: (6,) displacement per direction.
        penetration_m: deepest hand-object penetration at the planned grasp.
        max_contact_force_n: largest hand-object contact force the protocol checks.
        joints_clipped: the grasp's joints beyond their limits (held at the limit).
        squeeze_joints_clipped: likewise for a planner-supplied squeeze target.
        pregrasp_joints_clipped: likewise for a planner-supplied pregrasp target.
        squeeze_source: "planner" or the squeeze rule that made the targets.
        pregrasp_source: "planner" or "rule".
        reward_success: the success term of the reward.
        reward_topology: the topology term.
        reward_match: the match term.
        reward_penetration: the penetration term.
        reward: the sum of the terms.
    """

    is_success: bool = scored(Recorded("is_success", "flag"))
    failure_reason: str | None = scored(Recorded("failure_reason"))
    object: str = scored()
    requested_topology: str = scored()
    attempt: int = scored()
    topology_label: str = scored(Recorded("topology_label"))
    topology_label_pre: str = scored(Recorded("topology_label_pre"), Recorded("topology_match_pre", "matches_request"))
    topology_match: bool = scored(Recorded("topology_match", "if_requested"))
    topology_ties: tuple[str, ...] = scored(Recorded("topology_ties"))
    tversky: float = scored(Recorded("tversky", "score_if_requested"))
    tversky_pre: float = scored()
    achieved_zones: tuple[int, ...] = scored(Recorded("achieved_zones"))
    achieved_zones_pre: tuple[int, ...] = scored(Recorded("achieved_zones_pre"))
    achieved_zones_mujoco: tuple[int, ...] = scored()
    achieved_zones_per_direction: Mapping[str, tuple[int, ...]] = scored()
    displacement_m: float = scored(Recorded("displacement_m", "finite"))
    rotation_rad: float = scored(Recorded("rotation_rad", "finite"))
    displacement_per_direction_m: tuple[float, ...] = scored()
    penetration_m: float = scored(Recorded("penetration_m", "finite"))
    max_contact_force_n: float = scored()
    joints_clipped: tuple[str, ...] = scored(Recorded("clipped_joints", "entry", "joint_angles_rad"))
    squeeze_joints_clipped: tuple[str, ...] = scored(Recorded("clipped_joints", "entry", "squeeze_joints_rad"))
    pregrasp_joints_clipped: tuple[str, ...] = scored(Recorded("clipped_joints", "entry", "pregrasp_joints_rad"))
    squeeze_source: str = scored(Recorded("squeeze_source"))
    pregrasp_source: str = scored(Recorded("pregrasp_source"))
    reward_success: float = scored()
    reward_topology: float = scored()
    reward_match: float = scored()
    reward_penetration: float = scored()
    reward: float = scored()

    def info(self) -> dict[str, Any]:
        """The env's ``info``: every field under its name, tuples as lists."""
        return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}


INFO_KEYS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(GraspOutcome))
# (info key, record field it fills) for every recorded field, in field order
RECORDED: tuple[tuple[str, Recorded], ...] = tuple(
    (f.name, recorded) for f in dataclasses.fields(GraspOutcome) for recorded in f.metadata["record"]
)
