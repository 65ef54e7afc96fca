"""MjSpec body assembly: an object as a free MuJoCo body (:func:`add_object_body`)."""

from __future__ import annotations

import mujoco

from cotograsp_gym.objects.spec import OBJECT_RGBA, MeshObjectSpec, MeshPiece, ObjectSpec


def add_object_body(
    spec: mujoco.MjSpec, obj: ObjectSpec, name: str, mass_kg: float
) -> mujoco.MjsBody:
    """Add ``obj`` as a free body at the origin with one geom per piece and total ``mass_kg``.

    Primitive pieces: piece masses proportional to piece volume (uniform density).
    Mesh objects: one mesh asset and one mesh geom per convex piece (MuJoCo collides each
    as its convex hull), and the body's inertia given explicitly from the watertight mesh
    (uniform density; centre of mass ``obj.com_m``), so overlapping pieces do not count
    twice and the mass is exactly ``mass_kg``.
    """
    body = spec.worldbody.add_body(name=name)
    body.add_freejoint(name=f"{name}_free")
    if isinstance(obj, MeshObjectSpec):
        inertia = mass_kg * obj.inertia_per_kg_m2
        body.explicitinertial = True
        body.mass = mass_kg
        body.ipos = obj.com_m.tolist()
        body.fullinertia = [
            inertia[0, 0],
            inertia[1, 1],
            inertia[2, 2],
            inertia[0, 1],
            inertia[0, 2],
            inertia[1, 2],
        ]
    volume = obj.volume_m3
    for i, piece in enumerate(obj.pieces):
        if isinstance(piece, MeshPiece):
            mesh_name = f"{name}_piece{i}"
            spec.add_mesh(name=mesh_name, uservert=piece.vertices_m.ravel().tolist())
            body.add_geom(
                name=f"{name}_piece{i}",
                type=mujoco.mjtGeom.mjGEOM_MESH,
                meshname=mesh_name,
                rgba=list(OBJECT_RGBA),
            )
            continue
        body.add_geom(
            name=f"{name}_piece{i}",
            type=mujoco.mjtGeom(piece.mj_type),
            size=list(piece.mj_size),
            pos=list(piece.pos_m),
            quat=list(piece.quat),
            mass=mass_kg * piece.volume_m3() / volume,
            rgba=list(OBJECT_RGBA),
        )
    return body
