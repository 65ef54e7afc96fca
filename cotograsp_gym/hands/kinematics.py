"""Batched, differentiable forward kinematics of a hand in torch (pytorch-kinematics).

This is the only place FK lives and the only module of ``cotograsp_gym`` that imports torch.
The kinematic chain is built from the compiled standalone ``MjModel`` of the hand (body
offsets, joint axes), not by pytorch-kinematics' MJCF parser: that parser compares MuJoCo
enums with numpy ints and fails under mujoco >= 3.12 (docs/sources.md#mujoco-enum-patch). The
chain is rooted at the palm, so every pose is in the palm (hand) frame.
"""

from __future__ import annotations

from functools import lru_cache

import mujoco
import numpy as np
import pytorch_kinematics as pk
import torch
from pytorch_kinematics import transforms as pk_transforms

from cotograsp_gym.errors import HandDataError
from cotograsp_gym.hands.handprint import Handprint, hand_body_names
from cotograsp_gym.hands.spec import HandSpec, load_hand


def _frame_for_body(
    model: mujoco.MjModel, body: int, prefix: str, dtype: torch.dtype
) -> pk.Frame:
    name = model.body(body).name.removeprefix(prefix)
    offset = pk_transforms.Transform3d(
        rot=torch.tensor(model.body_quat[body], dtype=dtype),
        pos=torch.tensor(model.body_pos[body], dtype=dtype),
        dtype=dtype,
    )
    if model.body_jntnum[body] > 1:
        raise HandDataError(f"body {name} has {model.body_jntnum[body]} joints; FK supports one")
    if model.body_jntnum[body] == 1:
        j = int(model.body_jntadr[body])
        if int(model.jnt_type[j]) != int(mujoco.mjtJoint.mjJNT_HINGE):
            raise HandDataError(f"joint {model.joint(j).name} is not a hinge")
        if np.any(model.jnt_pos[j] != 0.0):
            # pytorch-kinematics rotates about the body origin; MuJoCo about jnt_pos.
            raise HandDataError(f"joint {model.joint(j).name} is not at its body origin")
        joint = pk.Joint(
            model.joint(j).name.removeprefix(prefix),
            joint_type="revolute",
            axis=tuple(float(a) for a in model.jnt_axis[j]),
            dtype=dtype,
            limits=tuple(float(v) for v in model.jnt_range[j]),
        )
    else:
        joint = pk.Joint(name + "_fixed", dtype=dtype)
    frame = pk.Frame(name, link=pk.Link(name, offset=offset), joint=joint)
    for child in range(body + 1, model.nbody):
        if model.body_parentid[child] == body:
            frame.children = frame.children + [_frame_for_body(model, child, prefix, dtype)]
    return frame


class HandKinematics:
    """Forward kinematics of one hand, batched over joint vectors.

    Args:
        hand: hand id or spec.
        dtype: torch dtype of the chain (float32 for speed, float64 for gradient checks).
        device: torch device.
    """

    def __init__(
        self,
        hand: str | HandSpec,
        dtype: torch.dtype = torch.float32,
        device: str | torch.device = "cpu",
    ):
        self.hand = hand if isinstance(hand, HandSpec) else load_hand(hand)
        model = self.hand.standalone_model
        palm = 1  # the standalone model's first body after the world is the palm
        if model.body(palm).name != self.hand.model_name(self.hand.palm_body):
            raise HandDataError(f"hand {self.hand.id}: palm is not the first body")
        root = _frame_for_body(model, palm, self.hand.prefix, dtype)
        root.link.offset = None  # the palm frame is the root frame
        self.chain = pk.Chain(root, dtype=dtype, device=device)
        self.dtype = dtype
        self.device = torch.device(device)
        chain_joints = tuple(self.chain.get_joint_parameter_names())
        if chain_joints != self.hand.joint_names:
            raise HandDataError(
                f"hand {self.hand.id}: chain joint order {chain_joints} differs from "
                f"hand.toml {self.hand.joint_names}"
            )
        self.body_names = hand_body_names(self.hand)
        self._frame_indices = self.chain.get_frame_indices(*self.body_names)

        self._group_cache: dict[int, tuple] = {}

    def _grouped_entry(self, handprint: Handprint) -> tuple[list, torch.Tensor]:
        key = id(handprint)
        entry = self._group_cache.get(key)
        if entry is None or entry[2] is not handprint:
            by_body = np.argsort(handprint.body_index, kind="stable")
            groups = []
            for body in np.unique(handprint.body_index):
                rows = by_body[handprint.body_index[by_body] == body]
                groups.append(
                    (
                        int(body),
                        torch.as_tensor(handprint.points_body_m[rows], dtype=self.dtype, device=self.device),
                        torch.as_tensor(handprint.normals_body[rows], dtype=self.dtype, device=self.device),
                    )
                )
            inverse = torch.as_tensor(np.argsort(by_body, kind="stable"), device=self.device)
            entry = (groups, inverse, handprint)
            self._group_cache[key] = entry
        return entry

    def _grouped(self, handprint: Handprint) -> list:
        return self._grouped_entry(handprint)[0]

    def _grouped_inverse_order(self, handprint: Handprint) -> torch.Tensor:
        return self._grouped_entry(handprint)[1]

    @property
    def n_joints(self) -> int:
        return self.hand.n_joints

    def body_transforms(self, joint_angles_rad: torch.Tensor) -> torch.Tensor:
        """Homogeneous body poses in the palm frame.

        Args:
            joint_angles_rad: (B, n_joints).

        Returns:
            (B, n_bodies, 4, 4), bodies ordered as ``self.body_names``.
        """
        q = torch.as_tensor(joint_angles_rad, dtype=self.dtype, device=self.device)
        if q.ndim != 2 or q.shape[1] != self.n_joints:
            raise ValueError(
                f"joint_angles_rad must have shape (B, {self.n_joints}) for hand "
                f"{self.hand.id}; got {tuple(q.shape)}"
            )
        all_frames = self.chain.forward_kinematics_tensor(q)  # (n_frames, B, 4, 4)
        return all_frames[self._frame_indices].transpose(0, 1)

    def pose_handprint(
        self, joint_angles_rad: torch.Tensor, handprint: Handprint
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Handprint points and normals in the palm frame.

        Args:
            joint_angles_rad: (B, n_joints).
            handprint: a handprint of the same hand.

        Returns:
            points (B, N, 3) in metres and unit normals (B, N, 3).
        """
        if handprint.hand_id != self.hand.id or handprint.body_names != self.body_names:
            raise ValueError(f"handprint of hand {handprint.hand_id} used with hand {self.hand.id}")
        transforms = self.body_transforms(joint_angles_rad)
        rotation, translation = transforms[..., :3, :3], transforms[..., :3, 3]
        points_out, normals_out = [], []
        # One small matmul per body over its contiguous run of points: no (B, N, 4, 4)
        # per-point gather (134 MB for 1024 x 2048), so memory stays ~ the output.
        for body, points, normals in self._grouped(handprint):
            r = rotation[:, body].transpose(1, 2)  # (B, 3, 3), applied on the right
            points_out.append(points @ r + translation[:, body, None, :])
            normals_out.append(normals @ r)  # rotated, never translated
        order = self._grouped_inverse_order(handprint)
        posed_points = torch.cat(points_out, dim=1)[:, order]
        posed_normals = torch.cat(normals_out, dim=1)[:, order]
        return posed_points, posed_normals


@lru_cache(maxsize=8)
def hand_kinematics(hand_id: str, dtype: torch.dtype = torch.float32) -> HandKinematics:
    """A cached CPU :class:`HandKinematics`."""
    return HandKinematics(hand_id, dtype=dtype)
