"""The dataset card that `noodlesim summarize` writes (DIR/README.md), on the committed dataset fixtures."""

import json
import shutil
from pathlib import Path

from noodlesim.cli import main
from noodlesim.dataset.card import MARKER

import pytest
from click.testing import CliRunner

FIXTURES = Path(__file__).parent / "fixtures"


def _copy(name: str, tmp_path: Path) -> Path:
    return Path(shutil.copytree(FIXTURES / name, tmp_path / name))


def _front_matter(text: str) -> list[str]:
    assert text.startswith("---\n")
    return text.split("---\n")[1].splitlines()


def test_summarize_writes_a_card_with_the_command_the_columns_and_the_samplers(tmp_path):
    ds = _copy("dataset-v03c-d73b645", tmp_path)
    res = CliRunner().invoke(main, ["summarize", str(ds)])
    assert res.exit_code == 0, res.output
    assert f"card -> {ds / 'README.md'}" in res.output
    text = (ds / "README.md").read_text()
    front = _front_matter(text)
    assert "license: apache-2.0" in front and "  data_files: data/shard-*.parquet" in front
    assert "- n<1K" in front  # 3 samples
    assert MARKER in text and "3 of 3 samples (complete) on 1 piles" in text
    assert (
        "noodlesim generate --scene 0.3 --samples 3 --samples-per-pile 3 --samples-per-shard 3 --seed 0 "
        "--actions covering --uniform-samples 1 --pilot PILOT --out DIR" in text
    )
    assert "body-mass label rule `carried`" in text and "150 strips a pile" in text and "2.76 g" in text
    assert "| covering | 2 | 0.0 |" in text and "| uniform | 1 | 0.0 | 100.0% |" in text  # sample 0 is empty
    assert "![labels, and the label against width and depth](meta/summary.png)" in text
    assert "![sample crops per range of the lifted mass, with the finger circle](meta/crops.png)" in text
    assert (ds / "meta" / "crops.png").read_bytes()[:4] == b"\x89PNG"
    columns = json.loads((ds / "meta" / "info.json").read_text())["columns"]
    for name, col in columns.items():
        assert f"| `{name}` | {col['dtype']} | {col['unit']} |" in text
    assert "/tmp" not in text and str(tmp_path) not in text  # no path of this machine
    # a rerun rewrites its own card; --no-card writes none
    (ds / "README.md").write_text(text.replace("3 of 3 samples", "stale"))
    assert CliRunner().invoke(main, ["summarize", str(ds)]).exit_code == 0
    assert "3 of 3 samples" in (ds / "README.md").read_text()
    (ds / "README.md").unlink()
    assert CliRunner().invoke(main, ["summarize", str(ds), "--no-card"]).exit_code == 0
    assert not (ds / "README.md").exists()


def test_a_readme_that_noodlesim_did_not_write_is_left_as_it_is(tmp_path):
    ds = _copy("dataset-v03c-d73b645", tmp_path)
    (ds / "README.md").write_text("# our notes\n")
    res = CliRunner().invoke(main, ["summarize", str(ds)])
    assert res.exit_code == 0, res.output
    assert "card: " in res.output and "not written by noodlesim, left as it is" in res.output
    assert (ds / "README.md").read_text() == "# our notes\n"


def test_the_card_of_a_0_2_dataset_gives_the_rule_and_scene_it_was_made_with(tmp_path):
    ds = _copy("dataset-v02", tmp_path)
    assert CliRunner().invoke(main, ["summarize", str(ds)]).exit_code == 0
    text = (ds / "README.md").read_text()
    assert "--scene 0.2 --samples 6 --samples-per-pile 6 --samples-per-shard 6 --seed 0 --lifted-label clear" in text
    assert "--actions" not in text and "straight" in text and "| uniform | 6 |" in text


def test_hugging_face_datasets_loads_the_dataset_from_its_card(tmp_path, monkeypatch):
    datasets = pytest.importorskip("datasets")
    monkeypatch.setenv("HF_DATASETS_OFFLINE", "1")
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf-home"))
    ds = _copy("dataset-v03c-d73b645", tmp_path)
    assert CliRunner().invoke(main, ["summarize", str(ds)]).exit_code == 0
    train = datasets.load_dataset(str(ds), cache_dir=str(tmp_path / "hf-cache"))["train"]  # the card's data_files
    assert train.num_rows == 3 and train[1]["action_sampler"] == "covering" and train[1]["n_clear"] == 9


@pytest.mark.parametrize(
    "changes",
    [
        dict(strips=40, strip=dict(mass_spread=0.1, friction_spread=0.3, young_spread=0.2, material_seed=3)),
        dict(strip=dict(curl_radius_m=None, young_pa=1.2e6, friction=0.9, segments=8)),
        dict(strip=dict(curl_radius_m=0.0437, young_pa=2.0 / 3.0 * 1e6, friction=0.1 + 0.2, mass_spread=1 / 7)),
        dict(strip=dict(section="circle", curl_radius_m=None)),
        dict(physics=dict(cone="elliptic", impratio=10.0), strip=dict(friction=0.6)),
        dict(physics=dict(cone="elliptic")),
    ],
)
def test_the_card_s_scene_options_rebuild_the_scene(changes):
    """The card's ``noodlesim generate`` command gives the preset and the strip options that make the
    dataset's scene: parsed by the command line again, they build the same scene."""
    import dataclasses
    import shlex

    from noodlesim.cli import generate
    from noodlesim.config import scene_preset
    from noodlesim.dataset.card import scene_flags

    base = scene_preset("0.3")
    strip = dataclasses.replace(base.strip, **changes.get("strip", {}))
    physics = dataclasses.replace(base.physics, **changes.get("physics", {}))
    scene = dataclasses.replace(base, strips=changes.get("strips", base.strips), strip=strip, physics=physics)
    flags = scene_flags(scene)
    assert flags[0] == "--scene 0.3" and flags != ["--scene 0.3"]
    ctx = generate.make_context("generate", ["--out", "x", *shlex.split(" ".join(flags))])
    p = ctx.params
    from noodlesim.cli import _scene_config

    names = ["strips", "section", "segments", "curl_radius_mm", "young_mpa", "friction"]
    names += ["mass_spread", "friction_spread", "young_spread", "material_seed", "friction_cone", "impratio"]
    assert _scene_config(p["scene"], **{k: p[k] for k in names}) == scene
    assert scene_flags(scene_preset("0.2")) == ["--scene 0.2"]
    bigger_bin = dataclasses.replace(base, bin=dataclasses.replace(base.bin, inner_length_m=0.2))
    assert scene_flags(bigger_bin) == ["--scene CUSTOM"]
    finer = dataclasses.replace(base, physics=dataclasses.replace(base.physics, tolerance=1e-6))
    assert scene_flags(finer) == ["--scene CUSTOM"]  # no option sets the solver's tolerance


def test_the_card_gives_the_crop_size_of_the_datasets_scene(tmp_path):
    ds = _copy("dataset-v03c-d73b645", tmp_path)
    info_path = ds / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    assert info["generation"]["scene"]["camera"]["crop_px"] == 50
    res = CliRunner().invoke(main, ["summarize", str(ds), "--no-gallery"])
    assert res.exit_code == 0, res.output
    assert "a 50 x 50 RGB-D crop of the pile" in (ds / "README.md").read_text()
    info["generation"]["scene"]["camera"]["crop_px"] = 32  # a custom scene's crops (the card reads the config)
    info_path.write_text(json.dumps(info))
    assert CliRunner().invoke(main, ["summarize", str(ds), "--no-gallery"]).exit_code == 0
    assert "a 32 x 32 RGB-D crop of the pile" in (ds / "README.md").read_text()
