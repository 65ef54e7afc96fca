"""Running units of work: each (planner, hand, object) planned with one ``plan_unit`` call and
scored in one batch, in this process, a spawned process pool or Ray; per-process caches of
envs and planners (the worker side of ``benchmarks/run.py``)."""

from __future__ import annotations

import time
import traceback
from collections.abc import Iterator
from typing import Any

from cotograsp_gym.benchmarks.harness import object_specs
from cotograsp_gym.benchmarks.harness.episodes import Episode

# ------------------------------------------------------------------------- worker side

_WORKER_CACHE: dict[tuple, Any] = {}


def worker_setup(protocol: str, objects_spec: str | None = None) -> None:
    """Per-process set-up: one torch thread (processes are the parallelism), and the object
    folder registered (``folder:NAME/...`` ids are per-process names). Only registered:
    the main process has opened and judged every file, and a worker opens an object on
    its first unit (opening the whole set here judged each rejected file again in every
    worker)."""
    _WORKER_CACHE["protocol"] = protocol
    for item in object_specs.object_items(objects_spec or ""):
        if object_specs.is_object_folder(item):
            from cotograsp_gym.objects import register_object_folder

            register_object_folder(item)
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass


def _env(episode: Episode):
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv

    protocol = _WORKER_CACHE.get("protocol", "paper")
    env_key = ("env", episode.hand, episode.object, protocol)
    if env_key not in _WORKER_CACHE:
        from cotograsp_gym.sim.protocols import LiftProtocol, get_protocol

        # a protocol with a table shows it to the planners (those that use it say so in their README)
        table = isinstance(get_protocol(protocol), LiftProtocol)
        _WORKER_CACHE[env_key] = CoToGraspEnv(hand=episode.hand, objects=[episode.object], protocol=protocol,
                                              observe_table=table)
    return _WORKER_CACHE[env_key]


def _planner(episode: Episode):
    from cotograsp_gym import planners

    planner_key = ("planner", episode.planner, episode.hand)
    if planner_key not in _WORKER_CACHE:
        _WORKER_CACHE[planner_key] = planners.make(episode.planner, hand=episode.hand)
    return _WORKER_CACHE[planner_key]


def _base_record(episode: Episode, protocol: str) -> dict[str, Any]:
    from cotograsp_gym import planners
    from cotograsp_gym.hands import load_hand
    from cotograsp_gym.records import EpisodeRecord
    from cotograsp_gym.sim.shake import get_protocol
    from cotograsp_gym.taxonomy import get_topology

    return EpisodeRecord(
        episode_key=episode.key,
        planner=episode.planner,
        conditioned=bool(planners.planner_class(episode.planner).conditioned),
        hand=episode.hand,
        n_templates=len(load_hand(episode.hand).library),
        object=episode.object,
        requested_topology=episode.topology,
        group=get_topology(episode.topology).group if episode.topology else None,
        attempt=episode.attempt,
        seed=episode.seed,
        protocol=protocol,
        squeeze_rule=get_protocol(protocol).squeeze.rule,
    ).to_json_dict()


def _scored_record(record: dict[str, Any], episode: Episode, info: dict[str, Any]) -> dict[str, Any]:
    from cotograsp_gym.records import score_fields

    record.update(score_fields(info, episode.topology))
    return record


def _failed(records: list[dict[str, Any]], stage: str, error: Exception) -> list[dict[str, Any]]:
    for record in records:
        if record["status"] == "ok":
            record["status"] = stage
            record["error"] = f"{type(error).__name__}: {error}"
            record["traceback"] = traceback.format_exc(limit=4)
    return records


def run_unit(unit: tuple[list[Episode], frozenset[str]]) -> list[dict[str, Any]]:
    """Plan and score one unit: every episode of one (planner, hand, object).

    The planner answers all of the unit's requests in one ``plan_unit`` call and the grasps
    are scored in one batch, so the grasps depend on the whole unit: a unit is always planned
    complete (the same requests in the same order, whatever is already on file), and only its
    episodes not in ``done`` are scored and returned. Never raises: errors become each
    record's status. ``planner_time_s`` / ``sim_time_s`` are the unit's seconds divided by its
    number of planned / scored episodes.

    Args:
        unit: (the unit's episodes in plan order, keys already on file).
    """
    from cotograsp_gym.records import finite_or_none
    from cotograsp_gym.planners.base import PlanRequest, as_unit_plan

    episodes, done = unit
    protocol = _WORKER_CACHE.get("protocol", "paper")
    records = [_base_record(e, protocol) for e in episodes]
    stage = "object_error"
    try:
        env = _env(episodes[0])
        requests, topologies = [], []
        for episode, record in zip(episodes, records):
            options = {"object": episode.object}
            if episode.topology is not None:
                options["topology"] = episode.topology
            obs, reset_info = env.reset(seed=episode.seed, options=options)
            requests.append(PlanRequest(obs, episode.seed, 1))
            topologies.append(reset_info["requested_topology"])
            record["object_convexity"] = finite_or_none(getattr(env.current_object, "convexity", 1.0))
        stage = "planner_error"
        planner = _planner(episodes[0])
        start = time.perf_counter()
        answers = as_unit_plan(planner.plan_unit(requests)).grasps  # built-in: UnitPlan; installed: lists
        planner_s = (time.perf_counter() - start) / len(episodes)
        if len(answers) != len(requests):
            raise RuntimeError(f"planner {episodes[0].planner} answered {len(answers)} of {len(requests)} requests")
    except Exception as error:  # recorded, the run goes on
        return [r for r, e in zip(_failed(records, stage, error), episodes) if e.key not in done]
    todo, grasps = [], []
    for i, (episode, record, answer) in enumerate(zip(episodes, records, answers)):
        record["planner_time_s"] = planner_s
        record["planner_batch_size"] = len(episodes)
        if episode.key in done:
            continue
        if not answer:
            record["status"] = "planner_error"
            record["error"] = f"RuntimeError: planner {episode.planner} returned no grasp"
            continue
        record["grasp"] = answer[0].to_record()
        todo.append(i)
        grasps.append(answer[0])
    try:
        start = time.perf_counter()
        infos = env.unwrapped.score_grasps(grasps, [topologies[i] for i in todo]) if grasps else []
        sim_s = (time.perf_counter() - start) / max(1, len(grasps))
    except Exception as error:  # recorded, the run goes on
        _failed([records[i] for i in todo], "sim_error", error)
    else:
        for i, info in zip(todo, infos):
            records[i]["sim_time_s"] = sim_s
            _scored_record(records[i], episodes[i], info)
    return [r for r, e in zip(records, episodes) if e.key not in done]


def execute(
    units: list[tuple[list[Episode], frozenset[str]]],
    workers: int,
    backend: str,
    protocol: str,
    objects_spec: str | None = None,
) -> Iterator[list[dict[str, Any]]]:
    """Records of each unit (:func:`plan_units`) as the units finish (any order)."""
    if backend == "ray":
        yield from _execute_ray(units, workers, protocol, objects_spec)
        return
    if workers <= 1:
        worker_setup(protocol, objects_spec)
        for unit in units:
            yield run_unit(unit)
        return
    import multiprocessing

    context = multiprocessing.get_context("spawn")  # no forked MuJoCo/torch state
    with context.Pool(workers, initializer=worker_setup, initargs=(protocol, objects_spec)) as pool:
        yield from pool.imap_unordered(run_unit, units, chunksize=1)


def _execute_ray(
    units: list[tuple[list[Episode], frozenset[str]]], workers: int, protocol: str, objects_spec: str | None
) -> Iterator[list[dict[str, Any]]]:
    try:
        import ray
    except ImportError as error:
        raise SystemExit("--backend ray needs Ray: pip install 'cotograsp-gym[ray]'") from error
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(num_cpus=max(1, workers), include_dashboard=False, log_to_driver=False)

    @ray.remote(num_cpus=1)
    def remote_unit(unit) -> list[dict[str, Any]]:
        if _WORKER_CACHE.get("protocol") != protocol:
            worker_setup(protocol, objects_spec)
        return run_unit(unit)

    try:
        pending = [remote_unit.remote(u) for u in units]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        if started_here:
            ray.shutdown()

