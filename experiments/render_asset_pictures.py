"""Renders the pictures shown in assets/*/README.md and the README (headless, one frame each).

    python experiments/render_asset_pictures.py

gripper6.png (the gripper over its test block), rubber_bands.png (a settled pile of the default scene)
and held_bundle.png (the default scene's ``side`` camera at the end of a grasp's hold: the camera that
``noodlesim replay --video`` films with).
"""

from __future__ import annotations

import noodlesim  # noqa: F401  (headless GL)
from noodlesim import assets, snapshot
from noodlesim.action import Action
from noodlesim.config import DEFAULT_SCENE, PileConfig, scene_preset
from noodlesim.episode import Episode, FinalState
from noodlesim.pile import make_pile

import mujoco
from PIL import Image


def _render(model, data, lookat, distance, azimuth, elevation, size=(640, 480)):
    cam = mujoco.MjvCamera()
    cam.lookat[:] = lookat
    cam.distance, cam.azimuth, cam.elevation = distance, azimuth, elevation
    with mujoco.Renderer(model, size[1], size[0]) as r:
        r.update_scene(data, cam)
        return r.render()


def gripper_picture() -> None:
    """Writes gripper6.png: the gripper's scene from its first keyframe, 1,000 steps under a fixed control."""
    model = mujoco.MjModel.from_xml_path(str(assets.ASSETS_DIR / "gripper6" / "scene.xml"))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    data.ctrl[:] = [0.0, 0.0, 0.12, 60.0]
    for _ in range(1000):
        mujoco.mj_step(model, data)
    img = _render(model, data, [0, 0, 0.12], 0.45, 135, -20)
    Image.fromarray(img).save(assets.ASSETS_DIR / "gripper6" / "gripper6.png")


def rubber_bands_pictures() -> None:
    """Writes rubber_bands.png (a settled pile of the default scene, seed 1) and held_bundle.png (the ``side``
    camera at the end of the hold of a 70 mm / 35 mm grasp at the bin centre); prints what it holds."""
    pile = make_pile(scene_preset(DEFAULT_SCENE), PileConfig(seed=1), progress=False)
    img = _render(pile.scene.model, pile.data, [0, 0, 0.0], 0.42, 120, -45)
    Image.fromarray(img).save(assets.ASSETS_DIR / "rubber_bands" / "rubber_bands.png")
    final = FinalState()
    with Episode(snapshot.capture(pile.scene, pile.data, pile.pile_config)) as ep:
        result = ep.run(Action(x_m=0.0, y_m=0.0, width_mm=70.0, depth_m=0.035), keep_images=False, recorder=final)
    assert final.scene is not None and final.data is not None
    with mujoco.Renderer(final.scene.model, 480, 640) as r:
        r.update_scene(final.data, camera="side")
        Image.fromarray(r.render()).save(assets.ASSETS_DIR / "rubber_bands" / "held_bundle.png")
    print(f"held bundle: {result.lifted_mass_g:.1f} g clear, {result.n_dangling} strips dangling")


if __name__ == "__main__":
    gripper_picture()
    rubber_bands_pictures()
    print(
        "wrote",
        assets.ASSETS_DIR / "gripper6" / "gripper6.png",
        assets.ASSETS_DIR / "rubber_bands" / "rubber_bands.png",
        assets.ASSETS_DIR / "rubber_bands" / "held_bundle.png",
    )
