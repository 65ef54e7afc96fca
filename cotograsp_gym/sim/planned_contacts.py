"""Which hand bodies touch the object at a planned grasp, for the contact squeeze rules.

MuJoCo's contacts exist only for penetrating geoms (margin 0), so the contact rules of
:mod:`cotograsp_gym.sim.squeeze` read proximity with ``mj_geomDistance`` instead: for every
hand collision geom, its closest object geom within ``distance_m`` (geom pairs are first
culled by their bounding spheres). Per hand body the closest such point is kept, with the
direction toward the object, the body's chain of hand joints (palm -> body) and the point's
translational Jacobian.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.sim.contacts import hand_object_geom_distances
from cotograsp_gym.sim.scene import GraspScene
from cotograsp_gym.sim.squeeze import PlannedContacts


class PlannedContactReader:
    """Reads :class:`PlannedContacts` off states of one scene.

    Args:
        scene: the compiled hand + object scene.
    """

    def __init__(self, scene: GraspScene):
        self.scene = scene
        model = scene.model
        self.model = model
        hand_joint_of_qpos = {int(a): j for j, a in enumerate(scene.hand_qpos)}
        n_joints = len(scene.hand_qpos)
        # hand joint index of each joint id (-1: not a hand joint)
        joint_index = np.array(
            [hand_joint_of_qpos.get(int(model.jnt_qposadr[j]), -1) for j in range(model.njnt)]
        )
        self.hand_dofs = np.array(
            [int(model.jnt_dofadr[np.flatnonzero(model.jnt_qposadr == a)[0]]) for a in scene.hand_qpos]
        )  # (n_joints,) dof address of each hand joint
        self.chain = np.zeros((model.nbody, n_joints), dtype=bool)
        for body in range(model.nbody):
            walk = body
            while walk > 0:
                for j in range(model.body_jntadr[walk], model.body_jntadr[walk] + model.body_jntnum[walk]):
                    if j >= 0 and joint_index[j] >= 0:
                        self.chain[body, joint_index[j]] = True
                walk = int(model.body_parentid[walk])
        self._jacp = np.zeros((3, model.nv))

    def read(self, data: mujoco.MjData, distance_m: float) -> PlannedContacts:
        """The contacts of ``data`` (after ``mj_forward`` / ``mj_kinematics``).

        Args:
            data: the scene's data at the planned grasp.
            distance_m: largest hand-object distance that counts as touching.

        Returns:
            One entry per touching hand body (its closest point).
        """
        model, scene = self.model, self.scene
        best: dict[int, tuple[float, NDArray[np.float64], NDArray[np.float64]]] = {}
        for hand_geom, object_geom, distance, fromto in hand_object_geom_distances(scene, data, distance_m):
            # A pair farther than distance_m comes back with distance_m itself and a zero
            # fromto; "<=" keeps it, as every verdict scored so far did (its body then counts
            # as touching at the origin). The dexgraspnet rule reads only distances below its own.
            if distance > distance_m:
                continue
            segment = fromto[3:] - fromto[:3]
            length = np.linalg.norm(segment)
            if length < 1e-9:  # touching exactly: toward the object geom's centre
                segment = data.geom_xpos[object_geom] - fromto[:3]
                length = max(np.linalg.norm(segment), 1e-12)
                normal = segment / length
            else:  # the segment runs hand -> object, or object -> hand when penetrating
                normal = np.sign(distance) * segment / length if distance != 0 else segment / length
            body = int(model.geom_bodyid[hand_geom])
            if body not in best or distance < best[body][0]:
                best[body] = (float(distance), fromto[:3].copy(), normal)
        bodies = sorted(best)
        n_joints = self.chain.shape[1]
        jacobians = np.zeros((len(bodies), 3, n_joints))
        for i, body in enumerate(bodies):
            mujoco.mj_jac(model, data, self._jacp, None, best[body][1], body)
            jacobians[i] = self._jacp[:, self.hand_dofs]
        return PlannedContacts(
            points_m=np.array([best[b][1] for b in bodies]).reshape(-1, 3),
            normals=np.array([best[b][2] for b in bodies]).reshape(-1, 3),
            distances_m=np.array([best[b][0] for b in bodies]),
            chain_joints=self.chain[bodies] if bodies else np.zeros((0, n_joints), dtype=bool),
            point_jacobians=jacobians,
        )
