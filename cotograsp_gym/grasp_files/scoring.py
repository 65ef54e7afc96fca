"""Scoring a :class:`~cotograsp_gym.grasp_files.GraspTable` in the env: the engine of the
``score`` command (``benchmarks/score.py``) and of :func:`score`, the one-liner for notebooks.

A unit of work is up to ``chunk`` grasps of one object, scored in one batch by the env's
scoring engine (``CoToGraspEnv.score_grasps``, the call the harness makes per unit); units
run here or in spawned worker processes. Each grasp becomes one
:class:`~cotograsp_gym.records.EpisodeRecord` with :func:`~cotograsp_gym.records.score_fields`
(``planner`` is the label, ``attempt`` the grasp's row, ``seed`` null: scoring draws nothing),
plus a notes line (what the reader or importer noted, the joints the simulation held at their
limits). A grasp that is not a valid :class:`~cotograsp_gym.grasp.Grasp` gets status
``grasp_error`` (a failed attempt), an object that cannot be processed ``object_error``.

A grasp without a requested topology is still classified (its achieved ``topology_label`` is
in the record) and counts in SR and H_TC; TC and H_SR need a requested topology
(``docs/score_your_grasps.md``). A mesh object's grasps are shifted into the processed
object's frame (:func:`cotograsp_gym.grasp_files.objects.frame_offset_m`); the record holds
the grasp as scored.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

# Grasps per unit of work. The batch size barely moves the rate of score_grasps on 50
# jittered Shadow grasps of primitives/can (benchmarks/measurements/bench_score.py,
# results/reference/score_speed/): 1.04 / 1.10 / 1.34 grasps/s in batches of 1 / 10 / 50 on a
# loaded 2-core machine, 21.6 / 22.1 / 18.8 on the idle one. So the chunk is chosen by what
# it shares out: 50 gives 2 workers 20 units per 1,000 grasps of one object, and a unit of
# a few seconds idle (tens of seconds loaded) is what a kill can lose.
DEFAULT_CHUNK = 50


# ------------------------------------------------------------------------- units


@dataclass(frozen=True)
class ScoreUnit:
    """Up to ``chunk`` grasps of one object, scored in one batch.

    Attributes:
        hand, protocol, label: the run's hand id, protocol name and planner label.
        ref: the object (:class:`~cotograsp_gym.grasp_files.ObjectRef`).
        object_label: the object's id in the records.
        rows: (K,) the grasps' rows in the table; keys: their episode keys.
        rotation (K, 3, 3), translation_m (K, 3), joints_rad (K, J), pregrasp_rad /
            squeeze_rad (K, J) or None: the grasps as the file gives them.
        topologies: K requested topologies (None: none requested).
        notes: K reader / importer notes.
        cache_dir: object cache root (None: the default).
    """

    hand: str
    protocol: str
    label: str
    ref: Any
    object_label: str
    rows: tuple[int, ...]
    keys: tuple[str, ...]
    rotation: np.ndarray
    translation_m: np.ndarray
    joints_rad: np.ndarray
    pregrasp_rad: np.ndarray | None
    squeeze_rad: np.ndarray | None
    topologies: tuple[str | None, ...]
    notes: tuple[dict, ...]
    cache_dir: str | None = None


def object_label(ref) -> str:
    """The id of ``ref``'s object in the records: the registered id, or ``mesh:...@scale``
    (``pieces:...@scale`` for a pre-decomposed mesh)."""
    from cotograsp_gym.grasp_files.objects import mesh_object_id

    if ref.object_id is not None:
        return ref.object_id
    label = mesh_object_id(ref)
    return "pieces:" + label[len("mesh:"):] if ref.predecomposed else label


def episode_key(label: str, hand: str, obj: str, topology: str | None, row: int) -> str:
    """``label|hand|object|topology or -|row``: the harness's key layout, the row as attempt."""
    return f"{label}|{hand}|{obj}|{topology or '-'}|{row}"


def check_table(table, hand_id: str | None = None) -> None:
    """Refuse a table the env cannot score: another hand than ``hand_id``, a joint count
    that is not the hand's, a topology outside its library, an unregistered object id (each
    error names the valid values)."""
    from cotograsp_gym.errors import AssetNotFoundError, TopologyNotInLibraryError
    from cotograsp_gym.hands.spec import load_hand
    from cotograsp_gym.objects.sets import get_object
    from cotograsp_gym.validation import InvalidArgumentError

    hand = load_hand(table.hand)
    if hand_id is not None and load_hand(hand_id).id != hand.id:
        raise InvalidArgumentError(
            f"--hand {hand_id!r} differs from the grasp file's hand {hand.id!r}; give --hand "
            f"{hand.id} (or leave it out)")
    if table.joint_angles_rad.shape[1] != hand.n_joints:
        raise InvalidArgumentError(
            f"the grasps have {table.joint_angles_rad.shape[1]} joints; hand {hand.id} has "
            f"{hand.n_joints} ({', '.join(hand.joint_names)})")
    for row, topology in enumerate(table.topologies):
        if topology is not None and topology not in hand.library:
            raise TopologyNotInLibraryError(topology, hand.topology_ids, f"hand {hand.id}'s library (row {row})")
    for ref in table.objects:  # an unknown id is the caller's typo, not an object to skip
        if ref.object_id is not None:
            try:
                get_object(ref.object_id, build=False)
            except AssetNotFoundError:  # registered, not built yet: built when scored
                pass


def plan_units(table, *, protocol: str, label: str, chunk: int = DEFAULT_CHUNK,
               done: frozenset[str] = frozenset(), cache_dir: str | None = None) -> list[ScoreUnit]:
    """The units still to score: per object (table order), its rows not in ``done``, in
    chunks of at most ``chunk``."""
    units = []
    for index, ref in enumerate(table.objects):
        name = object_label(ref)
        rows = [int(r) for r in table.rows_of_object(index)]
        keys = {r: episode_key(label, table.hand, name, table.topologies[r], r) for r in rows}
        rows = [r for r in rows if keys[r] not in done]
        for start in range(0, len(rows), chunk):
            part = np.asarray(rows[start:start + chunk], np.int64)

            def pick(array, part=part):
                return None if array is None else np.asarray(array[part])

            units.append(ScoreUnit(
                hand=table.hand, protocol=protocol, label=label, ref=ref, object_label=name,
                rows=tuple(int(r) for r in part), keys=tuple(keys[int(r)] for r in part),
                rotation=pick(table.rotation), translation_m=pick(table.translation_m),
                joints_rad=pick(table.joint_angles_rad), pregrasp_rad=pick(table.pregrasp_joints_rad),
                squeeze_rad=pick(table.squeeze_joints_rad),
                topologies=tuple(table.topologies[int(r)] for r in part),
                notes=tuple(dict(table.notes[int(r)]) for r in part), cache_dir=cache_dir,
            ))
    return units


# ------------------------------------------------------------------------- worker side

# per process: (hand, protocol, object label, cache) -> (env, frame offset), or the error that
# stopped the object. Units come object by object, so the last few objects are kept (a file
# of thousands of objects must not hold thousands of MuJoCo scenes).
_ENVS: dict[tuple, Any] = {}
ENVS_KEPT = 2  # ours: the current object and the one before (a worker between two objects)


def _env(unit: ScoreUnit):
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
    from cotograsp_gym.grasp_files.objects import frame_offset_m, resolve_object

    key = (unit.hand, unit.protocol, unit.object_label, unit.cache_dir)
    if key not in _ENVS:
        while len(_ENVS) >= ENVS_KEPT:
            _ENVS.pop(next(iter(_ENVS)))
        try:
            spec = resolve_object(unit.ref, cache_dir=unit.cache_dir)
            env = CoToGraspEnv(hand=unit.hand, objects=[spec], protocol=unit.protocol)
            env.reset(seed=0, options={"object": spec.id})
            _ENVS[key] = (env, frame_offset_m(unit.ref, spec))
        except Exception as error:  # kept: the object's other units fail the same, without a rebuild
            _ENVS[key] = error
    if isinstance(_ENVS[key], Exception):
        raise _ENVS[key]
    return _ENVS[key]


def _base_record(unit: ScoreUnit, i: int) -> dict[str, Any]:
    from cotograsp_gym.hands.spec import load_hand
    from cotograsp_gym.records import EpisodeRecord
    from cotograsp_gym.sim.protocols import get_protocol
    from cotograsp_gym.taxonomy import get_topology

    topology = unit.topologies[i]
    return EpisodeRecord(
        episode_key=unit.keys[i], planner=unit.label, conditioned=topology is not None,
        hand=unit.hand, n_templates=len(load_hand(unit.hand).library), object=unit.object_label,
        requested_topology=topology, group=get_topology(topology).group if topology else None,
        attempt=unit.rows[i], seed=None, protocol=unit.protocol,
        squeeze_rule=get_protocol(unit.protocol).squeeze.rule,
    ).to_json_dict()


def _fail(record: dict[str, Any], status: str, error: Exception) -> None:
    record["status"] = status
    record["error"] = f"{type(error).__name__}: {error}"
    record["traceback"] = traceback.format_exc(limit=4)


def score_unit(unit: ScoreUnit) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    """Score one unit -> per grasp (its episode record, its notes line), in row order.
    Never raises: an error becomes the status of the records it touches."""
    from cotograsp_gym.grasp import Grasp
    from cotograsp_gym.records import finite_or_none, score_fields

    records = [_base_record(unit, i) for i in range(len(unit.rows))]
    notes = [{"episode_key": k, "row": r, "notes": n} for k, r, n in zip(unit.keys, unit.rows, unit.notes)]
    try:
        env, offset_m = _env(unit)
    except Exception as error:  # recorded, the run goes on
        for record in records:
            _fail(record, "object_error", error)
        return list(zip(records, notes))
    convexity = finite_or_none(getattr(env.unwrapped.current_object, "convexity", 1.0))
    todo, grasps = [], []
    for i, record in enumerate(records):
        record["object_convexity"] = convexity
        try:
            grasp = Grasp(
                unit.rotation[i], unit.translation_m[i] - offset_m, unit.joints_rad[i],
                None if unit.pregrasp_rad is None else unit.pregrasp_rad[i],
                None if unit.squeeze_rad is None else unit.squeeze_rad[i],
            )
        except ValueError as error:
            _fail(record, "grasp_error", error)
            continue
        record["grasp"] = grasp.to_record()
        todo.append(i)
        grasps.append(grasp)
    # score_grasps needs a library topology per grasp; an unrequested grasp's labels, zones and
    # verdict do not depend on it, and score_fields drops the match fields for it.
    first = env.unwrapped.hand.topology_ids[0]
    try:
        start = time.perf_counter()
        infos = env.unwrapped.score_grasps(grasps, [unit.topologies[i] or first for i in todo]) if grasps else []
        sim_s = (time.perf_counter() - start) / max(1, len(grasps))
    except Exception as error:  # recorded, the run goes on
        for i in todo:
            _fail(records[i], "sim_error", error)
        return list(zip(records, notes))
    for i, info in zip(todo, infos):
        records[i]["sim_time_s"] = sim_s
        records[i].update(score_fields(info, unit.topologies[i]))
        notes[i]["joints_clipped"] = list(info["joints_clipped"])
    return list(zip(records, notes))


def execute(units: Sequence[ScoreUnit], workers: int) -> Iterator[list[tuple[dict, dict]]]:
    """Each unit's results as units finish (any order with workers > 1: spawned processes,
    as the harness's ``execute``)."""
    if workers <= 1 or len(units) <= 1:
        for unit in units:
            yield score_unit(unit)
        return
    import multiprocessing

    context = multiprocessing.get_context("spawn")  # no forked MuJoCo state
    with context.Pool(min(workers, len(units))) as pool:
        yield from pool.imap_unordered(score_unit, units, chunksize=1)


# ------------------------------------------------------------------------- in memory


def score_table(table, *, protocol: str = "paper", workers: int = 1, label: str = "grasps",
                chunk: int = DEFAULT_CHUNK, progress: bool = False, cache_dir: str | None = None,
                done: frozenset[str] = frozenset()) -> Iterator[list[tuple[dict, dict]]]:
    """Score every row of ``table`` not in ``done`` -> per unit, [(record, notes line)]."""
    from tqdm import tqdm

    from cotograsp_gym.sim.protocols import get_protocol

    get_protocol(protocol)  # an unknown name fails here, naming the valid ones
    check_table(table)
    units = plan_units(table, protocol=protocol, label=label, chunk=chunk, done=done, cache_dir=cache_dir)
    with tqdm(total=sum(len(u.rows) for u in units), unit="grasp", disable=not progress) as bar:
        for results in execute(units, workers):
            yield results
            bar.update(len(results))


def _as_table(grasps, hand: str | None, objects, topologies):
    """A :class:`GraspTable` of ``score``'s ``grasps`` argument (a table, a path, or Grasps)."""
    import os

    from cotograsp_gym.grasp import Grasp
    from cotograsp_gym.grasp_files.formats import read_grasps
    from cotograsp_gym.grasp_files.table import GraspTable, ObjectRef
    from cotograsp_gym.validation import InvalidArgumentError

    if isinstance(grasps, (GraspTable, str, os.PathLike)):
        if objects is not None or topologies is not None:
            raise InvalidArgumentError("objects= and topologies= go with a list of Grasp; a table or a "
                                       "file names its own objects and topologies")
        table = grasps if isinstance(grasps, GraspTable) else read_grasps(grasps)
    else:
        grasps = list(grasps)
        if not grasps or not all(isinstance(g, Grasp) for g in grasps):
            raise InvalidArgumentError(
                "grasps must be a GraspTable, a grasp file path or a non-empty list of "
                f"cotograsp_gym.Grasp, got {type(grasps).__name__}")
        if hand is None:
            raise InvalidArgumentError("a list of Grasp needs hand= (e.g. 'shadow')")
        if objects is None:
            raise InvalidArgumentError("a list of Grasp needs objects=: one object id, or one per grasp")
        ids = [objects] * len(grasps) if isinstance(objects, str) else list(objects)
        if len(ids) != len(grasps) or not all(isinstance(i, str) for i in ids):
            raise InvalidArgumentError(
                f"objects must be one object id or {len(grasps)} of them (one per grasp), got {objects!r}")
        requested = [None] * len(grasps) if topologies is None else (
            [topologies] * len(grasps) if isinstance(topologies, str) else list(topologies))
        if len(requested) != len(grasps):
            raise InvalidArgumentError(
                f"topologies must be None, one topology id or {len(grasps)} of them, got {topologies!r}")
        unique = list(dict.fromkeys(ids))
        lengths = {g.n_joints for g in grasps}
        if len(lengths) != 1:
            raise InvalidArgumentError(f"the grasps have different joint counts {sorted(lengths)}")

        def stacked(name):
            values = [getattr(g, name) for g in grasps]
            if all(v is None for v in values):
                return None
            if any(v is None for v in values):
                raise InvalidArgumentError(f"only some grasps have {name}: give it for all or none")
            return np.stack(values)

        table = GraspTable(
            hand=hand, objects=tuple(ObjectRef(object_id=i) for i in unique),
            object_index=np.asarray([unique.index(i) for i in ids], np.int64), topologies=tuple(requested),
            rotation=np.stack([g.rotation for g in grasps]),
            translation_m=np.stack([g.translation_m for g in grasps]),
            joint_angles_rad=np.stack([g.joint_angles_rad for g in grasps]),
            pregrasp_joints_rad=stacked("pregrasp_joints_rad"), squeeze_joints_rad=stacked("squeeze_joints_rad"),
            source="list of Grasp",
        )
    check_table(table, hand)
    return table


def score(grasps, hand: str | None = None, protocol: str = "paper", objects=None, workers: int = 1,
          *, topologies=None, progress: bool = False, cache_dir: str | None = None):
    """Score grasps -> a pandas DataFrame of per-grasp results, one row per grasp in order.

    Args:
        grasps: a :class:`~cotograsp_gym.grasp_files.GraspTable`, a grasp file path (any
            format :func:`~cotograsp_gym.grasp_files.formats.read_grasps` detects without a
            pickle), or a list of :class:`~cotograsp_gym.grasp.Grasp`.
        hand: the hand id (needed for a list of Grasp; checked against a table's or file's).
        protocol: the shake-test protocol ("paper", "reference", "bench", "dexgraspnet").
        objects: for a list of Grasp: one object id, or one per grasp.
        workers: processes (1: this one).
        topologies: for a list of Grasp: None, one requested topology id, or one per grasp.

    Returns:
        A DataFrame with ``row`` (the grasp's index), ``notes`` and ``joints_clipped`` and
        every field of the episode record (``is_success``, ``topology_label``,
        ``topology_match``, ``tversky``, ``failure_reason``, ``displacement_m``, ...).
    """
    from cotograsp_gym.extras import import_optional

    pd = import_optional("pandas", "cotograsp_gym.score")
    table = _as_table(grasps, hand, objects, topologies)
    rows = []
    for results in score_table(table, protocol=protocol, workers=workers, progress=progress,
                               cache_dir=cache_dir):
        for record, note in results:
            rows.append({"row": note["row"], **record, "notes": note["notes"],
                         "joints_clipped": note.get("joints_clipped")})
    rows.sort(key=lambda r: r["row"])
    return pd.DataFrame(rows).set_index("row", drop=False)
