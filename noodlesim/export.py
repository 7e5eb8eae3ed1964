"""Exports for other tools (trimesh): a pile snapshot as meshes (GLB), an RGB-D frame as a point cloud (PLY).

World frame, metres. Strips are one oriented box per rod segment, from the rods' material frames
(width along the section's first axis, thickness along the second), coloured as rendered; the bin and
the gripper are their visible geoms (boxes, cylinders, capsules, spheres, ellipsoids and meshes).
"""

from __future__ import annotations

from pathlib import Path
from typing import cast

from noodlesim.episode import static_strips
from noodlesim.rendering import RgbdFrame
from noodlesim.scene import GRIPPER_PREFIX, STRIP_COLOURS, Scene

import mujoco
import numpy as np
import trimesh

# Gripper visual geoms are in group 2; group 3 holds its collision geoms (assets/gripper6/gripper6.xml).
_GRIPPER_VISUAL_GROUP = 2


def _pose(pos: np.ndarray, mat: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = np.asarray(mat).reshape(3, 3)
    t[:3, 3] = pos
    return t


def _geom_mesh(model: mujoco.MjModel, data: mujoco.MjData, g: int) -> trimesh.Trimesh | None:
    kind, size = model.geom_type[g], model.geom_size[g]
    t = mujoco.mjtGeom
    if kind == t.mjGEOM_BOX:
        mesh = trimesh.creation.box(extents=2 * size)
    elif kind == t.mjGEOM_SPHERE:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    elif kind == t.mjGEOM_CAPSULE:
        mesh = trimesh.creation.capsule(height=2 * size[1], radius=size[0])
    elif kind == t.mjGEOM_CYLINDER:
        mesh = trimesh.creation.cylinder(radius=size[0], height=2 * size[1])
    elif kind == t.mjGEOM_ELLIPSOID:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        mesh.apply_scale(size)
    elif kind == t.mjGEOM_MESH:
        m = model.geom_dataid[g]
        v0, nv = model.mesh_vertadr[m], model.mesh_vertnum[m]
        f0, nf = model.mesh_faceadr[m], model.mesh_facenum[m]
        mesh = trimesh.Trimesh(
            model.mesh_vert[v0 : v0 + nv].copy(), model.mesh_face[f0 : f0 + nf].copy(), process=False
        )
    else:
        return None  # planes and height fields have no finite mesh
    mesh.apply_transform(_pose(data.geom_xpos[g], data.geom_xmat[g]))
    mesh.visual.face_colors = (np.clip(model.geom_rgba[g], 0, 1) * 255).astype(np.uint8)
    return mesh


def strip_meshes(scene: Scene, data: mujoco.MjData) -> list[trimesh.Trimesh]:
    """One mesh per strip: a box per segment, along the rod's material frame."""
    strip = scene.config.strip
    assert scene.strip_ids is not None  # set by Scene.__post_init__
    out = []
    for static in static_strips(scene, data, np.arange(len(scene.strip_ids))):
        boxes = []
        for centre, frame, length in zip(static.centres, static.frames, static.lengths):
            box = trimesh.creation.box(extents=[length, strip.width_m, strip.thickness_m])
            box.apply_transform(_pose(centre, frame))
            boxes.append(box)
        # concatenate is annotated as returning a Geometry; for a list of Trimesh boxes it is a Trimesh
        mesh = cast(trimesh.Trimesh, trimesh.util.concatenate(boxes))
        # visual is typed ColorVisuals | TextureVisuals | None; boxes without textures get ColorVisuals
        mesh.visual.face_colors = (  # type: ignore[union-attr]
            np.array(STRIP_COLOURS[static.index % len(STRIP_COLOURS)]) * 255
        ).astype(np.uint8)
        out.append(mesh)
    return out


def scene_meshes(scene: Scene, data: mujoco.MjData, gripper: bool = True) -> trimesh.Scene:
    """The pile (one node per strip, ``strip{i:03d}``), the bin and, optionally, the gripper's visual geoms."""
    m = scene.model
    mujoco.mj_forward(m, data)  # geom poses of the state as it is
    out = trimesh.Scene()
    assert scene.strip_ids is not None  # set by Scene.__post_init__
    for index, strip_mesh in zip(scene.strip_ids, strip_meshes(scene, data)):
        out.add_geometry(strip_mesh, node_name=f"strip{int(index):03d}", geom_name=f"strip{int(index):03d}")
    for g in range(m.ngeom):
        body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[g]) or ""
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"{body}/geom{g}"
        is_bin = body == "bin" and name.startswith("bin_")
        is_gripper = gripper and body.startswith(GRIPPER_PREFIX) and m.geom_group[g] == _GRIPPER_VISUAL_GROUP
        if is_bin or is_gripper:
            mesh = _geom_mesh(m, data, g)
            if mesh is not None:
                out.add_geometry(mesh, node_name=name, geom_name=name)
    return out


def export_glb(scene: Scene, data: mujoco.MjData, path: str | Path, gripper: bool = True) -> Path:
    """Writes :func:`scene_meshes` of the state in ``data`` as a GLB file (world frame, m), creating its
    folder; returns ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    scene_meshes(scene, data, gripper).export(str(path), file_type="glb")
    return path


def point_cloud(frame: RgbdFrame, max_depth_m: float | None = None) -> trimesh.PointCloud:
    """Every pixel with a surface (depth below ``max_depth_m``; default: everything nearer than the far
    plane) as a world-frame point coloured by its RGB."""
    h, w = frame.depth_m.shape
    v, u = np.mgrid[0:h, 0:w]
    depth = frame.depth_m.reshape(-1).astype(np.float64)
    limit = max_depth_m if max_depth_m is not None else 0.99 * float(depth.max())
    keep = depth < limit
    uv = np.stack([u.reshape(-1), v.reshape(-1)], axis=1)[keep]
    points = frame.camera.unproject(uv, depth[keep])
    colours = np.concatenate([frame.rgb.reshape(-1, 3)[keep], np.full((int(keep.sum()), 1), 255, np.uint8)], axis=1)
    return trimesh.PointCloud(points, colors=colours)


def export_ply(frame: RgbdFrame, path: str | Path, max_depth_m: float | None = None) -> Path:
    """Writes :func:`point_cloud` of ``frame`` as a PLY file (world frame, m, RGBA colours), creating its
    folder; returns ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    point_cloud(frame, max_depth_m).export(str(path), file_type="ply")
    return path
