import json

from noodlesim.cli import main

import click
import numpy as np
from click.testing import CliRunner
from PIL import Image, PngImagePlugin


def _run(*args):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


def test_pile_and_render_end_to_end(tmp_path):
    snap = tmp_path / "pile.npz"
    res = _run("pile", "--strips", "8", "--seed", "2", "--out", str(snap), "--no-progress")
    assert res.exit_code == 0, res.output
    assert "8 strips settled" in res.output
    png = tmp_path / "frame.png"
    res = _run("render", str(snap), "--out", str(png))
    assert res.exit_code == 0, res.output
    img = Image.open(png)
    assert isinstance(img, PngImagePlugin.PngImageFile)
    assert img.size == (640, 240)  # RGB and depth colour map side by side
    meta = json.loads(img.text["noodlesim"])
    assert np.array(meta["camera"]["intrinsics"]).shape == (3, 3)
    assert json.loads((tmp_path / "frame.json").read_text())["model_hash"] == meta["model_hash"]
    assert np.load(tmp_path / "frame.depth.npy").shape == (240, 320)
    assert meta["sensor_noise"]["preset"] == "none"
    # the same frame through a stereo sensor: about 0.8 mm of noise on the bin floor, 0.5 m away
    res = _run("render", str(snap), "--out", str(tmp_path / "noisy.png"), "--sensor-noise", "d435", "--noise-seed", "4")
    assert res.exit_code == 0, res.output
    exact, noisy = np.load(tmp_path / "frame.depth.npy"), np.load(tmp_path / "noisy.depth.npy")
    floor = np.abs(exact - 0.5) < 1e-4
    assert 5e-4 < float(np.std(noisy[floor] - exact[floor])) < 1.2e-3
    assert json.loads((tmp_path / "noisy.json").read_text())["sensor_noise"]["disparity_rms_px"] == 0.08
    res = _run("render", str(snap), "--out", str(tmp_path / "x.png"), "--sensor-noise", "kinect")
    assert res.exit_code == 2 and "'--sensor-noise'" in res.output and "d435-shadows" in res.output


def test_bad_values_name_the_option(tmp_path):
    out = str(tmp_path / "p.npz")
    res = _run("pile", "--strips", "-4", "--out", out)
    assert res.exit_code == 2 and "'--strips'" in res.output
    res = _run("pile", "--section", "hexagon", "--out", out)
    assert res.exit_code == 2 and "'--section'" in res.output and "box" in res.output
    res = _run("pile", "--segments", "99", "--out", out)
    assert res.exit_code == 2 and "--segments" in res.output and "[2, 40]" in res.output
    res = _run("pile", "--impratio", "10", "--out", out)  # the presets' cones are pyramidal
    assert res.exit_code == 2 and "'--impratio'" in res.output and "elliptic" in res.output
    res = _run("pile", "--friction-cone", "exact", "--out", out)
    assert res.exit_code == 2 and "'--friction-cone'" in res.output and "pyramidal" in res.output
    res = _run("render", str(tmp_path / "missing.npz"), "--out", str(tmp_path / "f.png"))
    assert res.exit_code == 2 and "does not exist" in res.output
    assert not (tmp_path / "p.npz").exists()
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"garbage")
    res = _run("render", str(corrupt), "--out", str(tmp_path / "f.png"))
    assert res.exit_code == 2 and "not a readable noodlesim snapshot" in res.output


def test_demo_writes_snapshot_frame_and_summary(tmp_path):
    res = _run("demo", "--out", str(tmp_path), "--strips", "5", "--no-progress")
    assert res.exit_code == 0, res.output
    for name in ("pile.npz", "frame.png", "frame.json", "summary.json"):
        assert (tmp_path / name).is_file()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["scene_config"]["strips"] == 5 and summary["settle_report"]["settled"]


def test_dataset_commands_are_listed_with_their_options():
    res = _run("--help")
    for command in ("generate", "validate", "replay", "summarize"):
        assert command in res.output
    res = _run("generate", "--help")
    for option in (
        "--samples",
        "--out",
        "--samples-per-pile",
        "--samples-per-shard",
        "--seed",
        "--workers",
        "--backend",
        "--resume",
        "--fidelity",
        "--strips",
    ):
        assert option in res.output


def test_options_that_mirror_a_config_field_take_its_default_and_choices():
    from noodlesim.bench import BenchConfig
    from noodlesim.cli_options import field_spec
    from noodlesim.config import PileConfig, ScenePresetName, literal_values
    from noodlesim.dataset.config import GenerationConfig
    from noodlesim.episode import EpisodeConfig

    mirrored: dict[str, list[tuple[type, str, str]]] = {
        "pile": [(PileConfig, "seed", "seed")],
        "generate": [
            (GenerationConfig, name, name) for name in ("samples", "samples_per_pile", "samples_per_shard", "seed")
        ]
        + [(GenerationConfig, "actions", "action_sampler"), (GenerationConfig, "uniform_samples", "uniform_samples")]
        + [(EpisodeConfig, "fidelity", "fidelity")],
        "bench": [
            (BenchConfig, name, name)
            for name in ("policy", "trials", "seed", "fidelity", "oracle_budget", "oracle_search")
        ],
    }
    for command, fields in mirrored.items():
        params = {p.name: p for p in main.commands[command].params}
        for cls, field, param in fields:
            spec, option = field_spec(cls, field), params[param]
            assert option.default == spec.default, (command, field)
            if spec.choices:
                assert isinstance(option.type, click.Choice), (command, field)
                assert tuple(option.type.choices) == spec.choices, (command, field)
    # bench builds its scene as the pile and generate commands do: a preset and the strip options over it
    scene_options = ("scene", "strips", "section", "segments", "curl_radius_mm", "young_mpa")
    for command in ("pile", "generate", "bench"):
        params = {p.name: p for p in main.commands[command].params}
        assert all(params[name].default is None for name in scene_options[1:]), command
        scene = params["scene"].type
        assert isinstance(scene, click.Choice) and tuple(scene.choices) == literal_values(ScenePresetName), command
    assert {p.name: p for p in main.commands["bench"].params}["scene"].default is None  # the estimator's scene
    bench_help = _run("bench", "--help").output
    assert "[default: 10,20,30,40,50,60,70,80]" in bench_help and "[default: adaptive]" in bench_help


def test_the_scene_option_table_is_what_every_scene_command_reads():
    """One table (cli_options.SCENE_FIELD_OPTIONS) gives the flags, the errors' options and the card's
    command line: each entry is a StripConfig or PhysicsConfig field and an option of every scene-building
    command, and its text of a field value reads back to exactly that value."""
    import dataclasses

    from noodlesim.cli import FLAG_OF_FIELD, _scene_config
    from noodlesim.cli_options import SCENE_FIELD_OPTIONS, scene_changes
    from noodlesim.config import PhysicsConfig, StripConfig, scene_preset

    import pytest

    fields = {
        "strip": {f.name for f in dataclasses.fields(StripConfig)},
        "physics": {f.name for f in dataclasses.fields(PhysicsConfig)},
    }
    for name in ("pile", "demo", "generate", "bench"):
        params = {p.name: p for p in main.commands[name].params}
        for o in SCENE_FIELD_OPTIONS:
            assert o.field in fields[o.config] and FLAG_OF_FIELD[o.path] == o.flag
            assert o.flag in params[o.keyword].opts, (name, o.flag)
    values: dict[str, tuple[object, ...]] = {"curl_radius_m": (None, 0.04, 0.0123456789)}
    values |= {"young_pa": (4.8e5, 3e6, 123456.789), "friction": (0.8, 1 / 3), "mass_spread": (0.1, 0.07)}
    values |= {"material_seed": (0, 12), "cone": ("pyramidal", "elliptic"), "impratio": (10.0, 100 / 3)}
    for field, cases in values.items():
        (option,) = [o for o in SCENE_FIELD_OPTIONS if o.field == field]
        param = {p.name: p for p in main.commands["pile"].params}[option.keyword]
        for value in cases:
            parsed = param.type.convert(option.to_text(value), param, None)
            assert scene_changes({option.keyword: parsed})[option.config] == {field: value}
    base = scene_preset("0.3")
    assert _scene_config("0.3", young_mpa=0.96, curl_radius_mm=0, friction_cone="elliptic", impratio=10.0) == (
        dataclasses.replace(
            base,
            strip=dataclasses.replace(base.strip, young_pa=0.96e6, curl_radius_m=None),
            physics=dataclasses.replace(base.physics, cone="elliptic", impratio=10.0),
        )
    )
    with pytest.raises(TypeError, match="thickness_mm"):
        scene_changes({"thickness_mm": 2.0})


def test_config_errors_are_mapped_to_options_by_their_field():
    from noodlesim.cli import FLAG_OF_FIELD, flag_of, options_of_config_errors
    from noodlesim.config import ConfigError

    import click
    import pytest

    options = {opt for command in main.commands.values() for p in command.params for opt in p.opts}
    assert set(FLAG_OF_FIELD.values()) <= options
    assert flag_of("covering.mean_lift_g") == "--pilot" and flag_of("strip.thickness_m") is None
    with pytest.raises(click.BadParameter) as err, options_of_config_errors():
        raise ConfigError("generation.samples", "a problem whose text names no field")
    assert err.value.param_hint == ["--samples"]
    with pytest.raises(click.UsageError, match="strip.thickness_m: too thick"), options_of_config_errors():
        raise ConfigError("strip.thickness_m", "too thick")
