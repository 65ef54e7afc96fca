"""Fitting hands to a contact map: GenDexGrasp's Adam optimisation of the palm pose and the
joints, batched over particles (docs/sources.md#gendexgrasp-fitting).

Pose vector [t (3), r6 (6), q (J)] (the dfc planner's layout). Energy per particle:

    E = w_contact E_contact + w_pen E_pen + w_spen E_spen + w_joints E_joints

- ``E_contact``: mean over the object points of |c_hand - c_goal|, c_hand being the contact
  map of the posed hand surface (:mod:`.contact_map`) and c_goal the predicted map
  (GenDexGrasp's "align_dist" energy, weight 1);
- ``E_pen``: the mean over the hand's collision spheres of their depth inside the observed
  object (:class:`~cotograsp_gym.planners.common.hand_geometry.HandSpheres` against a
  :class:`~cotograsp_gym.planners.common.grid_sdf.GridPointCloudSDF`), weight 100: GenDexGrasp's
  term is the mean depth of hand surface points behind the nearest object point's normal,
  weight 100, so a mean keeps its scale. (The sum, as dfc's DexGraspNet term, with weight
  100 is 142x (Shadow) stronger: on default/cube_01 its gradient threw the particles out of
  the initial penetration and they ended 6 cm away; README, "Choosing the defaults".)
- ``E_spen``: sphere-pair overlaps of non-adjacent links (GenDexGrasp has none; DexGraspNet's
  term and weight, as the dfc planner);
- ``E_joints``: joint-limit violations (GenDexGrasp ``z_norm``, weight 1).

Adam (lr 5e-3) for 100 iterations on every pose entry at once, as GenDexGrasp's
``run_grasp_gen.py`` defaults; the joints are clamped to their limits at the end and the
energy is evaluated once more there, exactly (the planner ranks particles by that final
energy).

*Ours:* each object point's aligned-nearest hand point (the argmin inside E_contact) is
found anew every ``nearest_every`` iterations and kept in between (GenDexGrasp: every
iteration). Between two searches E_contact is evaluated on the kept pairs, an upper bound of
the exact term that equals it at every search. One search for 64 particles at 512 x 512
points takes 205 ms on one thread, one iteration on kept pairs 23 ms (measured), so this is
what brings the fit within the speed budget (README, "Choosing the defaults").
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from cotograsp_gym.hands import HandSpec
from cotograsp_gym.hands.handprint import Handprint
from cotograsp_gym.hands.kinematics import HandKinematics
from cotograsp_gym.planners.common.grid_sdf import GridPointCloudSDF
from cotograsp_gym.planners.common.hand_geometry import HandSpheres, joint_limit_energy, rotation_from_6d_torch
from cotograsp_gym.planners.dfc.energy import self_pairs
from cotograsp_gym.planners.gendexgrasp_style.contact_map import aligned_nearest, object_contact_map
from cotograsp_gym.planners.gendexgrasp_style.hand_surface import posed_surface

N_ITER = 100  # GenDexGrasp run_grasp_gen.py --max_iter default
LEARNING_RATE = 5e-3  # GenDexGrasp run_grasp_gen.py --learning_rate default
W_CONTACT = 1.0  # GenDexGrasp CMapAdam: energy_contact enters with weight 1
W_PEN = 100.0  # GenDexGrasp CMapAdam: 100 x penetration (DexGraspNet's w_pen is also 100)
W_JOINTS = 1.0  # GenDexGrasp CMapAdam: z_norm (limit violations) with weight 1
NEAREST_EVERY = 20  # ours: iterations between aligned-nearest searches (GenDexGrasp: 1; module docstring)


@dataclass(frozen=True)
class FitConfig:
    """Settings of :func:`fit_to_maps` (sources at the module constants). ``w_spen`` None takes
    the hand folder's DexGraspNet self-penetration weight (``planning.toml``)."""

    n_iter: int = N_ITER
    learning_rate: float = LEARNING_RATE
    w_contact: float = W_CONTACT
    w_pen: float = W_PEN
    w_spen: float | None = None
    w_joints: float = W_JOINTS
    nearest_every: int = NEAREST_EVERY


@dataclass
class FitTerms:
    """Per-particle energy terms, each (B,); ``total`` is the weighted sum. ``nearest`` (B, N)
    holds the hand point E_contact paired with each object point."""

    total: torch.Tensor
    contact: torch.Tensor
    penetration: torch.Tensor
    self_penetration: torch.Tensor
    joints: torch.Tensor
    nearest: torch.Tensor


class MapFitEnergy:
    """The energy of particles against contact maps of one observed object.

    Args:
        kinematics: the hand's forward kinematics.
        surface: hand surface points of the contact map (:func:`.hand_surface.hand_surface`).
        points: (N, 3) object points the maps are defined on (object frame, m).
        normals: (N, 3) their outward unit normals.
        sphere_sdf: the observed object's SDF for the penetration term.
        config: the weights.
        spheres: the hand's collision spheres (built from ``kinematics`` if None).
    """

    def __init__(self, kinematics: HandKinematics, surface: Handprint, points: torch.Tensor, normals: torch.Tensor,
                 sphere_sdf: GridPointCloudSDF, config: FitConfig, spheres: HandSpheres | None = None):
        self.kinematics, self.surface = kinematics, surface
        hand: HandSpec = kinematics.hand
        self.points, self.normals = points, normals
        self.sphere_sdf = sphere_sdf
        self.spheres = spheres if spheres is not None else HandSpheres(kinematics)
        first, second = self_pairs(hand.id)
        device = kinematics.device
        self.pair_first = torch.as_tensor(first, dtype=torch.long, device=device)
        self.pair_second = torch.as_tensor(second, dtype=torch.long, device=device)
        self.pair_reach = self.spheres.radii[self.pair_first] + self.spheres.radii[self.pair_second]
        self.lower = torch.as_tensor(hand.joint_lower_rad, dtype=kinematics.dtype, device=device)
        self.upper = torch.as_tensor(hand.joint_upper_rad, dtype=kinematics.dtype, device=device)
        self.w_spen = float(config.w_spen if config.w_spen is not None else hand.planning.dfc_self_penetration_weight)
        self.config = config

    def __call__(self, pose: torch.Tensor, goal: torch.Tensor, nearest: torch.Tensor | None = None) -> FitTerms:
        """Terms of (B, 9 + J) poses against (B, N) goal maps; ``nearest`` (B, N) keeps the
        contact pairs of an earlier call (None: the exact aligned-nearest pairs, found now)."""
        translation, rotation, q = pose[:, :3], rotation_from_6d_torch(pose[:, 3:9]), pose[:, 9:]
        hand_points = posed_surface(self.kinematics, self.surface, rotation, translation, q)
        if nearest is None:
            nearest = aligned_nearest(self.points, self.normals, hand_points)
        current = object_contact_map(self.points, self.normals, hand_points, nearest=nearest)
        e_contact = (current - goal).abs().mean(dim=1)
        transforms = self.kinematics.body_transforms(q)
        sphere_pose = torch.index_select(transforms, 1, self.spheres.body_index)
        centres = (sphere_pose[..., :3, :3] @ self.spheres.centres_body[..., None])[..., 0] + sphere_pose[..., :3, 3]
        e_pen = self.spheres.object_penetration(centres @ rotation.transpose(1, 2) + translation[:, None, :],
                                                self.sphere_sdf) / len(self.spheres.radii)
        offset = torch.index_select(centres, 1, self.pair_first) - torch.index_select(centres, 1, self.pair_second)
        gap = torch.sqrt((offset * offset).sum(dim=-1) + 1e-12)  # cheaper backward than norm()
        e_spen = torch.relu(self.pair_reach - gap).sum(dim=-1)
        e_joints = joint_limit_energy(q, self.lower, self.upper)
        c = self.config
        total = c.w_contact * e_contact + c.w_pen * e_pen + self.w_spen * e_spen + c.w_joints * e_joints
        return FitTerms(total, e_contact, e_pen, e_spen, e_joints, nearest)


def fit_to_maps(energy: MapFitEnergy, pose: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, FitTerms]:
    """Adam on (B, 9 + J) initial poses toward (B, N) goal maps.

    Returns:
        the final poses (joints clamped to the limits) and their energy terms. Each particle's
        update depends on its own energy only (the loss is the sum over particles and Adam
        scales every entry on its own), so chunking the particles does not change them.
    """
    config = energy.config
    pose = pose.detach().clone().requires_grad_(True)
    optimiser = torch.optim.Adam([pose], lr=config.learning_rate)
    nearest = None
    for step in range(config.n_iter):
        optimiser.zero_grad()
        terms = energy(pose, goal, nearest if step % max(1, config.nearest_every) else None)
        terms.total.sum().backward()
        nearest = terms.nearest
        optimiser.step()
    final = pose.detach().clone()
    final[:, 9:] = torch.minimum(torch.maximum(final[:, 9:], energy.lower), energy.upper)
    with torch.no_grad():
        terms = energy(final, goal)
    return final, terms
