import dataclasses

from noodlesim.config import (
    BinConfig,
    CameraConfig,
    ConfigError,
    PhysicsConfig,
    PileConfig,
    SceneConfig,
    StripConfig,
    from_dict,
)

import pytest


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: SceneConfig(strips=-1), "strips"),
        (lambda: SceneConfig(strips=2.5), "strips"),  # type: ignore[arg-type]
        (lambda: StripConfig(section="hex"), "strip.section"),  # type: ignore[arg-type]
        (lambda: StripConfig(segments=1), "strip.segments"),
        (lambda: StripConfig(segments=40, length_m=0.05), "strip.segments"),
        (lambda: StripConfig(thickness_m=0.02, width_m=0.01), "strip.thickness_m"),
        (lambda: StripConfig(young_pa=float("nan")), "strip.young_pa"),
        (lambda: BinConfig(inner_length_m=0.0), "bin.inner_length_m"),
        (lambda: PhysicsConfig(solver="PGS"), "physics.solver"),  # type: ignore[arg-type]
        (lambda: PhysicsConfig(timestep_s=0.1), "physics.timestep_s"),
        (lambda: PhysicsConfig(cone="exact"), "physics.cone"),  # type: ignore[arg-type]
        (lambda: PhysicsConfig(impratio=10.0), "physics.impratio"),  # large impratio needs elliptic cones
        (lambda: PhysicsConfig(cone="elliptic", impratio=0.5), "physics.impratio"),
        (lambda: CameraConfig(width_px=0), "camera.width_px"),
        (lambda: PileConfig(seed=-3), "seed"),
        (lambda: PileConfig(rest_speed_m_s=0), "pile.rest_speed_m_s"),
        (lambda: SceneConfig(strip=StripConfig(length_m=0.3), bin=BinConfig(0.1, 0.1)), "strip.length_m"),
    ],
)
def test_bad_values_name_the_field_and_range(make, field):
    with pytest.raises(ConfigError) as err:
        make()
    assert str(err.value).startswith(field + ":")


def test_range_is_in_message():
    with pytest.raises(ConfigError, match=r"strips: must be an integer in \[0, 2000\], got -1"):
        SceneConfig(strips=-1)


def test_round_trip_and_unknown_fields():
    cfg = SceneConfig(strips=7, strip=StripConfig(section="circle", segments=6))
    assert SceneConfig.from_dict(cfg.to_dict()) == cfg
    bad = cfg.to_dict()
    bad["strip"]["colour"] = "red"
    with pytest.raises(ConfigError, match="colour"):
        SceneConfig.from_dict(bad)
    with pytest.raises(ConfigError, match="physics.solver"):
        from_dict(SceneConfig, {"physics": {"solver": "PGS"}})


def test_configs_are_frozen():
    cfg = SceneConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.strips = 3  # type: ignore[misc]  # frozen: the test is that this raises


def test_strip_mass_and_circle_stiffness():
    strip = StripConfig()
    assert strip.mass_kg == pytest.approx(0.1 * 0.008 * 0.003 * 1150)
    circle = StripConfig(section="circle")
    # Same weak-axis bending stiffness E*I as the flat strip.
    import math

    ei_box = strip.young_pa * strip.width_m * strip.thickness_m**3 / 12
    ei_circle = circle.rod_young_pa * math.pi * circle.circle_radius_m**4 / 4
    assert ei_circle == pytest.approx(ei_box)
    assert math.pi * circle.circle_radius_m**2 == pytest.approx(strip.width_m * strip.thickness_m)


def test_errors_carry_the_field_and_the_allowed_range_and_survive_pickling():
    import pickle

    with pytest.raises(ConfigError) as err:
        StripConfig(young_pa=1.0)
    e = err.value
    assert (e.field, e.allowed) == ("strip.young_pa", "a number in [10000.0, 1000000000.0]")
    assert str(e) == f"strip.young_pa: {e.problem}" and "got 1.0" in e.problem
    with pytest.raises(ConfigError) as err:
        StripConfig(section="hex")  # type: ignore[arg-type]  # deliberately outside the Literal
    assert (err.value.field, err.value.allowed) == ("strip.section", "one of box, circle")
    again = pickle.loads(pickle.dumps(err.value))  # a worker's error crosses the process pool
    assert (again.field, again.allowed, str(again)) == (err.value.field, err.value.allowed, str(err.value))


def test_choices_are_literal_types_that_validation_reads():
    import typing

    from noodlesim.config import SCENE_PRESETS, ScenePresetName, Section, literal_values, scene_preset

    assert typing.get_type_hints(StripConfig)["section"] == Section
    assert literal_values(Section) == ("box", "circle") and literal_values(Section | None) == ("box", "circle")
    assert set(literal_values(ScenePresetName)) == set(SCENE_PRESETS)
    with pytest.raises(ConfigError, match=r"scene: must be one of 0.2, 0.3, drape"):
        scene_preset("0.1")
