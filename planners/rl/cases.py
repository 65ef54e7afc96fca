"""The episode runner of the RL evaluations (:mod:`cotograsp_gym.planners.rl.evaluate`, :mod:`cotograsp_gym.planners.rl.headroom`).

A *case* is (seed, held-out object, requested topology): the inner ``CoToGrasp-v1`` env is
reset to it with the case's seed (:func:`episode_seed`) and one proposal (palm pose + contact
targets) is drawn from the same seed, so every controller of every evaluation starts from the
same place. Per case the evaluation optimises the proposal once per controller; the runner
scores all of the case's grasps in one batch and writes one record per grasp: the case's keys
(``object``, ``topology``, ``seed``, ``controller``), the score fields of the episode-record
schema (:func:`cotograsp_gym.records.score_fields`: ``is_success``, ``topology_match``,
``tversky``, ``topology_label``) and the evaluation's extras. Writes ``records.jsonl``,
``summary.json`` (meta + summary) and ``summary.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
import zlib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cotograsp_gym.planners.rl.train import HELD_OUT

Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile (two-sided 95 % interval)
REFINE_SCORE_FIELDS = ("is_success", "topology_match", "tversky", "topology_label")  # of the record schema


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """95 % Wilson score interval of k successes in n trials."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def episode_seed(seed: int, object_id: str, hand, topology: str) -> int:
    """The seed of one (seed, object, topology) case: the same proposal wherever it is used."""
    return int(np.random.SeedSequence([seed, zlib.crc32(object_id.encode()), hand.library_index[topology]]).generate_state(1)[0])


def iter_cases(env, proposals, seeds, objects, topologies) -> Iterator[tuple]:
    """Yield ``(seed, object, topology, obs, proposal)`` for every case, ``env`` reset to it
    and one proposal drawn from the case's :func:`episode_seed`."""
    for seed in seeds:
        for obj in objects:
            for topology in topologies:
                case_seed = episode_seed(seed, obj, env.hand, topology)
                obs, _ = env.reset(seed=case_seed, options={"object": obj, "topology": topology})
                yield seed, obj, topology, obs, proposals.propose(obs, topology, np.random.default_rng(case_seed))


def refine_record(keys: Mapping[str, Any], info: Mapping[str, Any], extra: Mapping[str, Any]) -> dict[str, Any]:
    """One scored grasp's record: ``keys`` + the schema's score fields of ``info`` + ``extra``."""
    from cotograsp_gym.records import score_fields

    scored = score_fields(info, keys["topology"])
    return {**keys, **{name: scored[name] for name in REFINE_SCORE_FIELDS}, **extra}


def add_case_arguments(parser: argparse.ArgumentParser, seeds: list[int], proposals: str) -> None:
    """The options every evaluation has (its own defaults for the seeds and the starts)."""
    parser.add_argument("--hand", default="shadow")
    parser.add_argument("--objects", nargs="+", default=list(HELD_OUT))
    parser.add_argument("--topologies", nargs="+", default=None, help="default: the hand's whole library")
    parser.add_argument("--seeds", nargs="+", type=int, default=seeds)
    parser.add_argument("--proposals", default=proposals, choices=("template", "cotograsp"),
                        help="where every controller starts (cotograsp_gym.planners.rl.proposals)")
    parser.add_argument("--out", required=True)


@dataclass
class CaseRun:
    """What every case of an evaluation shares: the inner env, its hand, the plain optimiser
    (one clone, as the RL env), the proposal source and the topologies."""

    env: Any
    hand: Any
    optimiser: Any
    proposals: Any
    topologies: list[str]


def open_run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> CaseRun:
    """One torch thread, the env over ``args.objects``, the optimiser and the proposals;
    unknown ``--topologies`` are a usage error."""
    import torch

    torch.set_num_threads(1)
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
    from cotograsp_gym.planners.pipeline.optimiser import JointOptimiser, OptimiserConfig
    from cotograsp_gym.planners.rl.proposals import PROPOSAL_SOURCES

    env = CoToGraspEnv(hand=args.hand, objects=args.objects)
    hand = env.hand
    topologies = args.topologies or list(hand.topology_ids)
    bad = sorted(set(topologies) - set(hand.topology_ids))
    if bad:
        parser.error(f"unknown topologies {bad} for {hand.id}; valid: {', '.join(hand.topology_ids)}")
    return CaseRun(env, hand, JointOptimiser(hand, OptimiserConfig(clones=1)), PROPOSAL_SOURCES[args.proposals](hand), topologies)


CaseGrasps = Callable[[int, str, str, Mapping[str, Any], Any], Mapping[str, tuple[Any, Mapping[str, Any]]]]


def run_cases(run: CaseRun, args: argparse.Namespace, grasps_of_case: CaseGrasps,
              info_fields: Mapping[str, Callable[[Mapping[str, Any], str], Any]] | None = None) -> tuple[list[dict], float]:
    """Every case of the run: ``grasps_of_case(seed, object, topology, obs, proposal)`` ->
    {controller: (grasp, extra record fields)}, scored in one batch per case, one record per
    grasp appended to ``<out>/records.jsonl``. ``info_fields``: more record fields, each
    ``name -> f(info, requested topology)``.

    Returns:
        (the records, wall-clock seconds).
    """
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    records: list[dict] = []
    start = time.time()
    with open(out / "records.jsonl", "w") as log:
        for seed, obj, topology, obs, proposal in iter_cases(run.env, run.proposals, args.seeds, args.objects, run.topologies):
            grasps = grasps_of_case(seed, obj, topology, obs, proposal)
            names = list(grasps)
            infos = run.env.score_grasps([grasps[name][0] for name in names])
            for name, info in zip(names, infos):
                keys = {"object": obj, "topology": topology, "seed": seed, "controller": name}
                extra = {**grasps[name][1], **{k: f(info, topology) for k, f in (info_fields or {}).items()}}
                record = refine_record(keys, info, extra)
                records.append(record)
                log.write(json.dumps(record) + "\n")
                log.flush()
    return records, time.time() - start


def write_summary(out: str | Path, summary: dict, meta: dict, text: str) -> None:
    """``summary.json`` (meta with the record schema's version + summary) and ``summary.md``
    (text) in ``out``; prints the text."""
    from cotograsp_gym.records import SCHEMA_VERSION

    out = Path(out)
    meta = {**meta, "record_schema_version": SCHEMA_VERSION}
    (out / "summary.json").write_text(json.dumps({"meta": meta, **summary}, indent=2) + "\n")
    (out / "summary.md").write_text(text)
    print(text)
