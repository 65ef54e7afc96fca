"""Readings of simulator states: kinematics, contacts and contact forces at a saved state.

The shake test (:mod:`cotograsp_gym.sim.shake`) keeps full-physics states of each grasp (the
planned grasp, the settled squeeze, the end of each direction); everything read off those
states afterwards goes through one :class:`StateReader` of the scene: the verdict's contact
forces (:mod:`cotograsp_gym.sim.verdict`) and the body poses and contacts that zone reading
needs (:mod:`cotograsp_gym.sim.scoring`), and whether the hand still touches the object
where a protocol requires it. A state does not hold the mocap pose (the palm
target) nor the controls, so each read is given them.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.sim.contacts import HandContacts, hand_object_contacts, hand_object_within
from cotograsp_gym.sim.scene import GraspScene

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS  # what the shake test saves of a state


@dataclass(frozen=True)
class ObjectSlices:
    """Where the object's free joint sits in a full-physics state vector (time first).

    Attributes:
        position: its (3,) position, metres.
        quaternion: its (4,) orientation quaternion.
        velocity: its (3,) linear velocity, m/s.
    """

    position: slice
    quaternion: slice
    velocity: slice

    @classmethod
    def of(cls, scene: GraspScene) -> ObjectSlices:
        qpos, nq, dof = scene.object_qpos, scene.model.nq, scene.object_dof
        return cls(slice(1 + qpos, 4 + qpos), slice(4 + qpos, 8 + qpos), slice(1 + nq + dof, 4 + nq + dof))


class StateReader:
    """Puts saved states of one scene into its own scratch ``MjData`` and reads them.

    Args:
        scene: the compiled grasp scene the states come from.
    """

    def __init__(self, scene: GraspScene):
        self.scene = scene
        self.model = scene.model
        self.data = mujoco.MjData(scene.model)
        self.object = ObjectSlices.of(scene)

    def _put(self, state: NDArray[np.float64], mocap_pose: NDArray[np.float64]) -> mujoco.MjData:
        data = self.data
        mujoco.mj_setState(self.model, data, state, STATE_SPEC)
        data.mocap_pos[0], data.mocap_quat[0] = mocap_pose[:3], mocap_pose[3:]
        return data

    def body_poses(
        self, states: NDArray[np.float64], mocap_pose: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """World poses of every body at full-physics states of one grasp.

        Args:
            states: (S, nstate) states.
            mocap_pose: (7,) the grasp's palm target (position, quaternion).

        Returns:
            xpos (S, nbody, 3) and xmat (S, nbody, 3, 3).
        """
        xpos = np.empty((len(states), self.model.nbody, 3))
        xmat = np.empty((len(states), self.model.nbody, 3, 3))
        for i, state in enumerate(states):
            data = self._put(state, mocap_pose)
            mujoco.mj_kinematics(self.model, data)
            xpos[i] = data.xpos
            xmat[i] = data.xmat.reshape(-1, 3, 3)
        return xpos, xmat

    def contact_data(
        self,
        state: NDArray[np.float64],
        mocap_pose: NDArray[np.float64],
        ctrl: NDArray[np.float64] | None = None,
    ) -> mujoco.MjData:
        """The scratch MjData at ``state`` after ``mj_forward`` (contacts and forces current).

        Args:
            state: (nstate,) full-physics state.
            mocap_pose: (7,) palm target (position, quaternion).
            ctrl: (nu,) actuator controls (default zeros); they set the actuator forces and
                so the contact forces, not the contacts themselves.

        The returned data is overwritten by the next read. The solver's warm start is
        zeroed first, so forces do not depend on earlier reads.
        """
        data = self._put(state, mocap_pose)
        data.ctrl[:] = 0.0 if ctrl is None else ctrl
        data.qacc_warmstart[:] = 0.0
        mujoco.mj_forward(self.model, data)
        return data

    def hand_touches_object(self, state: NDArray[np.float64], mocap_pose: NDArray[np.float64],
                            distance_m: float) -> bool:
        """Whether a hand geom is closer than ``distance_m`` (> 0) to the object at ``state``
        (:func:`~cotograsp_gym.sim.contacts.hand_object_within`)."""
        data = self._put(state, mocap_pose)
        mujoco.mj_kinematics(self.model, data)
        return hand_object_within(self.scene, data, distance_m)

    def hand_contacts(self, state: NDArray[np.float64], mocap_pose: NDArray[np.float64]) -> HandContacts:
        """MuJoCo's hand-object contacts at ``state`` (:func:`hand_object_contacts`)."""
        return hand_object_contacts(self.scene, self.contact_data(state, mocap_pose))
