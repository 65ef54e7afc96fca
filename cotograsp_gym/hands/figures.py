"""Figures of :mod:`cotograsp_gym.hands.spec` and the ``hands`` command of ``python -m cotograsp_gym``.

``python -m cotograsp_gym hands list`` prints the installed hands.
``python -m cotograsp_gym hands show HAND --out FILE.png [--pose open] [--kind dense]`` draws
the labelled handprint seen from the palm side and from the thumb side, one colour per zone.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cotograsp_gym.hands.handprint import load_handprint, mujoco_body_poses
from cotograsp_gym.hands.spec import HandSpec, available_hands, load_hand


def zone_colour(zone: int) -> tuple[float, float, float, float]:
    """RGBA in [0, 1] of a zone in the hand figures (and the rendered grasps): matplotlib's
    tab20 for zones 1-20, Dark2 for 21 on, grey for 0 (no zone)."""
    import matplotlib

    if zone <= 0:
        return (0.6, 0.6, 0.6, 1.0)
    if zone <= 20:
        return tuple(float(c) for c in matplotlib.colormaps["tab20"].resampled(20)(zone - 1))
    return tuple(float(c) for c in matplotlib.colormaps["Dark2"].resampled(8)((zone - 21) % 8))


def _view_axes(hand: HandSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Orthonormal (right, up, towards-viewer) axes for a view of the palm."""
    up = hand.finger_axis
    toward_viewer = hand.palm_normal
    right = np.cross(up, toward_viewer)
    return right, up, toward_viewer


def draw_handprint(
    hand_id: str, out: Path, pose: str = "open", kind: str = "dense", dpi: int = 130
) -> Path:
    """Write a PNG of the labelled handprint of ``hand_id`` at a named pose."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hand = load_hand(hand_id)
    handprint = load_handprint(hand, kind=kind)
    rotations, positions = mujoco_body_poses(hand, hand.pose(pose)[None])
    points, normals = handprint.pose(rotations, positions)
    points, normals = points[0], normals[0]
    right, up, toward = _view_axes(hand)

    colour = zone_colour

    figure, axes = plt.subplots(1, 2, figsize=(12, 6.5))
    views = (
        ("palm side", right, up, toward),
        ("radial side (thumb)", -toward, up, right),
    )
    for axis, (title, horizontal, vertical, depth) in zip(axes, views):
        order = np.argsort(points @ depth)  # far points first so near ones are drawn on top
        x, y = points[order] @ horizontal, points[order] @ vertical
        facing = (normals[order] @ depth) > -0.2
        axis.scatter(
            x[facing],
            y[facing],
            s=2,
            c=[colour(z) for z in handprint.zone[order][facing]],
            linewidths=0,
        )
        axis.set_title(f"{hand.name}: {title}")
        axis.set_aspect("equal")
        axis.set_xlabel("m")
        axis.set_ylabel("m")
    for zone in range(1, hand.n_zones + 1):
        centre = points[handprint.zone == zone].mean(axis=0)
        axes[0].annotate(
            str(zone), (centre @ right, centre @ up), fontsize=8, ha="center", weight="bold"
        )
    handles = [
        plt.Line2D([], [], marker="o", ls="", color=colour(z.index), label=f"{z.index} {z.name}")
        for z in hand.zones
    ]
    figure.legend(handles=handles, loc="center right", fontsize=7, frameon=False)
    figure.subplots_adjust(right=0.8)
    figure.suptitle(f"{hand.id}: {len(handprint)} {kind} handprint points, pose '{pose}'")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=dpi)
    plt.close(figure)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m cotograsp_gym hands``."""
    parser = argparse.ArgumentParser(prog="python -m cotograsp_gym hands")
    commands = parser.add_subparsers(dest="command", required=True)
    commands.add_parser("list", help="print the installed hands")
    show = commands.add_parser("show", help="draw a labelled handprint to a PNG")
    show.add_argument("hand")
    show.add_argument("--out", type=Path, required=True)
    show.add_argument("--pose", default="open")
    show.add_argument("--kind", default="dense", choices=("dense", "learning"))
    args = parser.parse_args(argv)
    if args.command == "list":
        for hand_id in available_hands():
            hand = load_hand(hand_id)
            print(f"{hand_id}: {hand.name}, {hand.n_joints} joints, {hand.n_zones} zones, "
                  f"{len(hand.library)} templates")
        return 0
    path = draw_handprint(args.hand, args.out, pose=args.pose, kind=args.kind)
    print(path)
    return 0
