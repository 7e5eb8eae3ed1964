"""The assets/ folder, Menagerie style, and its agreement with the configs.

Every model folder ships ``<model>.xml`` (the file its ``scene.xml`` includes), ``scene.xml``,
``README.md``, ``LICENSE`` and ``CHANGELOG.md``; every scene compiles and steps 1 s under random
control with no MuJoCo warning. The strip and the bin hold the default scene's values, which
``noodlesim.scene`` writes over from the config when it composes a scene.
"""

import dataclasses
import re
import xml.etree.ElementTree as ET
from pathlib import Path

from noodlesim import assets
from noodlesim.config import DEFAULT_SCENE, scene_preset
from noodlesim.pile import mujoco_warnings
from noodlesim.scene import STRIP_COLOURS, build_scene, strip_mjcf

import mujoco
import numpy as np
import pytest

MODEL_DIRS = sorted(d for d in assets.ASSETS_DIR.iterdir() if d.is_dir() and not d.name.startswith("."))
REQUIRED_FILES = ("scene.xml", "README.md", "LICENSE", "CHANGELOG.md")
# "## 0.4.0 (2026-12-16)" or "## 0.4.0 (2026-12-16): what changed"
CHANGELOG_ENTRY = re.compile(r"^## (\d+)\.(\d+)\.(\d+) \((\d{4}-\d{2}-\d{2})\)(: .+)?$")


def _ids(d: Path) -> str:
    return d.name


def model_xml(model_dir: Path) -> Path:
    """The model file of a folder: the one file its scene.xml includes, from the same folder."""
    includes = [e.get("file", "") for e in ET.parse(model_dir / "scene.xml").getroot().iter("include")]
    assert len(includes) == 1, f"{model_dir.name}/scene.xml: includes {includes}, expected its one model file"
    assert Path(includes[0]).name == includes[0], (
        f"{model_dir.name}/scene.xml includes {includes[0]!r}: a model folder is self-contained"
    )
    return model_dir / includes[0]


def test_model_folders_found():
    assert {"gripper6", "rubber_bands", "bin"} <= {d.name for d in MODEL_DIRS}


@pytest.mark.parametrize("model_dir", MODEL_DIRS, ids=_ids)
def test_folder_ships_model_scene_readme_license_and_changelog(model_dir: Path):
    missing = [name for name in REQUIRED_FILES if not (model_dir / name).is_file()]
    assert not missing, f"{model_dir.name}/: missing {', '.join(missing)}"
    assert model_xml(model_dir).is_file(), f"{model_xml(model_dir)} (included by scene.xml) is missing"
    assert "License" in (model_dir / "LICENSE").read_text(), f"{model_dir.name}/LICENSE: no licence text"


@pytest.mark.parametrize("model_dir", MODEL_DIRS, ids=_ids)
def test_changelog_has_dated_entries_newest_first(model_dir: Path):
    lines = (model_dir / "CHANGELOG.md").read_text().splitlines()
    assert lines[0] == f"# Changelog: {model_dir.name}", f"{model_dir.name}/CHANGELOG.md: first line {lines[0]!r}"
    headings = [(i, CHANGELOG_ENTRY.match(line)) for i, line in enumerate(lines) if line.startswith("## ")]
    bad = [lines[i] for i, m in headings if m is None]
    assert not bad, f"{model_dir.name}/CHANGELOG.md: headings not '## X.Y.Z (YYYY-MM-DD)': {bad}"
    assert headings, f"{model_dir.name}/CHANGELOG.md: no entry"
    for i, _ in headings:
        assert i + 1 < len(lines) and lines[i + 1].startswith("- "), (
            f"{model_dir.name}/CHANGELOG.md: entry {lines[i]!r} lists no change"
        )
    versions = [tuple(int(m.group(k)) for k in (1, 2, 3)) for _, m in headings if m]
    dates = [m.group(4) for _, m in headings if m]
    assert versions == sorted(versions, reverse=True) and len(set(versions)) == len(versions), (
        f"{model_dir.name}/CHANGELOG.md: versions not newest first: {versions}"
    )
    assert dates == sorted(dates, reverse=True), f"{model_dir.name}/CHANGELOG.md: dates not newest first: {dates}"


@pytest.mark.parametrize("model_dir", MODEL_DIRS, ids=_ids)
def test_readme_is_titled_by_its_folder_and_names_every_file(model_dir: Path):
    text = (model_dir / "README.md").read_text()
    assert text.startswith(f"# {model_dir.name}: "), f"{model_dir.name}/README.md: title {text.splitlines()[0]!r}"
    files = sorted(p.name for p in model_dir.iterdir() if p.is_file() and p.name not in REQUIRED_FILES[1:])
    unnamed = [name for name in files if f"`{name}`" not in text]
    assert not unnamed, f"{model_dir.name}/README.md does not describe {', '.join(unnamed)}"


@pytest.mark.parametrize("model_dir", MODEL_DIRS, ids=_ids)
def test_model_file_loads_on_its_own(model_dir: Path):
    model = mujoco.MjModel.from_xml_path(str(model_xml(model_dir)))
    assert model.nbody > 1


@pytest.mark.parametrize("model_dir", MODEL_DIRS, ids=_ids)
def test_scene_steps_one_second_without_warnings(model_dir: Path):
    model = mujoco.MjModel.from_xml_path(str(model_dir / "scene.xml"))
    data = mujoco.MjData(model)
    if model.nkey:
        mujoco.mj_resetDataKeyframe(model, data, 0)
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    steps = int(round(1.0 / model.opt.timestep))
    assert steps >= 200
    for step in range(steps):
        if model.nu and step % 25 == 0:
            data.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(model, data)
    assert data.time == pytest.approx(1.0, abs=model.opt.timestep)
    assert np.all(np.isfinite(data.qpos))
    assert mujoco_warnings(data) == {}


def _gripper():
    model = mujoco.MjModel.from_xml_path(str(assets.ASSETS_DIR / "gripper6" / "scene.xml"))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    return model, data


def _run(model, data, seconds, ctrl):
    data.ctrl[:] = ctrl
    for _ in range(int(round(seconds / model.opt.timestep))):
        mujoco.mj_step(model, data)


def test_gripper_stage_reads_tcp_and_width_is_in_mm():
    model, data = _gripper()
    _run(model, data, 1.5, [0.03, -0.02, 0.30, 50.0])
    mujoco.mj_forward(model, data)
    tcp = data.site("tcp").xpos
    np.testing.assert_allclose(tcp, [0.03, -0.02, 0.30], atol=1e-3)
    np.testing.assert_allclose(data.qpos[:3], tcp, atol=1e-9)
    assert data.sensor("width_mm").data[0] == pytest.approx(50.0, abs=0.5)
    # The six fingertips lie on a circle of the commanded diameter around the tcp axis (fingers are
    # 6 mm thick: the tips' sites sit on the inner faces).
    tips = np.array([data.site(f"fingertip_{k}").xpos for k in range(6)])
    radii = np.linalg.norm(tips[:, :2] - tcp[:2], axis=1)
    np.testing.assert_allclose(radii, 0.025, atol=5e-4)


@pytest.mark.parametrize("width_mm", [20.0, 30.0, 80.0])
def test_gripper_covers_paper_widths(width_mm):
    model, data = _gripper()
    _run(model, data, 1.0, [0.0, 0.0, 0.30, width_mm])
    assert data.sensor("width_mm").data[0] == pytest.approx(width_mm, abs=0.5)


def test_gripper_lifts_block_and_load_matches_payload():
    """The z-stage force and the wrist F/T both read the 40 g block's weight once it is lifted."""
    model, data = _gripper()
    _run(model, data, 1.0, [0, 0, 0.25, 80])
    empty_stage = data.sensor("stage_z_force").data[0]
    empty_wrist = data.sensor("wrist_force").data[2]
    _run(model, data, 1.0, [0, 0, 0.005, 80])
    _run(model, data, 1.0, [0, 0, 0.005, 20])
    _run(model, data, 2.0, [0, 0, 0.15, 20])
    assert data.body("block").xpos[2] > 0.12
    g = -model.opt.gravity[2]
    payload_kg = 0.04
    assert (data.sensor("stage_z_force").data[0] - empty_stage) / g == pytest.approx(payload_kg, abs=1e-3)
    assert (data.sensor("wrist_force").data[2] - empty_wrist) / g == pytest.approx(payload_kg, abs=1e-3)


def test_gripper_finger_visual_and_collision_geoms_coincide():
    """gripper6.xml writes the pad and hook sizes once per role (visual, collision): they must agree."""
    model = mujoco.MjModel.from_xml_path(str(assets.GRIPPER_XML))
    for k in range(6):
        geoms = np.flatnonzero(model.geom_bodyid == model.body(f"finger_{k}").id)
        boxes = {
            group: sorted(
                (model.geom_size[g].tolist(), model.geom_pos[g].tolist()) for g in geoms if model.geom_group[g] == group
            )
            for group in (2, 3)  # visual, collision
        }
        assert len(boxes[3]) == 2 and boxes[2] == boxes[3], f"finger_{k}: visual {boxes[2]}, collision {boxes[3]}"


# ------------------------------------------------------------------ the assets against the configs
# Where each value that noodlesim.scene.strip_mjcf writes into rubber_band.xml comes from.
STRIP_FIELDS = {
    ("flexcomp", "count"): "strip.segments",
    ("flexcomp", "spacing"): "strip.length_m / strip.segments",
    ("flexcomp", "mass"): "strip.mass_kg (length_m x width_m x thickness_m x density_kg_m3)",
    ("flexcomp", "radius"): "strip.collision_radius_m",
    ("flexcomp", "rgba"): "noodlesim.scene.STRIP_COLOURS[0]",
    ("elasticity", "young"): "strip.young_pa",
    ("elasticity", "poisson"): "strip.poisson",
    ("elasticity", "damping"): "strip.damping_s",
    ("elasticity", "section"): "strip.section",
    ("elasticity", "sectionsize"): "strip.width_m / 2, strip.thickness_m / 2",
    ("edge", "solref"): "strip.edge_solref_timeconst_s",
    ("contact", "solref"): "physics.contact_solref_timeconst_s",
    ("contact", "condim"): "strip.section (box: 3, circle: 6)",
    ("contact", "friction"): "strip.friction",
}
# Where the strip is, not what it is: a composed scene places each strip with a frame.
PLACEMENT = {("flexcomp", "pos")}


def _flexcomp_attributes(root: ET.Element) -> dict[tuple[str, str], str]:
    """{(element, attribute): value} of the strip's <flexcomp> and its child elements."""
    flexcomp = root.find("./worldbody/flexcomp")
    assert flexcomp is not None
    out = {("flexcomp", k): v for k, v in flexcomp.attrib.items()}
    for child in flexcomp:
        out.update({(child.tag, k): v for k, v in child.attrib.items()})
    return out


def _same(a: str | None, b: str | None) -> bool:
    """Equal MJCF attribute values: numbers within 1e-6 relative (the XML writes short decimals)."""
    if a is None or b is None:
        return a is b
    try:
        x, y = np.array(a.split(), dtype=float), np.array(b.split(), dtype=float)
    except ValueError:
        return a == b
    return x.shape == y.shape and bool(np.allclose(x, y, rtol=1e-6, atol=0.0))


def test_rubber_band_xml_is_the_default_scene_strip():
    """rubber_band.xml, opened on its own, shows the strip of the default scene (straight: the scene's
    rest curl is compiled into the composed model by noodlesim.scene, not written in the asset)."""
    config = scene_preset(DEFAULT_SCENE)
    composed = strip_mjcf(config.strip, config.physics.contact_solref_timeconst_s, STRIP_COLOURS[0])
    written = _flexcomp_attributes(ET.fromstring(composed))
    asset = _flexcomp_attributes(ET.parse(assets.RUBBER_BAND_XML).getroot())
    mismatches = [
        f"{STRIP_FIELDS.get(key, 'not from the config')}: rubber_band.xml <{key[0]} {key[1]}={asset.get(key)!r}>, "
        f"scene {DEFAULT_SCENE} writes {written.get(key)!r}"
        for key in sorted(set(written) | set(asset))
        if key not in PLACEMENT and not _same(asset.get(key), written.get(key))
    ]
    assert not mismatches, "rubber_band.xml disagrees with the default scene:\n  " + "\n  ".join(mismatches)
    # The table above is what strip_mjcf overrides; the comparison covers it only if all of it is written.
    assert set(STRIP_FIELDS) <= set(written), sorted(set(STRIP_FIELDS) - set(written))


def test_rubber_band_xml_options_are_the_default_scene_physics():
    """strip_mjcf drops the asset's <option>; a composed scene takes its options from PhysicsConfig."""
    fields = {
        "timestep": "physics.timestep_s",
        "solver": "physics.solver",
        "tolerance": "physics.tolerance",
        "iterations": "physics.iterations",
    }
    alone = mujoco.MjModel.from_xml_path(str(assets.RUBBER_BAND_XML)).opt
    scene = build_scene(dataclasses.replace(scene_preset(DEFAULT_SCENE), strips=1, with_gripper=False)).model.opt
    mismatches = []
    for name in sorted(n for n in dir(alone) if not n.startswith("_")):
        a, b = getattr(alone, name), getattr(scene, name)
        if callable(a) or np.array_equal(a, b):
            continue
        mismatches.append(f"{fields.get(name, 'noodlesim.scene._set_options')}: rubber_band.xml {name}={a}, scene {b}")
    assert not mismatches, "rubber_band.xml <option> disagrees with the default scene:\n  " + "\n  ".join(mismatches)


def test_bin_xml_is_the_default_scene_bin():
    """bin.xml holds the geoms that noodlesim.scene sizes from BinConfig, at the default scene's sizes."""
    alone = mujoco.MjModel.from_xml_path(str(assets.BIN_XML))
    scene = build_scene(dataclasses.replace(scene_preset(DEFAULT_SCENE), strips=1, with_gripper=False)).model
    mismatches = []
    for side in ("floor", "wall_px", "wall_nx", "wall_py", "wall_ny"):
        a, b = alone.geom(f"bin_{side}"), scene.geom(f"bin_{side}")
        for attr in ("size", "pos"):
            if not np.allclose(getattr(a, attr), getattr(b, attr), rtol=0.0, atol=1e-12):
                mismatches.append(f"bin_{side} {attr}: bin.xml {getattr(a, attr)}, scene {getattr(b, attr)}")
    assert not mismatches, (
        "bin.xml disagrees with the default scene's bin (inner_length_m, inner_width_m, wall_height_m, "
        "wall_thickness_m):\n  " + "\n  ".join(mismatches)
    )
