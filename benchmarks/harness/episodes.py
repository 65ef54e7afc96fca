"""The run's episodes (one grasp to plan and score each) and its units of work (planner,
hand, object), with per-episode seeds that depend only on (run seed, episode key)."""

from __future__ import annotations

import argparse
import dataclasses
import zlib

import numpy as np


@dataclasses.dataclass(frozen=True)
class Episode:
    """One grasp to plan and score."""

    key: str
    planner: str
    hand: str
    object: str
    topology: str | None  # None for unconditioned planners
    attempt: int
    seed: int


def episode_seed(run_seed: int, key: str) -> int:
    """Per-episode seed from (run seed, key): independent of workers and order."""
    return int(np.random.SeedSequence([run_seed, zlib.crc32(key.encode())]).generate_state(1)[0])


def plan_episodes(args: argparse.Namespace) -> list[Episode]:
    """Every episode of the run, ordered by (planner, hand, object) so workers reuse scenes."""
    from cotograsp_gym import planners
    from cotograsp_gym.hands import load_hand

    episodes = []
    args.skipped_planner_hands = []
    for planner_name in args.planner_names:
        planner_class = planners.planner_class(planner_name)
        conditioned = planner_class.conditioned
        for hand_id in args.hand_ids:
            if not planner_class.supports(hand_id):  # e.g. no trained checkpoint for this hand
                args.skipped_planner_hands.append(f"{planner_name}|{hand_id}")
                continue
            library = load_hand(hand_id).topology_ids
            topologies = [t for t in library if args.topology_ids is None or t in args.topology_ids]
            for object_id in args.object_ids:
                if conditioned:
                    work = [(t, a) for t in topologies for a in range(args.attempts)]
                else:
                    work = [(None, a) for a in range(args.attempts * len(topologies))]
                for topology, attempt in work:
                    key = f"{planner_name}|{hand_id}|{object_id}|{topology or '-'}|{attempt}"
                    episodes.append(
                        Episode(key, planner_name, hand_id, object_id, topology, attempt,
                                episode_seed(args.seed, key))
                    )
    return episodes


def plan_units(episodes: list[Episode], done: set[str]) -> list[tuple[list[Episode], frozenset[str]]]:
    """The units (planner, hand, object) that still have an episode to run, each complete.

    Args:
        episodes: every episode of the run, in plan order.
        done: keys of the episodes already on file.

    Returns:
        Per unit with missing episodes: (all its episodes in plan order, its keys on file).
    """
    units: dict[tuple[str, str, str], list[Episode]] = {}
    for episode in episodes:
        units.setdefault((episode.planner, episode.hand, episode.object), []).append(episode)
    out = []
    for members in units.values():
        on_file = frozenset(e.key for e in members if e.key in done)
        if len(on_file) < len(members):
            out.append((members, on_file))
    return out

