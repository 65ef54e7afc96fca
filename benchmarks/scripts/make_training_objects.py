"""Write ``objects/training.toml``: the object set learned planners are trained on.

Every object of the ``default`` evaluation set gets one training sibling: the same generator
kind, every length scaled by its own factor drawn from [0.72, 0.88] or [1.14, 1.35] (never
within 12 % of the evaluation object), boxes and ellipsoids also stretched per axis, angles
moved by up to +-20 %, and new seeds for the seeded random shapes (pebble, potato). Wall,
floor and base thicknesses are kept at least 4 mm, as the default set's header asks, so the
2 mm signed-distance grid still resolves them. No learned planner is thus trained on an
evaluation object, but the training objects cover the same household families.

    python benchmarks/scripts/make_training_objects.py          # rewrites objects/training.toml
    python benchmarks/scripts/make_training_objects.py --check  # exit 1 if the file is stale

The draw is seeded (``SEED``), so the file is reproducible; ``tests/test_training_objects.py``
checks that it is disjoint from ``default`` and ``pybullet``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from cotograsp_gym._toml import load_toml

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_FILE = ROOT / "objects" / "default.toml"
TRAINING_FILE = ROOT / "objects" / "training.toml"
SEED = 20261224  # ours: the seed of the draw (the date the set was made)
SCALE_RANGES = ((0.72, 0.88), (1.14, 1.35))  # ours: at least 12 % away from the original
AXIS_STRETCH = 0.12  # ours: per-axis stretch of boxes / ellipsoids, +- this fraction
ANGLE_JITTER = 0.2  # ours: angles move by up to +- 20 %
MIN_WALL_M = 0.004  # objects/default.toml header: walls >= 4 mm for the 2 mm SDF grid
# parameters that are thicknesses: scaled, but never below MIN_WALL_M (nor above what they were
# times the scale, so a wall never outgrows its object)
THICKNESS_KEYS = {"wall_m", "base_m", "floor_m", "thickness_m"}
KEEP_KEYS = {"rim_m", "tip_m"}  # ours: small bevels, kept as they are


def _scaled(key: str, value: Any, scale: float, axes: np.ndarray, rng: np.random.Generator) -> Any:
    """One parameter of a training sibling (lengths end in ``_m``; angles in ``_deg``)."""
    if key in KEEP_KEYS:
        return value
    if key.endswith("_deg"):
        return round(float(value) * float(rng.uniform(1 - ANGLE_JITTER, 1 + ANGLE_JITTER)), 1)
    if key == "boxes":  # [sx, sy, sz, cx, cy, cz] per box: one uniform scale keeps them joined
        return [[round(float(v) * scale, 4) for v in box] for box in value]
    if key in ("size_m", "radii_m", "head_size_m", "grip_size_m") and isinstance(value, list):
        return [round(float(v) * scale * float(a), 4) for v, a in zip(value, axes)]
    if key.endswith("_m"):
        scaled = float(value) * scale
        if key in THICKNESS_KEYS:
            scaled = max(scaled, MIN_WALL_M)
        return round(scaled, 4)
    return value  # counts (sectors, sides, lumps), flags, handle styles, scale_xy


def training_entries() -> list[dict[str, Any]]:
    """The training objects, one per default object, in the default set's order."""
    rng = np.random.default_rng(SEED)
    out = []
    for entry in load_toml(DEFAULT_FILE)["object"]:
        low, high = SCALE_RANGES[int(rng.integers(2))]
        scale = float(rng.uniform(low, high))
        axes = rng.uniform(1 - AXIS_STRETCH, 1 + AXIS_STRETCH, size=3)
        params = {k: _scaled(k, v, scale, axes, rng) for k, v in entry["params"].items()}
        base, number = entry["name"].rsplit("_", 1)
        name = f"{base}_t{number}"  # default/can_02 -> training/can_t02
        item = {
            "name": name,
            "kind": entry["kind"],
            "description": f"training sibling of default/{entry['name']} (x{scale:.2f})",
            "params": params,
        }
        if "seed" in entry:
            item["seed"] = int(entry["seed"]) + 1000 + int(rng.integers(1000))
        out.append(item)
    return out


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def render(entries: list[dict[str, Any]]) -> str:
    lines = [
        "# The `training` object set: what learned planners are trained on, never evaluated on.",
        "# Written by benchmarks/scripts/make_training_objects.py (seeded; do not edit by hand):",
        "# one sibling per `default` object, same generator kind, every length scaled by 0.72-0.88",
        "# or 1.14-1.35, boxes and ellipsoids stretched per axis, angles moved, new seeds for the",
        "# random shapes. Walls stay >= 4 mm. Lengths in metres.",
        "",
        "[set]",
        'name = "training"',
        'description = "Training siblings of the default objects (other sizes, proportions and seeds)"',
        'license = "Apache-2.0 (generated by this project\'s code; no third-party geometry)"',
        'source = "cotograsp_gym.objects.generators"',
        "",
        "[subsets]",
        'training-quick = ["cube_t01", "can_t01", "mug_t01", "ball_t01"]',
        "",
    ]
    for item in entries:
        lines.append("[[object]]")
        lines.append(f"name = {_toml_value(item['name'])}")
        lines.append(f"kind = {_toml_value(item['kind'])}")
        lines.append(f"description = {_toml_value(item['description'])}")
        if "seed" in item:
            lines.append(f"seed = {item['seed']}")
        params = ", ".join(f"{k} = {_toml_value(v)}" for k, v in item["params"].items())
        lines.append(f"params = {{ {params} }}")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if objects/training.toml is not what this script writes")
    args = parser.parse_args(argv)
    text = render(training_entries())
    if args.check:
        current = TRAINING_FILE.read_text() if TRAINING_FILE.exists() else ""
        if current != text:
            print(f"{TRAINING_FILE} is stale: run {Path(__file__).name}", file=sys.stderr)
            return 1
        return 0
    TRAINING_FILE.write_text(text)
    print(f"wrote {TRAINING_FILE} ({len(text.splitlines())} lines)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
