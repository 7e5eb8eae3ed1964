"""Renders the pictures shown in assets/*/README.md (headless, one frame each).

    python experiments/render_asset_pictures.py
"""

from __future__ import annotations

import noodlesim  # noqa: F401  (headless GL)

import mujoco
from PIL import Image

from noodlesim import assets
from noodlesim.config import PileConfig, SceneConfig
from noodlesim.pile import make_pile


def _render(model, data, lookat, distance, azimuth, elevation, size=(640, 480)):
    cam = mujoco.MjvCamera()
    cam.lookat[:] = lookat
    cam.distance, cam.azimuth, cam.elevation = distance, azimuth, elevation
    with mujoco.Renderer(model, size[1], size[0]) as r:
        r.update_scene(data, cam)
        return r.render()


def gripper_picture() -> None:
    model = mujoco.MjModel.from_xml_path(str(assets.ASSETS_DIR / "gripper6" / "scene.xml"))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    data.ctrl[:] = [0.0, 0.0, 0.12, 60.0]
    for _ in range(1000):
        mujoco.mj_step(model, data)
    img = _render(model, data, [0, 0, 0.12], 0.45, 135, -20)
    Image.fromarray(img).save(assets.ASSETS_DIR / "gripper6" / "gripper6.png")


def rubber_bands_picture() -> None:
    pile = make_pile(SceneConfig(strips=150), PileConfig(seed=1), progress=False)
    img = _render(pile.scene.model, pile.data, [0, 0, 0.0], 0.42, 120, -45)
    Image.fromarray(img).save(assets.ASSETS_DIR / "rubber_bands" / "rubber_bands.png")


if __name__ == "__main__":
    gripper_picture()
    rubber_bands_picture()
    print("wrote", assets.ASSETS_DIR / "gripper6" / "gripper6.png", assets.ASSETS_DIR / "rubber_bands" / "rubber_bands.png")
