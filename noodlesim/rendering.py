"""Off-screen RGB-D from the calibrated top-down camera, and the paper's 50 x 50 RGB-D crop.

One render pass per frame (``mjr_render`` then one ``mjr_readPixels`` of colour and depth) with fast
settings (no MSAA, no shadows). Depth is metric: metres along the optical axis (not ray length).
The gripper's geom groups are hidden, as if the image were taken before the gripper moves in.

Camera conventions written into every output (:class:`CameraModel`):
- ``intrinsics``: OpenCV pinhole matrix K, pixel centres at integer coordinates, u right, v down.
- ``world_from_camera``: 4x4 pose of the OpenCV camera frame (x right, y down, z forward) in the world.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import noodlesim  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from noodlesim.config import CameraConfig
from noodlesim.scene import TOP_CAMERA_GEOMGROUPS

import cv2
import mujoco
import numpy as np


@dataclass(frozen=True)
class CameraModel:
    """Pinhole model of a rendered camera (metres, pixels)."""

    width_px: int
    height_px: int
    intrinsics: np.ndarray  # (3, 3) K
    world_from_camera: np.ndarray  # (4, 4), OpenCV camera axes

    def to_dict(self) -> dict:
        """JSON-ready: the sizes, ``intrinsics`` and ``world_from_camera`` as nested lists, and the conventions
        in words."""
        return {
            "width_px": self.width_px,
            "height_px": self.height_px,
            "intrinsics": self.intrinsics.tolist(),
            "world_from_camera": self.world_from_camera.tolist(),
            "convention": "OpenCV: u right, v down, pixel centres at integers; camera x right, y down, z forward",
            "depth": "metres along the optical axis",
        }

    def project(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Projects (n, 3) world points; returns (n, 2) pixel coordinates (u, v) and (n,) depth in m."""
        p = np.atleast_2d(np.asarray(points_world, dtype=np.float64))
        rot, pos = self.world_from_camera[:3, :3], self.world_from_camera[:3, 3]
        pc = (p - pos) @ rot  # camera-frame coordinates
        z = pc[:, 2]
        uv = (pc[:, :2] / z[:, None]) @ self.intrinsics[:2, :2].T + self.intrinsics[:2, 2]
        return uv, z

    def unproject(self, uv: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        """(n, 3) world points of pixels ``uv`` (n, 2) at depths ``depth_m`` (n,) along the optical axis."""
        uv = np.atleast_2d(np.asarray(uv, dtype=np.float64))
        z = np.asarray(depth_m, dtype=np.float64).reshape(-1)
        xy = np.linalg.solve(self.intrinsics[:2, :2], (uv - self.intrinsics[:2, 2]).T).T * z[:, None]
        pc = np.concatenate([xy, z[:, None]], axis=1)
        return pc @ self.world_from_camera[:3, :3].T + self.world_from_camera[:3, 3]


@dataclass(frozen=True)
class RgbdFrame:
    """One rendered view: colour, metric depth and the camera that saw them (row 0 the image's top)."""

    rgb: np.ndarray  # (H, W, 3) uint8
    depth_m: np.ndarray  # (H, W) float32, metres along the optical axis
    camera: CameraModel


def camera_model(model: mujoco.MjModel, data: mujoco.MjData, name: str, width_px: int, height_px: int) -> CameraModel:
    """The pinhole model of camera ``name`` at its pose in ``data`` (``cam_xpos``/``cam_xmat``, so after a
    forward pass) for a ``width_px`` x ``height_px`` image: square pixels, focal length from the camera's
    vertical field of view, principal point at the image centre. KeyError if the model has no such camera."""
    cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
    if cam_id < 0:
        raise KeyError(f"camera {name!r} not in the model")
    fovy = math.radians(float(model.cam_fovy[cam_id]))
    focal = 0.5 * height_px / math.tan(fovy / 2)
    k = np.array([[focal, 0.0, width_px / 2 - 0.5], [0.0, focal, height_px / 2 - 0.5], [0.0, 0.0, 1.0]])
    pose = np.eye(4)
    # MuJoCo camera axes (x right, y up, looking along -z) -> OpenCV (x right, y down, z forward).
    pose[:3, :3] = data.cam_xmat[cam_id].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
    pose[:3, 3] = data.cam_xpos[cam_id]
    return CameraModel(width_px, height_px, k, pose)


class RenderingError(RuntimeError):
    """No off-screen OpenGL context could be made; the message says what to do."""


def render_context(model: mujoco.MjModel, width_px: int, height_px: int) -> tuple[mujoco.GLContext, mujoco.MjrContext]:
    """A current off-screen OpenGL context and MuJoCo's render context on it, or a RenderingError that
    says how to get them.

    MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` once, when ``mujoco`` is first imported. A
    script that imports ``mujoco`` before ``noodlesim`` without ``MUJOCO_GL`` set gets the windowed
    default (GLFW), which fails on a headless machine.
    """
    try:
        gl = mujoco.GLContext(width_px, height_px)
        gl.make_current()
        return gl, mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
    except Exception as e:  # noqa: BLE001  (each backend fails with its own exception type)
        backend = os.environ.get("MUJOCO_GL", "")
        raise RenderingError(
            f"no off-screen OpenGL context ({type(e).__name__}: {' '.join(str(e).split())[:200]}). MuJoCo picks its "
            f"OpenGL backend when it is first imported (MUJOCO_GL is {backend or 'unset'} now). On a headless "
            "machine import noodlesim before mujoco (it selects EGL), or set MUJOCO_GL=egl (or osmesa) in the "
            "environment before Python starts; install.sh installs both libraries."
        ) from e


class RgbdCamera:
    """Renders RGB and metric depth from one named camera of a model, off screen.

    Holds an OpenGL context: create one per process and reuse it; call :meth:`close` when done.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        camera: CameraConfig | None = None,
        name: str = "top",
        hide_gripper: bool = True,
        width_px: int | None = None,
        height_px: int | None = None,
    ):
        cfg = camera or CameraConfig()
        self.model = model
        self.name = name
        self.width_px = width_px or cfg.width_px
        self.height_px = height_px or cfg.height_px
        if self.width_px > model.vis.global_.offwidth or self.height_px > model.vis.global_.offheight:
            raise ValueError(
                f"camera: {self.width_px}x{self.height_px} px exceeds the model's offscreen buffer "
                f"{model.vis.global_.offwidth}x{model.vis.global_.offheight}"
            )
        self._gl, self._con = render_context(model, self.width_px, self.height_px)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._scene = mujoco.MjvScene(model, maxgeom=max(1000, 4 * model.ngeom + 100))
        self._opt = mujoco.MjvOption()
        if hide_gripper:
            for g, on in enumerate(TOP_CAMERA_GEOMGROUPS):
                self._opt.geomgroup[g] = on
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._cam.fixedcamid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
        if self._cam.fixedcamid < 0:
            raise KeyError(f"camera {name!r} not in the model")
        self._viewport = mujoco.MjrRect(0, 0, self.width_px, self.height_px)
        self._rgb = np.zeros((self.height_px, self.width_px, 3), dtype=np.uint8)
        self._depth = np.zeros((self.height_px, self.width_px), dtype=np.float32)
        extent = model.stat.extent
        self._near = model.vis.map.znear * extent
        self._far = model.vis.map.zfar * extent

    def render(self, data: mujoco.MjData) -> RgbdFrame:
        """One pass: RGB (uint8) and depth (float32 m along the optical axis), top row first."""
        self._gl.make_current()
        mujoco.mjv_updateScene(self.model, data, self._opt, None, self._cam, mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        mujoco.mjr_render(self._viewport, self._scene, self._con)
        mujoco.mjr_readPixels(self._rgb, self._depth, self._viewport, self._con)
        # OpenGL's window-space depth z in [0, 1] back to the linear distance along the optical axis.
        near, far = self._near, self._far
        depth = near / (1.0 - self._depth.astype(np.float64) * (1.0 - near / far))
        return RgbdFrame(
            rgb=np.flipud(self._rgb).copy(),
            depth_m=np.flipud(depth).astype(np.float32),
            camera=camera_model(self.model, data, self.name, self.width_px, self.height_px),
        )

    def close(self) -> None:
        """Frees the OpenGL and MuJoCo render contexts; calling it again does nothing."""
        if self._gl is not None:
            self._con.free()
            self._gl.free()
            self._gl = None

    def __enter__(self) -> RgbdCamera:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def crop_rgbd(
    frame: RgbdFrame, x_m: float, y_m: float, camera: CameraConfig | None = None, plane_z_m: float = 0.0
) -> np.ndarray:
    """The paper's RGB-D crop centred on world (x, y): (crop_px, crop_px, 4) float32.

    Channels: R, G, B in [0, 1], then depth in metres. The crop covers ``crop_side_m`` at the plane
    z = ``plane_z_m`` (the bin floor) and is resampled by area averaging to ``crop_px``; beyond the
    image border the edge pixels are repeated. Row 0 is the image's top (world +y), column 0 its left
    (world -x).
    """
    cfg = camera or CameraConfig()
    uv, z = frame.camera.project(np.array([[x_m, y_m, plane_z_m]]))
    if z[0] <= 0:
        raise ValueError(f"(x, y) = ({x_m}, {y_m}) is behind the camera")
    side_px = cfg.crop_side_m * frame.camera.intrinsics[0, 0] / z[0]
    n = max(1, int(round(side_px)))
    u0 = int(round(uv[0, 0] - (n - 1) / 2))
    v0 = int(round(uv[0, 1] - (n - 1) / 2))
    rgbd = np.concatenate([frame.rgb.astype(np.float32) / 255.0, frame.depth_m[..., None]], axis=2)
    h, w = rgbd.shape[:2]
    pad = max(0, -u0, -v0, u0 + n - w, v0 + n - h)
    if pad:
        rgbd = cv2.copyMakeBorder(rgbd, pad, pad, pad, pad, cv2.BORDER_REPLICATE)
    patch = rgbd[v0 + pad : v0 + pad + n, u0 + pad : u0 + pad + n]
    if n != cfg.crop_px:
        patch = cv2.resize(patch, (cfg.crop_px, cfg.crop_px), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(patch, dtype=np.float32)


def depth_colormap(depth_m: np.ndarray, near_m: float | None = None, far_m: float | None = None) -> np.ndarray:
    """A depth image as an RGB uint8 colour map (turbo; near = red, far = blue)."""
    near = float(np.min(depth_m)) if near_m is None else near_m
    far = float(np.max(depth_m)) if far_m is None else far_m
    scaled = np.clip((far - depth_m) / max(far - near, 1e-9), 0.0, 1.0)
    bgr = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
