"""Derive the Dexonomy-style type templates of a hand and write them as hand data.

Dexonomy (docs/sources.md#dexonomy-templates) represents a grasp type by one human-annotated template
per (hand, type): a joint vector, contact annotations (body, point and normal in the body
frame) and required body groups. We have no human annotator; each template is derived from
data the project already has:

- **contacts**: the topology's zones (``hands/<id>/topologies.toml``) on the hand's learning
  handprint, one annotated contact per (zone, body) pair of the zone;
- **joint vector**: fitted so that those contacts lie on a virtual sphere with their normals
  pointing at its centre (the stand-in object a human annotator would pose the hand around),
  with hand-sphere penetration, self-penetration, joint-limit and a small pull-to-start
  energy; bodies that carry no contact keep ``CLEARANCE_M`` from the sphere. The sphere's
  radius range and the starting pose come from the Feix type the topology maps to (its first
  listed Feix type): radius by Feix class, thumb start by abducted / adducted thumb;
- each contact's point is then the zone-body handprint point closest to the fitted sphere;
- **required groups**: per digit (subtree of one palm child) and for the palm (every body
  carrying a palm zone), the contact bodies of that group.

Run (writes ``hands/<id>/type_templates.json`` and ``hands/<id>/type_templates.png``)::

    python -m cotograsp_gym.planners.dexonomy_style.templates --hands shadow,allegro

Deterministic: the fit is plain gradient descent from fixed starts (no random numbers).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from cotograsp_gym.hands import TYPE_TEMPLATES_FILE, HandSpec, load_hand
from cotograsp_gym.hands.handprint import load_handprint
from cotograsp_gym.hands.kinematics import HandKinematics
from cotograsp_gym.taxonomy import feix_types, get_topology
from cotograsp_gym.planners.common.hand_geometry import HandSpheres, joint_limit_energy
from cotograsp_gym.planners.dexonomy_style.structure import (
    group_name,
    hand_structure,
    pose_body_points,
    zone_body_points,
)

# Virtual-object radius range per Feix class (ours: household sizes; a power wrap closes on
# 2.5-6 cm radii (cans, bottles), precision grasps on 1-4 cm features)
RADIUS_RANGE_M = {"power": (0.025, 0.06), "intermediate": (0.015, 0.05), "precision": (0.01, 0.04)}
CLEARANCE_M = 0.01  # ours: bodies without a contact stay 1 cm off the virtual object
FIT_STEPS = 400  # ours: the energy is flat after ~300 Adam steps (all 21 templates, both hands)
W_DIST = 1.0e4  # ours: 1 cm off the sphere costs 1, like a 1-rad normal error
W_NORMAL = 1.0  # ours
W_PEN = 1.0e4  # ours: squared depth, as W_DIST
W_SELF = 1.0e2  # ours: 1 cm of summed self-overlap costs 1
W_LIMITS = 10.0  # ours
W_START = 0.01  # ours: weak pull to the start pose (keeps non-contact digits where they start)
LR_JOINTS_RAD = 0.01  # ours: Adam steps ~0.01 rad
LR_CENTRE_M = 0.002  # ours
LR_RADIUS_RAW = 0.05  # ours: Adam step on the radius logit (sigmoid into the Feix range)
START_OFFSET_M = 0.05  # ours: the sphere starts 5 cm in front of the palm contact point
GENERATOR_COMMAND = "python -m cotograsp_gym.planners.dexonomy_style.templates --hands shadow,allegro"


def _contact_candidates(hand: HandSpec, zones: Sequence[int]):
    """Per (zone, body) pair: (zone, body index, (k,) handprint rows)."""
    handprint = load_handprint(hand, kind="learning")
    out = []
    for zone in zones:
        for body, rows in zone_body_points(handprint, zone).items():
            out.append((int(zone), body, rows))
    return handprint, out


def _feix(topology_id: str):
    return feix_types()[get_topology(topology_id).feix[0]]


def fit_templates(hand: HandSpec, steps: int = FIT_STEPS) -> dict[str, dict]:
    """Fit every topology's template of ``hand`` (see the module docstring).

    Returns:
        topology id -> JSON-able template entry.
    """
    torch.manual_seed(0)
    kinematics = HandKinematics(hand, dtype=torch.float64)
    structure = hand_structure(hand)
    topologies = list(hand.topology_ids)
    per_topology, contacts = _representative_contacts(hand, topologies, len(kinematics.body_names))
    feix = [_feix(t) for t in topologies]
    q, centre, radius, total, transforms = _fit_joints_and_spheres(hand, kinematics, contacts, feix, steps)
    out = {}
    for i, t in enumerate(topologies):
        out[t] = _template_entry(t, feix[i], structure, per_topology[i], transforms[i : i + 1], q[i], centre[i],
                                 float(radius[i]), float(total[i]))
    return out


def _representative_contacts(hand: HandSpec, topologies: Sequence[str], n_bodies: int):
    """Per topology its (handprint, contact candidates), and one representative contact per
    (zone, body) pair (the handprint point nearest the pair's centroid), padded over T
    topologies and C contacts: body (T, C) int, points (T, C, 3) and normals (T, C, 3) in the
    body frame, mask (T, C) 1.0 on real contacts, contact_body (T, n_bodies) bool."""
    rows_all, per_topology = [], []
    for t in topologies:
        handprint, candidates = _contact_candidates(hand, hand.library[t])
        reps = []
        for zone, body, rows in candidates:
            centroid = handprint.points_body_m[rows].mean(axis=0)
            reps.append(rows[np.argmin(np.linalg.norm(handprint.points_body_m[rows] - centroid, axis=1))])
        per_topology.append((handprint, candidates))
        rows_all.append(np.array(reps))
    n_contacts = max(len(r) for r in rows_all)
    T = len(topologies)
    body = np.zeros((T, n_contacts), dtype=np.int64)
    points = np.zeros((T, n_contacts, 3))
    normals = np.zeros((T, n_contacts, 3))
    mask = np.zeros((T, n_contacts))
    contact_body = np.zeros((T, n_bodies), dtype=bool)
    for i, (rows, (handprint, _)) in enumerate(zip(rows_all, per_topology)):
        k = len(rows)
        body[i, :k] = handprint.body_index[rows]
        points[i, :k] = handprint.points_body_m[rows]
        normals[i, :k] = handprint.normals_body[rows]
        mask[i, :k] = 1.0
        contact_body[i, handprint.body_index[rows]] = True
    return per_topology, (body, points, normals, mask, contact_body)


def _as_t(a, dtype=torch.float64) -> torch.Tensor:
    return torch.as_tensor(a, dtype=dtype)


def _fit_joints_and_spheres(hand: HandSpec, kinematics: HandKinematics, contacts, feix, steps: int):
    """Adam on every template's joints and virtual sphere (centre, radius in its Feix class's
    range) at once, joints clipped to their limits after every step.

    Args:
        contacts: the padded arrays of :func:`_representative_contacts`.
        feix: per topology, its Feix type (start pose by thumb, radius range by class).

    Returns:
        q (T, J), centre (T, 3), radius (T,), total energy (T,), body transforms at q.
    """
    spheres = HandSpheres(kinematics)
    body, points, normals, mask, contact_body = contacts
    T = len(feix)
    starts = {"abducted": hand.pose("opt_start"), "adducted": hand.pose("canonical")}
    body_t, points_t, normals_t, mask_t = _as_t(body, torch.long), _as_t(points), _as_t(normals), _as_t(mask)
    sphere_clear = torch.where(_as_t(contact_body)[:, spheres.body_index] > 0, 0.0, CLEARANCE_M)  # (T, S)
    q_start = _as_t(np.stack([starts["abducted" if f.thumb == "abducted" else "adducted"] for f in feix]))
    r_lo = _as_t([RADIUS_RANGE_M[f.feix_class][0] for f in feix])
    r_hi = _as_t([RADIUS_RANGE_M[f.feix_class][1] for f in feix])
    centre0 = _as_t(hand.palm_contact_point_m + START_OFFSET_M * hand.palm_normal).expand(T, 3).clone()
    q = q_start.clone().requires_grad_(True)
    centre = centre0.requires_grad_(True)
    radius_raw = torch.zeros(T, dtype=torch.float64, requires_grad=True)
    lower, upper = _as_t(hand.joint_lower_rad), _as_t(hand.joint_upper_rad)
    optimiser = torch.optim.Adam(
        [{"params": [q], "lr": LR_JOINTS_RAD}, {"params": [centre], "lr": LR_CENTRE_M}, {"params": [radius_raw], "lr": LR_RADIUS_RAW}]
    )

    def energy():
        radius = r_lo + (r_hi - r_lo) * torch.sigmoid(radius_raw)
        transforms = kinematics.body_transforms(q)
        p, n = pose_body_points(transforms, body_t, points_t, normals_t)
        offset = centre[:, None] - p
        distance = offset.norm(dim=-1)
        towards = offset / distance[..., None].clamp_min(1e-9)
        e_dist = (mask_t * (distance - radius[:, None]) ** 2).sum(1)
        e_normal = (mask_t * ((n - towards) ** 2).sum(-1)).sum(1)
        s = spheres.posed(q)
        depth = torch.relu(radius[:, None] + spheres.radii + sphere_clear - (s - centre[:, None]).norm(dim=-1))
        e_pen = (depth**2).sum(1)
        e_self = spheres.self_penetration(s)
        e_lim = joint_limit_energy(q, lower, upper)
        e_start = ((q - q_start) ** 2).sum(1)
        total = W_DIST * e_dist + W_NORMAL * e_normal + W_PEN * e_pen + W_SELF * e_self + W_LIMITS * e_lim + W_START * e_start
        return total, radius

    for _ in range(steps):
        optimiser.zero_grad()
        total, _ = energy()
        total.sum().backward()
        optimiser.step()
        with torch.no_grad():
            q.copy_(torch.minimum(torch.maximum(q, lower), upper))
    with torch.no_grad():
        total, radius = energy()
        transforms = kinematics.body_transforms(q)
    return q.detach(), centre.detach(), radius, total, transforms


def _template_entry(topology_id: str, feix, structure, topology_contacts, transforms: torch.Tensor, q: torch.Tensor,
                    centre: torch.Tensor, radius_m: float, fit_energy: float) -> dict:
    """One topology's JSON entry: per (zone, body) the handprint point that best touches the
    fitted sphere, the required groups, the fitted joints and sphere.

    Args:
        topology_contacts: the topology's (handprint, contact candidates).
        transforms: (1, n_bodies, 4, 4) body transforms at the fitted joints ``q`` (J,).
        centre: (3,) fitted sphere centre.
    """
    handprint, candidates = topology_contacts
    c, r = centre.numpy(), radius_m
    contacts, groups = [], {}
    for zone, b, rows in candidates:
        rows_t = torch.as_tensor(np.full(len(rows), b))
        p, n = pose_body_points(transforms, rows_t, _as_t(handprint.points_body_m[rows]), _as_t(handprint.normals_body[rows]))
        p, n = p[0].numpy(), n[0].numpy()
        towards = (c - p) / np.linalg.norm(c - p, axis=1, keepdims=True)
        gap = np.linalg.norm(c - p, axis=1) - r
        score = W_DIST * gap**2 + W_NORMAL * ((n - towards) ** 2).sum(1)
        best = int(np.argmin(score))
        name = structure.body_names[b]
        contacts.append(
            {
                "body": name,
                "zone": zone,
                "point_body_m": [round(float(v), 6) for v in handprint.points_body_m[rows[best]]],
                "normal_body": [float(v) for v in handprint.normals_body[rows[best]]],
                "gap_m": round(float(gap[best]), 6),
                "normal_error": round(float(np.linalg.norm(n[best] - towards[best])), 4),
            }
        )
        groups.setdefault(group_name(structure, b, zone), set()).add(name)
    return {
        "feix": list(get_topology(topology_id).feix),
        "feix_class": feix.feix_class,
        "thumb": feix.thumb,
        "joints_rad": [round(float(v), 6) for v in q.numpy()],
        "contacts": contacts,
        "required_groups": [sorted(g) for _, g in sorted(groups.items())],
        "object_centre_m": [round(float(v), 6) for v in c],
        "object_radius_m": round(r, 6),
        "fit_energy": round(fit_energy, 6),
    }


def write_templates(hand: HandSpec, templates: dict[str, dict], folder: Path | None = None) -> Path:
    """Write ``type_templates.json`` into the hand folder (or ``folder``)."""
    path = Path(folder or hand.folder) / TYPE_TEMPLATES_FILE
    data = {
        "hand": hand.id,
        "generator": GENERATOR_COMMAND,
        "description": "Dexonomy-style type templates (planners/dexonomy_style/templates.py): joint "
        "vector, body-frame contacts (point, outward unit normal), required body groups; "
        "gap_m / normal_error: each contact's fit to the virtual sphere.",
        "joint_order": list(hand.joint_names),
        "templates": templates,
    }
    path.write_text(json.dumps(data, indent=1) + "\n")
    return path


def draw_sheet(hand: HandSpec, out: Path, dpi: int = 90) -> Path:
    """A contact sheet: one small 3-D view per template (handprint grey, contacts red,
    virtual sphere outline blue)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cotograsp_gym.hands.handprint import mujoco_body_poses

    handprint = load_handprint(hand, kind="learning")
    templates = hand.type_templates
    ids = list(hand.topology_ids)
    cols = 7
    rows = int(np.ceil(len(ids) / cols))
    figure = plt.figure(figsize=(2.2 * cols, 2.4 * rows))
    a, b = hand.palm_normal, hand.finger_axis
    side = np.cross(b, a)
    for k, t in enumerate(ids):
        tpl = templates[t]
        rotations, positions = mujoco_body_poses(hand, tpl.joints_rad[None])
        pts, _ = handprint.pose(rotations, positions)
        names = list(handprint.body_names)
        idx = np.array([names.index(n) for n in tpl.contact_bodies])
        cps = np.einsum("kij,kj->ki", rotations[0][idx], tpl.contact_points_body_m) + positions[0][idx]
        ax = figure.add_subplot(rows, cols, k + 1, projection="3d")
        proj = lambda x: (x @ side, x @ a, x @ b)
        ax.scatter(*proj(pts[0]), s=0.3, c="0.6")
        ax.scatter(*proj(cps), s=8, c="red")
        u = np.linspace(0, 2 * np.pi, 40)
        for axis1, axis2 in ((side, b), (side, a), (a, b)):
            ring = tpl.object_centre_m + tpl.object_radius_m * (np.cos(u)[:, None] * axis1 + np.sin(u)[:, None] * axis2)
            ax.plot(*proj(ring), c="tab:blue", lw=0.5)
        ax.set_title(f"{t} ({len(tpl.contact_bodies)} c)", fontsize=8)
        ax.view_init(elev=20, azim=-60)
        ax.set_axis_off()
        ax.set_box_aspect((1, 1, 1))
        lim = np.abs(pts[0] - pts[0].mean(0)).max()
        centre = pts[0].mean(0)
        ax.set_xlim(centre @ side - lim, centre @ side + lim)
        ax.set_ylim(centre @ a - lim, centre @ a + lim)
        ax.set_zlim(centre @ b - lim, centre @ b + lim)
    figure.suptitle(f"{hand.id}: Dexonomy-style type templates (red: annotated contacts)", fontsize=10)
    figure.tight_layout()
    figure.savefig(out, dpi=dpi)
    plt.close(figure)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hands", default="shadow,allegro")
    parser.add_argument("--steps", type=int, default=FIT_STEPS)
    args = parser.parse_args(argv)
    for hand_id in [h.strip() for h in args.hands.split(",") if h.strip()]:
        hand = load_hand(hand_id)
        templates = fit_templates(hand, steps=args.steps)
        path = write_templates(hand, templates)
        hand.__dict__.pop("type_templates", None)  # re-read what was just written
        sheet = draw_sheet(hand, hand.folder / "type_templates.png")
        gaps = [abs(c["gap_m"]) for t in templates.values() for c in t["contacts"]]
        print(f"{hand_id}: {len(templates)} templates -> {path}, {sheet}; contact gap median "
              f"{np.median(gaps) * 1e3:.1f} mm, max {np.max(gaps) * 1e3:.1f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
