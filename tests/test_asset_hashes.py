"""Which asset files a dataset's ``asset_hashes`` are compared on: its model files, not the folders'
documents, so that correcting an asset's README does not read as another model."""

import json
import shutil
from pathlib import Path

from noodlesim.cli import main
from noodlesim.dataset.generate import (
    GenerationError,
    asset_changes,
    asset_hashes,
    config_from_info,
    model_asset_hashes,
    prepare,
    read_info,
)

import pytest
from click.testing import CliRunner

FIXTURE = Path(__file__).parent / "fixtures" / "dataset-v03c-d73b645"


def test_the_model_files_are_the_xml_files_not_the_documents_or_pictures():
    every = asset_hashes()
    model = model_asset_hashes(every)
    assert "gripper6/gripper6.xml" in model and "rubber_bands/rubber_band.xml" in model and "bin/scene.xml" in model
    assert "gripper6/README.md" in every and "gripper6/README.md" not in model
    assert not any(k.endswith(("README.md", "CHANGELOG.md", "LICENSE", ".png")) for k in model)  # no XML names a png
    assert asset_changes(every) == []
    edited = {**every, "rubber_bands/README.md": "0" * 64, "bin/CHANGELOG.md": "1" * 64}
    assert asset_changes(edited) == []
    assert asset_changes({**every, "rubber_bands/rubber_band.xml": "0" * 64}) == ["rubber_bands/rubber_band.xml"]
    gone = {k: v for k, v in every.items() if k != "bin/bin.xml"}
    assert asset_changes(gone) == ["bin/bin.xml"]  # a model file only one side has


def _with_hash(tmp_path: Path, path: str, sha: str) -> Path:
    ds = Path(shutil.copytree(FIXTURE, tmp_path / "ds"))
    info = json.loads((ds / "meta" / "info.json").read_text())
    info["asset_hashes"][path] = sha
    (ds / "meta" / "info.json").write_text(json.dumps(info, indent=1))
    return ds


def test_a_dataset_whose_asset_readme_changed_since_validates_and_resumes_without_a_note(tmp_path):
    ds = _with_hash(tmp_path, "gripper6/README.md", "0" * 64)
    res = CliRunner().invoke(main, ["validate", str(ds)])
    assert res.exit_code == 0, res.output
    assert "assets differ" not in res.output
    _, todo = prepare(ds, config_from_info(read_info(ds)), resume=True)
    assert todo == []  # every shard is there: nothing to make, and no refusal


def test_a_dataset_whose_asset_model_changed_since_is_noted_by_validate_and_refused_on_resume(tmp_path):
    ds = _with_hash(tmp_path, "gripper6/gripper6.xml", "0" * 64)
    res = CliRunner().invoke(main, ["validate", str(ds)])
    assert res.exit_code == 0, res.output  # a note, as for another MuJoCo: the files themselves are intact
    assert "assets differ from this installation's: gripper6/gripper6.xml" in res.output
    with pytest.raises(GenerationError, match="asset_hashes.gripper6/gripper6.xml: stored '0000"):
        prepare(ds, config_from_info(read_info(ds)), resume=True)
