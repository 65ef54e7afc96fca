"""Rendering a scored grasp: the camera on the contact side, a neutral background, the object
see-through and the achieved contact zones coloured as in the hand figures
(:func:`cotograsp_gym.hands.figures.zone_colour`).

Used by ``CoToGraspEnv.render()`` and the grasp gallery (``benchmarks/reporting/gallery.py``).
MuJoCo picks its OpenGL back-end when it is imported: on a headless machine set
``MUJOCO_GL=egl`` before starting Python.

The renderer draws a copy of the scene's model (the physics model is never changed), with a
brighter headlight, near-black hand geoms in dark grey and the object's geoms in a
half-transparent clay colour (no material);
the background (the hand asset's green skybox, or black) is painted light grey from a
segmentation pass. Zones are drawn as small spheres at the dense handprint
points of the achieved zones that lie within :data:`ZONE_MARK_DISTANCE_M` of the object
surface at the rendered state (at most :data:`MARKS_PER_ZONE` per zone, every k-th point,
so the image is deterministic).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterable

import mujoco
import numpy as np
from numpy.typing import NDArray

from cotograsp_gym.hands.handprint import Handprint
from cotograsp_gym.hands.spec import HandSpec
from cotograsp_gym.sim.contacts import CONTACT_DISTANCE_M, handprint_in_object_frame
from cotograsp_gym.sim.scene import GraspScene

HEIGHT_PX, WIDTH_PX = 480, 640  # the env's rgb_array frame (tests/test_render.py)
BACKGROUND_RGB = (232, 232, 232)  # ours: neutral light grey, not the Shadow asset's green skybox
# ours: a brighter headlight than the hand assets' (MuJoCo default 0.1 ambient, 0.4 diffuse)
# so that a dark hand (Allegro's black links) shows its shape
HEADLIGHT_AMBIENT = (0.35, 0.35, 0.35)
HEADLIGHT_DIFFUSE = (0.6, 0.6, 0.6)
DARK_RGB_MAX = 0.25  # ours: every channel at or below this is near-black (Allegro: 0.2)
DARK_GEOM_RGB = (0.42, 0.42, 0.45)  # ours: what near-black hand geoms are drawn as
OBJECT_RGBA = (0.80, 0.62, 0.45, 0.45)  # ours: clay, see-through so that contacts show
# ours: a point that touched during the hold may sit a little off the surface once settled
ZONE_MARK_DISTANCE_M = 2.0 * CONTACT_DISTANCE_M
MARKS_PER_ZONE = 80  # ours: enough to show a zone's patch, few enough to stay fast
MARK_RADIUS_M = 0.0022  # ours: about the dense handprint's point spacing
# ours: the view direction, in the palm's (normal, radial) plane: 50 deg from the palm
# normal towards the thumb side, 20 deg up along the fingers (the contact side, not the back)
VIEW_FROM_NORMAL_RAD = math.radians(50.0)
VIEW_ALONG_FINGERS_RAD = math.radians(20.0)
DISTANCE_PER_RADIUS = 2.2  # ours: camera distance = this x object bounding radius + margin
DISTANCE_MARGIN_M = 0.12  # ours: room for the hand around the object


def _quat_to_matrix(quat: NDArray[np.float64]) -> NDArray[np.float64]:
    matrix = np.zeros(9)
    mujoco.mju_quat2Mat(matrix, np.asarray(quat, dtype=np.float64))
    return matrix.reshape(3, 3)


def view_direction(hand: HandSpec, palm_rotation: NDArray[np.float64]) -> NDArray[np.float64]:
    """(3,) unit vector from the look-at point towards the camera, world frame: between the
    palm normal and the hand's radial (thumb) side, tilted along the fingers.

    Args:
        hand: the hand (palm normal and finger axis, palm frame).
        palm_rotation: (3, 3) palm orientation in the world.
    """
    normal = palm_rotation @ hand.palm_normal
    fingers = palm_rotation @ hand.finger_axis
    radial = np.cross(fingers, normal)  # the hand figures' "radial side (thumb)" view axis
    side = math.cos(VIEW_FROM_NORMAL_RAD) * normal + math.sin(VIEW_FROM_NORMAL_RAD) * radial
    direction = math.cos(VIEW_ALONG_FINGERS_RAD) * side + math.sin(VIEW_ALONG_FINGERS_RAD) * fingers
    return direction / np.linalg.norm(direction)


def zone_marks(
    scene: GraspScene, data: mujoco.MjData, obj, handprint: Handprint, zones: Iterable[int]
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """World positions (K, 3) and zones (K,) of the handprint points to mark: points of
    ``zones`` within :data:`ZONE_MARK_DISTANCE_M` of the object at ``data`` (kinematics
    current), at most :data:`MARKS_PER_ZONE` per zone."""
    wanted = sorted({int(z) for z in zones if int(z) > 0})
    if not wanted:
        return np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
    chosen = np.flatnonzero(np.isin(handprint.zone, wanted))
    points, _ = handprint_in_object_frame(scene, data, handprint)
    points = points[chosen]
    near = obj.signed_distance_m(points) <= ZONE_MARK_DISTANCE_M
    chosen, points = chosen[near], points[near]
    keep = []
    for zone in wanted:
        rows = np.flatnonzero(handprint.zone[chosen] == zone)
        step = max(1, math.ceil(len(rows) / MARKS_PER_ZONE))
        keep.extend(rows[::step].tolist())
    keep = np.asarray(sorted(keep), dtype=np.int64)
    rotation = data.xmat[scene.object_body].reshape(3, 3)
    world = points[keep] @ rotation.T + data.xpos[scene.object_body]
    return world, handprint.zone[chosen[keep]].astype(np.int64)


class GraspRenderer:
    """Renders states of one scene's model (see the module docstring).

    Args:
        model: the scene's compiled model (copied; the copy is restyled).
        scene: the scene (object body, hand bodies).
        height, width: image size (pixels).
    """

    def __init__(self, model: mujoco.MjModel, scene: GraspScene, height: int = HEIGHT_PX, width: int = WIDTH_PX):
        self.source = model
        self.scene = scene
        self.model = copy.deepcopy(model)
        self._restyle()
        try:
            self._renderer = mujoco.Renderer(self.model, height=height, width=width)
        except Exception as error:  # GL back-end missing: say how to get one
            raise RuntimeError(
                "rendering needs an OpenGL back-end; on a headless machine set "
                f"MUJOCO_GL=egl before starting Python ({error})"
            ) from error

    def _restyle(self) -> None:
        model = self.model
        model.vis.headlight.ambient[:] = HEADLIGHT_AMBIENT
        model.vis.headlight.diffuse[:] = HEADLIGHT_DIFFUSE
        on_object = model.geom_bodyid == self.scene.object_body
        model.geom_matid[on_object] = -1
        model.geom_rgba[on_object] = OBJECT_RGBA
        # Near-black geoms without a material (Allegro's links) become dark grey: their shape
        # is lost against black shadows otherwise.
        dark = (~on_object) & (model.geom_matid < 0) & (model.geom_rgba[:, :3].max(axis=1) <= DARK_RGB_MAX)
        model.geom_rgba[dark, :3] = DARK_GEOM_RGB

    def render(
        self,
        data: mujoco.MjData,
        hand: HandSpec,
        handprint: Handprint,
        obj,
        zones: Iterable[int],
        palm_rotation: NDArray[np.float64] | None = None,
    ) -> NDArray[np.uint8]:
        """(H, W, 3) uint8 image of ``data`` (a state of the source model, kinematics current).

        Args:
            data: the state to draw.
            hand: the hand.
            handprint: its dense handprint (zone marks).
            obj: the object (:class:`cotograsp_gym.objects.spec.ObjectSpec`).
            zones: the achieved zones to colour.
            palm_rotation: (3, 3) palm orientation (default: the mocap body's).
        """
        if palm_rotation is None:
            palm_rotation = _quat_to_matrix(data.mocap_quat[0])
        marks, mark_zones = zone_marks(self.scene, data, obj, handprint, zones)
        object_centre = data.xpos[self.scene.object_body].copy()
        lookat = object_centre if len(marks) == 0 else 0.5 * (object_centre + marks.mean(axis=0))
        direction = view_direction(hand, np.asarray(palm_rotation, dtype=np.float64))
        camera = mujoco.MjvCamera()
        camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        camera.lookat[:] = lookat
        camera.distance = DISTANCE_PER_RADIUS * float(obj.bounding_radius_m) + DISTANCE_MARGIN_M
        forward = -direction
        camera.azimuth = math.degrees(math.atan2(forward[1], forward[0]))
        camera.elevation = math.degrees(math.asin(float(np.clip(forward[2], -1.0, 1.0))))
        options = mujoco.MjvOption()
        options.flags[mujoco.mjtVisFlag.mjVIS_TENDON] = False
        options.geomgroup[:] = 1
        self._renderer.update_scene(data, camera=camera, scene_option=options)
        scene = self._renderer.scene
        from cotograsp_gym.hands.figures import zone_colour

        colours = {int(z): np.asarray(zone_colour(int(z)), dtype=np.float32) for z in np.unique(mark_zones)}
        for position, zone in zip(marks, mark_zones):
            if scene.ngeom >= scene.maxgeom:
                break
            mujoco.mjv_initGeom(
                scene.geoms[scene.ngeom],
                mujoco.mjtGeom.mjGEOM_SPHERE,
                np.array([MARK_RADIUS_M, 0.0, 0.0]),
                position.astype(np.float64),
                np.eye(3).ravel(),
                colours[int(zone)],
            )
            mark = scene.geoms[scene.ngeom]
            mark.objtype, mark.objid = mujoco.mjtObj.mjOBJ_SITE, 0  # foreground in the
            mark.segid = scene.ngeom  # segmentation pass below (mjv_updateScene's numbering)
            scene.ngeom += 1
        image = self._renderer.render()
        # The background (skybox, or black where a model has none) becomes neutral grey:
        # pixels the segmentation pass finds no object at.
        self._renderer.enable_segmentation_rendering()
        try:
            segmentation = self._renderer.render()
        finally:
            self._renderer.disable_segmentation_rendering()
        image[segmentation[..., 0] < 0] = BACKGROUND_RGB
        return image

    def close(self) -> None:
        self._renderer.close()


def state_data(model: mujoco.MjModel, state: NDArray[np.float64], mocap_pose: NDArray[np.float64], spec) -> mujoco.MjData:
    """A fresh MjData at a saved ``state`` (``spec``: its mjtState) with the mocap pose (7,)
    (position, quaternion), kinematics computed."""
    data = mujoco.MjData(model)
    mujoco.mj_setState(model, data, state, spec)
    data.mocap_pos[0], data.mocap_quat[0] = mocap_pose[:3], mocap_pose[3:]
    mujoco.mj_forward(model, data)
    return data
