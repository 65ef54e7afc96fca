"""Train-test feature alignment diagnostic (paper supplementary C, "Train-Test Domain Shift
and Feature Alignment"): how alike the network's features of the hand domain (training
input: the handprint) and of the object domain (inference input: the object surface as a
negative mould) are at active topological contact points, at three stages:

- ``dgcnn``: raw per-point DGCNN features F_P (N_P, feature_dim);
- ``workspace``: canonical-workspace features F_W after the kNN projection onto W
  (N_W, feature_dim);
- ``phi``: the transformer output Phi with the topology embedding (N_W, token_dim).

    python -m cotograsp_gym.planners.cotograsp.feature_alignment --hand shadow --out /tmp/fa_shadow.json

Protocol (ours; the paper gives only the table, not the procedure):

1. **Cases.** For every (object, topology) of ``--objects`` x ``--topologies``, in that
   order, case ``i`` resets ``CoToGrasp-v1`` (the benchmark's observation: 2048 object
   points with outward normals, object frame) with seed ``seed + i`` and asks the
   ``cotograsp`` planner (all checks on, loading the same checkpoint) for one grasp with
   the same seed. The **planned** grasp (after joint optimisation, before any simulation) is used.
2. **Hand domain** (what the network saw in training, ``training_data.prepare``): the 2048-point
   learning handprint posed at the grasp's joints (palm frame, outward normals); the
   network input is its first N_P points (the FPS order, as in training); the W labels are
   ``project_labels(posed 2048-point handprint, zones=T)`` (the training targets of T).
3. **Object domain** (what the planner feeds the network, ``planner.plan``): the observed
   object points moved into the grasp's palm frame with their normals flipped inward, N_P
   of them drawn without replacement by ``np.random.default_rng(seed + i)``.
4. **Matched pairs.** ``dgcnn``: every hand input point whose zone belongs to the requested
   template T and that lies within ``contact_distance_m`` (5 mm, the env's contact
   distance) of the observed object cloud (all 2048 points), paired with its nearest
   object *input* point. The two N_P = 256 samplings are independent, so even touching
   points are several mm from the nearest point of the other sampling (measured mean pair
   distance 6.4 mm Allegro / 6.8 mm Shadow on the default cases, reported as
   ``mean_pair_distance_m``); hence contact is judged against the denser cloud.
   ``workspace`` and ``phi``: every W point that carries a label of T in the hand-domain
   projected labels, the same W index in both domains. A case without any ``dgcnn`` pair
   (the planned hand does not touch the object with T's zones) is **left out of all three
   stages** (counted in ``skipped``), so every stage is measured on the same cases.
5. **Random pairs.** Per case and stage, the same hand-side points as the matched pairs,
   each paired with the object-side partner of another matched pair of the same case: the
   partners shifted along one random cycle (a derangement; seeded by ``seed``). So both
   ends of a random pair are active contact points, but not corresponding ones (two hand
   points sharing one nearest object point may still meet their own partner; rare). A
   case with a single pair instead gets a uniformly drawn non-matching partner. A second
   baseline, ``random_any``, pairs each hand-side point with a uniformly drawn object-side
   point of the whole domain (N_P input points or N_W points) other than its partner.
6. **Control** (W stages, ours): the matched pairs' hand features against the object
   features at the same W index of *another* case (:func:`other_case_control`): what the
   W location alone (its positional encoding, the shared topology embedding) gives.
7. **Score.** Cosine similarity per pair; the stage mean is over all pairs of all kept
   cases (pair-weighted). Per-case means are in ``cases`` of the JSON.

Everything is deterministic for a given ``seed`` (planner, observation, subsets and the
random pairs), up to torch's CPU kernels.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from cotograsp_gym.grasp import Grasp
from cotograsp_gym.hands import HandSpec, load_hand
from cotograsp_gym.hands.handprint import load_handprint
from cotograsp_gym.hands.kinematics import hand_kinematics
from cotograsp_gym.sim.contacts import CONTACT_DISTANCE_M
from cotograsp_gym.planners.cotograsp.model import checkpoint_path, train_command
from cotograsp_gym.planners.pipeline.aligned import knn_project, project_labels
from cotograsp_gym.planners.pipeline.checkpoint import load_checkpoint
from cotograsp_gym.planners.pipeline.nets import ContactMapCVAE

STAGES = ("dgcnn", "workspace", "phi")
STAGE_TITLES = {"dgcnn": "Raw DGCNN (F_P)", "workspace": "Workspace (F_W)", "phi": "+ Attn. (Phi)"}
# paper supp. C, Table "Feature Alignment (Cosine Similarity)"
PAPER_MATCHED = {"dgcnn": 0.35, "workspace": 0.61, "phi": 0.66}
PAPER_RANDOM = {"dgcnn": 0.23, "workspace": 0.33, "phi": 0.27}
# benchmarks/run.py QUICK (repeated: nothing imports benchmarks): four default objects
# spanning convexity and six topologies covering the three functional groups
DEFAULT_OBJECTS = ("default/cube_01", "default/can_01", "default/mug_01", "default/hammer_01")
DEFAULT_TOPOLOGIES = ("m3", "m4", "m9", "m12", "m18", "m21")
DEFAULT_MAX_ROUNDS = 20  # paper: at most 20 resampling rounds (planner.MAX_ROUNDS)
COSINE_EPS = 1e-8  # ours: norm floor of the cosine similarity (a zero vector scores 0)


class NoContactPairsError(ValueError):
    """No matched pair at some stage: nothing to measure."""


# --------------------------------------------------------------------------- helpers


def cosine_similarity(a: NDArray, b: NDArray, eps: float = COSINE_EPS) -> NDArray[np.float64]:
    """Row-wise cosine similarity: (K, F), (K, F) -> (K,) in [-1, 1]; a zero row gives 0."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 2:
        raise ValueError(f"cosine_similarity needs two (K, F) arrays of one shape; got {a.shape} and {b.shape}")
    norm = np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), eps)
    return np.einsum("kf,kf->k", a, b) / norm


def random_partners(partners: NDArray[np.int64], n_domain: int, rng: np.random.Generator) -> NDArray[np.int64]:
    """Non-corresponding partners (K,) for K matched pairs with object-side ``partners`` (K,).

    K >= 2: the partners shifted along one random cycle (pair ``order[i]`` takes the partner
    of pair ``order[i + 1]``), a derangement of the pairs. K == 1: a uniform index in
    ``[0, n_domain)`` other than the partner.
    """
    partners = np.asarray(partners, dtype=np.int64)
    k = len(partners)
    if k == 0:
        return partners.copy()
    if k == 1:
        return uniform_partners(partners, n_domain, rng)
    order = rng.permutation(k)
    out = np.empty_like(partners)
    out[order] = partners[np.roll(order, -1)]
    return out


def uniform_partners(partners: NDArray[np.int64], n_domain: int, rng: np.random.Generator) -> NDArray[np.int64]:
    """(K,) uniform indices in ``[0, n_domain)``, each different from its ``partners`` entry."""
    partners = np.asarray(partners, dtype=np.int64)
    if n_domain < 2:
        raise ValueError(f"a random partner needs at least 2 points in the domain; got {n_domain}")
    draw = rng.integers(0, n_domain - 1, size=len(partners))
    return draw + (draw >= partners)  # skip the matched partner


# --------------------------------------------------------------------------- cases


@dataclass(frozen=True, eq=False)
class AlignmentCase:
    """Both domains' network inputs for one (hand configuration, palm pose, object, topology).

    Attributes:
        object_id, topology_id: what the case is.
        topology_index: per-hand template index fed to the topology embedding.
        template_zones: zones of the template T.
        hand_surface: (N_P, 6) handprint input points (palm frame, m) + outward unit normals.
        hand_zones: (N_P,) zone of each hand input point (0 = none).
        object_surface: (N_P', 6) object input points (palm frame, m) + inward unit normals.
        w_labels: (N_W,) hand-domain projected labels of T over W (0 = no contact).
        object_cloud_m: (M, 3) every observed object point (palm frame, m): the surface the
            contact distance is measured to.
    """

    object_id: str
    topology_id: str
    topology_index: int
    template_zones: tuple[int, ...]
    hand_surface: NDArray[np.float32]
    hand_zones: NDArray[np.int64]
    object_surface: NDArray[np.float32]
    w_labels: NDArray[np.int64]
    object_cloud_m: NDArray[np.float32]


def build_case(
    hand: str | HandSpec,
    model: ContactMapCVAE,
    grasp: Grasp,
    points: NDArray,
    normals: NDArray,
    topology_id: str,
    rng: np.random.Generator,
    object_id: str = "",
) -> AlignmentCase:
    """One case from a grasp and the observed object (see the module docstring, steps 2-3).

    Args:
        hand: hand id or spec.
        model: supplies N_P and W.
        grasp: palm pose in the object frame + joint angles.
        points, normals: (M, 3) observed object points (object frame, m) and outward normals.
        topology_id: the requested template.
        rng: draws the N_P object input points.
    """
    spec = hand if isinstance(hand, HandSpec) else load_hand(hand)
    n_input = model.config.n_input_points
    rotation, translation = np.asarray(grasp.rotation), np.asarray(grasp.translation_m)
    points, normals = np.asarray(points, dtype=np.float64), np.asarray(normals, dtype=np.float64)
    normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    local = (points - translation) @ rotation  # R^T (p - t): palm frame, as PoseBatch.object_in_palm
    local_normals = normals @ rotation
    subset = rng.choice(len(points), size=min(n_input, len(points)), replace=False)
    object_surface = np.concatenate([local[subset], -local_normals[subset]], axis=-1)

    handprint = load_handprint(spec, "learning")
    q = torch.tensor(np.asarray(grasp.joint_angles_rad, dtype=np.float64)[None], dtype=torch.float32)
    with torch.no_grad():
        hand_points, hand_normals = hand_kinematics(spec.id).pose_handprint(q, handprint)  # (1, 2048, 3) each
    template = tuple(int(z) for z in spec.template_zones(topology_id))
    zones = torch.as_tensor(handprint.zone)
    w_labels = project_labels(hand_points, hand_normals, zones, model.workspace, zones=template)[0]
    hand_surface = torch.cat([hand_points[0, :n_input], hand_normals[0, :n_input]], dim=-1)
    return AlignmentCase(
        object_id=object_id,
        topology_id=topology_id,
        topology_index=int(spec.topology_ids.index(topology_id)),
        template_zones=template,
        hand_surface=hand_surface.numpy().astype(np.float32),
        hand_zones=np.asarray(handprint.zone[:n_input], dtype=np.int64),
        object_surface=object_surface.astype(np.float32),
        w_labels=w_labels.numpy().astype(np.int64),
        object_cloud_m=local.astype(np.float32),
    )


def planned_cases(
    model: ContactMapCVAE,
    hand: str,
    objects: Sequence[str] = DEFAULT_OBJECTS,
    topologies: Sequence[str] = DEFAULT_TOPOLOGIES,
    seed: int = 0,
    max_rounds: int = DEFAULT_MAX_ROUNDS,
    log=None,
    checkpoint: str | Path | None = None,
) -> list[AlignmentCase]:
    """Cases from the ``cotograsp`` planner's planned grasps (module docstring, step 1).

    ``checkpoint`` (the file ``model`` was loaded from) lets the planner load it itself, with
    its metadata (e.g. a decoding rule stored there); None hands the planner ``model``.
    """
    from cotograsp_gym.envs.cotograsp_env import CoToGraspEnv
    from cotograsp_gym.planners.cotograsp.planner import CoToGraspPlanner

    spec = load_hand(hand)
    topologies = list(topologies)
    missing = [t for t in topologies if t not in spec.topology_ids]
    if missing:
        raise ValueError(f"hand {hand} has no template {missing}; valid: {', '.join(spec.topology_ids)}")
    env = CoToGraspEnv(hand=hand, objects=list(objects))
    if checkpoint is not None:
        planner = CoToGraspPlanner(hand, checkpoint=checkpoint, max_rounds=max_rounds)
    else:
        planner = CoToGraspPlanner(hand, model=model, max_rounds=max_rounds)
    cases = []
    for i, (object_id, topology_id) in enumerate(itertools.product(objects, topologies)):
        case_seed = seed + i
        start = time.perf_counter()
        obs, _ = env.reset(seed=case_seed, options={"object": object_id, "topology": topology_id})
        grasps = planner.plan(obs, n=1, seed=case_seed).grasps
        if not grasps:
            raise RuntimeError(f"cotograsp returned no grasp for {object_id} / {topology_id}")
        cases.append(build_case(spec, model, grasps[0], obs["points"], obs["normals"], topology_id,
                                np.random.default_rng(case_seed), object_id))
        if log is not None:
            log(f"case {i}: {object_id} {topology_id} planned in {time.perf_counter() - start:.1f} s")
    return cases


# --------------------------------------------------------------------------- measurement


@torch.no_grad()
def stage_features(model: ContactMapCVAE, case: AlignmentCase) -> dict[str, tuple[NDArray, NDArray]]:
    """Per stage (hand features, object features): dgcnn (N_P, F), workspace (N_W, F), phi (N_W, d)."""
    cfg = model.config
    hand = torch.as_tensor(case.hand_surface, dtype=torch.float32)[None]
    obj = torch.as_tensor(case.object_surface, dtype=torch.float32)[None]
    out = {}
    feats = {}
    for name, x in (("hand", hand), ("object", obj)):  # one sample each: point sets may differ in size
        fp = model.encoder(x)
        fw = knn_project(x[..., :3], x[..., 3:], fp, model.workspace, cfg.knn_k, scale_m=cfg.knn_scale_m)
        if model.topology is not None:
            emb = model.topology(torch.tensor([case.topology_index]).clamp(0, cfg.n_topologies - 1))
            tokens = torch.cat([fw, emb[:, None].expand(-1, fw.shape[1], -1)], dim=-1)
        else:
            tokens = fw
        feats[name] = (fp[0].numpy(), fw[0].numpy(), model.transformer(tokens)[0].numpy())
    for s, stage in enumerate(STAGES):
        out[stage] = (feats["hand"][s], feats["object"][s])
    return out


def matched_pairs(case: AlignmentCase, contact_distance_m: float = CONTACT_DISTANCE_M) -> dict[str, tuple[NDArray, NDArray]]:
    """Per stage (hand-side indices (K,), object-side indices (K,)) of the matched pairs.

    dgcnn: hand input points of T's zones within ``contact_distance_m`` of the observed
    object cloud, each with its nearest object *input* point.
    """
    surface_distance_m, _ = cKDTree(case.object_cloud_m).query(case.hand_surface[:, :3])
    _, nearest = cKDTree(case.object_surface[:, :3]).query(case.hand_surface[:, :3])
    active = (surface_distance_m <= contact_distance_m) & np.isin(case.hand_zones, case.template_zones)
    hand_index = np.flatnonzero(active)
    w_index = np.flatnonzero(case.w_labels > 0)
    return {
        "dgcnn": (hand_index, nearest[hand_index].astype(np.int64)),
        "workspace": (w_index, w_index.copy()),
        "phi": (w_index, w_index.copy()),
    }


@dataclass
class AlignmentResult:
    """Mean cosine similarities per stage and the counts behind them.

    Attributes:
        stages: stage -> {"matched", "random", "random_any": mean cosine similarity,
            "pairs": pair count, "cases": cases contributing}; ``dgcnn`` also has
            "mean_pair_distance_m" (hand input point to its object input partner); the W
            stages also "other_case" (:func:`other_case_control`).
        n_cases: cases given; ``skipped``: those left out (no dgcnn pair).
        cases: per-case records (ids, pair counts and means per stage).
        settings: contact distance, seed, and whatever the caller adds.
    """

    stages: dict[str, dict[str, float]]
    n_cases: int
    skipped: int
    cases: list[dict[str, Any]] = field(default_factory=list)
    settings: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"stages": self.stages, "n_cases": self.n_cases, "skipped": self.skipped,
                "cases": self.cases, "settings": self.settings,
                "paper": {"matched": PAPER_MATCHED, "random": PAPER_RANDOM}}

    def markdown(self) -> str:
        """The paper's table (ours and the paper's rows) as markdown."""
        head = "| | " + " | ".join(STAGE_TITLES[s] for s in STAGES) + " |"
        rows = [head, "| --- |" + " --- |" * len(STAGES)]

        def row(title, values):
            rows.append(f"| {title} | " + " | ".join(values) + " |")

        row("Matched pairs", [f"{self.stages[s]['matched']:.2f}" for s in STAGES])
        row("Random pairs (other contact point)", [f"{self.stages[s]['random']:.2f}" for s in STAGES])
        row("Random pairs (any point)", [f"{self.stages[s]['random_any']:.2f}" for s in STAGES])
        row("Same W index, other case (control)", [
            "-" if "other_case" not in self.stages[s] else f"{self.stages[s]['other_case']:.2f}" for s in STAGES
        ])
        row("pairs (cases)", [f"{self.stages[s]['pairs']:,} ({self.stages[s]['cases']})" for s in STAGES])
        row("paper: matched", [f"{PAPER_MATCHED[s]:.2f}" for s in STAGES])
        row("paper: random", [f"{PAPER_RANDOM[s]:.2f}" for s in STAGES])
        return "\n".join(rows)


def feature_alignment(
    model: ContactMapCVAE,
    cases: Sequence[AlignmentCase],
    contact_distance_m: float = CONTACT_DISTANCE_M,
    seed: int = 0,
) -> AlignmentResult:
    """The feature-alignment table of ``model`` over ``cases`` (module docstring, steps 4-6).

    Raises:
        NoContactPairsError: no case has a matched pair at some stage.
    """
    model = model.eval()
    rng = np.random.default_rng(seed)
    sims = {s: {"matched": [], "random": [], "random_any": []} for s in STAGES}
    counts = dict.fromkeys(STAGES, 0)
    per_case, skipped, pair_distances_m, kept = [], 0, [], []
    for case in cases:
        pairs = matched_pairs(case, contact_distance_m)
        record = {"object": case.object_id, "topology": case.topology_id,
                  "pairs": {s: len(pairs[s][0]) for s in STAGES}}
        if len(pairs["dgcnn"][0]) == 0:
            skipped += 1
            record["skipped"] = True
            per_case.append(record)
            continue
        features = stage_features(model, case)
        kept.append((case, pairs, features))
        record["matched"] = {}
        for stage in STAGES:
            hand_index, object_index = pairs[stage]
            if len(hand_index) == 0:
                continue
            hand_f, object_f = features[stage]
            counts[stage] += 1
            matched = cosine_similarity(hand_f[hand_index], object_f[object_index])
            random = cosine_similarity(hand_f[hand_index], object_f[random_partners(object_index, len(object_f), rng)])
            random_any = cosine_similarity(hand_f[hand_index], object_f[uniform_partners(object_index, len(object_f), rng)])
            sims[stage]["matched"].append(matched)
            sims[stage]["random"].append(random)
            sims[stage]["random_any"].append(random_any)
            record["matched"][stage] = float(matched.mean())
            if stage == "dgcnn":
                gap_m = np.linalg.norm(case.hand_surface[hand_index, :3] - case.object_surface[object_index, :3], axis=1)
                pair_distances_m.append(gap_m)
        per_case.append(record)
    empty = [s for s in STAGES if not sims[s]["matched"]]
    if empty:
        raise NoContactPairsError(
            f"no matched pairs at stage(s) {', '.join(empty)} over {len(cases)} case(s) ({skipped} without any "
            f"hand input point of the template's zones within {contact_distance_m * 1000:.1f} mm of the object cloud); "
            "use grasps that touch the object with the requested template's zones, or a larger contact distance"
        )
    stages = {}
    for stage in STAGES:
        merged = {k: np.concatenate(v) for k, v in sims[stage].items()}
        stages[stage] = {k: float(v.mean()) for k, v in merged.items()}
        stages[stage]["pairs"] = len(merged["matched"])
        stages[stage]["cases"] = counts[stage]
    stages["dgcnn"]["mean_pair_distance_m"] = float(np.concatenate(pair_distances_m).mean())
    for stage, value in other_case_control(kept).items():
        stages[stage]["other_case"] = value
    return AlignmentResult(stages, len(cases), skipped, per_case,
                           {"contact_distance_m": float(contact_distance_m), "seed": int(seed)})


def other_case_control(kept: Sequence[tuple[AlignmentCase, dict, dict]]) -> dict[str, float]:
    """Control of the W stages: the matched pairs' hand features against the object features
    at the **same W index of another case** (the next kept case in order with the same
    topology, else the next kept case). Phi of one W index shares the positional encoding
    and (same topology) the embedding whatever the input, so this is the similarity the
    location alone gives. NaN with fewer than two kept cases.

    Args:
        kept: (case, matched pairs, stage features) of each case measured.
    """
    out = {}
    for stage in ("workspace", "phi"):
        values = []
        for k, (case, pairs, features) in enumerate(kept):
            others = [kept[(k + j) % len(kept)] for j in range(1, len(kept))]
            same = [o for o in others if o[0].topology_id == case.topology_id]
            if not others:
                continue
            other = (same or others)[0]
            index = pairs[stage][0]
            if len(index):
                values.append(cosine_similarity(features[stage][0][index], other[2][stage][1][index]))
        out[stage] = float(np.concatenate(values).mean()) if values else float("nan")
    return out


# --------------------------------------------------------------------------- CLI


def _list(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hand", default="shadow")
    parser.add_argument("--checkpoint", type=Path, default=None, help="checkpoint without suffix (default the shipped one)")
    parser.add_argument("--objects", default=",".join(DEFAULT_OBJECTS), help="comma list (default: the benchmark's --quick objects)")
    parser.add_argument("--topologies", default=",".join(DEFAULT_TOPOLOGIES), help="comma list (default: the benchmark's --quick topologies)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--contact-distance-m", type=float, default=CONTACT_DISTANCE_M, help="dgcnn pair distance (default: the env's 5 mm)")
    parser.add_argument("--max-rounds", type=int, default=DEFAULT_MAX_ROUNDS, help="planner resampling rounds (paper 20)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--out", type=Path, default=None, help="write the result as JSON here")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    started = time.perf_counter()
    log = None if args.quiet else (lambda text: print(text, file=sys.stderr, flush=True))
    path = args.checkpoint or checkpoint_path(args.hand)
    model, metadata = load_checkpoint(path, train_command(args.hand))
    cases = planned_cases(model, args.hand, _list(args.objects), _list(args.topologies), args.seed, args.max_rounds, log, path)
    try:
        result = feature_alignment(model, cases, args.contact_distance_m, args.seed)
    except NoContactPairsError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    result.settings.update({
        "hand": args.hand, "checkpoint": str(path), "checkpoint_command": metadata.get("command"),
        "objects": _list(args.objects), "topologies": _list(args.topologies), "max_rounds": args.max_rounds,
        "threads": args.threads, "seconds": round(time.perf_counter() - started, 1),
        "command": "python -m cotograsp_gym.planners.cotograsp.feature_alignment " + " ".join(sys.argv[1:] if argv is None else argv),
    })
    print(result.markdown())
    print(f"\n{result.n_cases} cases, {result.skipped} left out (no template-zone contact), "
          f"{result.settings['seconds']:.0f} s")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result.to_dict(), indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
