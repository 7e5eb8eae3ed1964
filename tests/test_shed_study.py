"""experiments/shed_study.py's parts that need no simulation: variants are checked field by field, and
the figures count flagged trials without scoring them."""

import json
import math

from noodlesim.config import ConfigError

import pytest


def test_a_variant_names_portion_fields_and_is_range_checked(experiment):
    study = experiment("shed_study")
    assert study.parse_variant("shed_aim=0.25,shed_regrip=false") == {"shed_aim": 0.25, "shed_regrip": False}
    with pytest.raises(ConfigError, match="FIELD one of"):
        study.parse_variant("target_g=30")  # the study sets the target itself
    with pytest.raises(ConfigError, match="must be a number"):
        study.parse_variant("shed_aim=half")
    with pytest.raises(ConfigError, match="portion.shed_aim"):
        study.parse_variant("shed_aim=1.5")  # PortionConfig's own range
    assert study.variant_dir("shed_aim=0.5,still_g=0") == "shed_aim-0.5_still_g-0"


def _row(target, tray, scale, shed=True, flagged=False):
    return {
        "target_g": target,
        "tray_g": tray,
        "scale_g": scale,
        "shed": shed,
        "shed_s": 1.0 if shed else 0.0,
        "flagged": flagged,
    }


def test_the_summary_scores_shed_trials_and_counts_flagged_ones(experiment):
    study = experiment("shed_study")
    rows = [
        _row(40, 41, 40.5),
        _row(40, 43, 41),
        _row(40, 36, 37),
        _row(40, 30, 30, shed=False),
        _row(40, 0, 0, flagged=True),
    ]
    s = study.summary_rows(rows, 2.0)
    assert (s["trials"], s["flagged"], s["shed"]) == (5, 1, 3)
    assert (
        s["within_tol"] == pytest.approx(1 / 3)
        and s["over"] == pytest.approx(1 / 3)
        and s["under"] == pytest.approx(1 / 3)
    )
    assert s["bias_g"] == pytest.approx((1 + 3 - 4) / 3)
    assert s["gap_worst_g"] == pytest.approx(2.0) and s["all_within_tol"] == pytest.approx(1 / 4)
    empty = study.summary_rows([_row(40, 0, 0, flagged=True)], 2.0)
    assert empty["shed"] == 0 and math.isnan(empty["within_tol"]) and math.isnan(empty["bias_g"])


def test_a_study_is_extended_by_variants_and_piles_and_refuses_other_targets(tmp_path, experiment, capsys):
    study = experiment("shed_study")
    base = ["--pilot", str(tmp_path / "pilot"), "--out", str(tmp_path / "s"), "--report-only", "--targets", "20,40"]
    assert study.main(base + ["--variant", "shed_aim=0.5"]) == 0
    assert study.main(base + ["--variant", "shed_aim=1.0", "--piles", "6"]) == 0
    stored = json.loads((tmp_path / "s" / "study.json").read_text())
    assert set(stored["variants"]) == {"shed_aim=0.5", "shed_aim=1.0"} and stored["piles"] == 6
    with pytest.raises(SystemExit):  # the grasps are seeded by target index: other targets are another study
        study.main(base[:-1] + ["20,60"])
    assert "holds another study" in capsys.readouterr().err


def test_variants_resolve_against_the_defaults_the_study_recorded(tmp_path, experiment, capsys):
    """A variant is the study's recorded PortionConfig defaults with its fields set, so its trials on disk
    keep their meaning when a default changes later; the report says which defaults differ."""
    study = experiment("shed_study")
    base = ["--pilot", str(tmp_path / "pilot"), "--out", str(tmp_path / "s"), "--report-only", "--targets", "20,40"]
    assert study.main(base + ["--variant", "shed_aim=0.5"]) == 0
    path = tmp_path / "s" / "study.json"
    stored = json.loads(path.read_text())
    assert stored["portion_defaults"]["shed_speed_mm_s"] > 0 and "target_g" not in stored["portion_defaults"]
    stored["portion_defaults"]["shed_speed_mm_s"] = 10.0  # as if the default had changed since
    path.write_text(json.dumps(stored))
    capsys.readouterr()
    assert study.main(base + ["--variant", "shed_aim=0.5"]) == 0
    assert (
        "variants resolve against this study's PortionConfig defaults: shed_speed_mm_s=10.0" in capsys.readouterr().out
    )
    assert json.loads(path.read_text())["portion_defaults"]["shed_speed_mm_s"] == 10.0  # kept
    cfg = study.variant_config(stored["portion_defaults"], {"shed_aim": 0.25}, 60.0, 0.3)
    assert (cfg.shed_speed_mm_s, cfg.shed_aim, cfg.target_g, cfg.max_grasps) == (10.0, 0.25, 60.0, 1)
    assert study.variant_config(stored["portion_defaults"], {"shed_speed_mm_s": 5.0}, 60.0, 0.3).shed_speed_mm_s == 5.0
    with pytest.raises(ConfigError, match="portion_defaults"):
        study.variant_config({"gone_field": 1.0}, {}, 60.0, 0.3)
    del stored["portion_defaults"]  # a study.json from before the record: today's defaults
    path.write_text(json.dumps(stored))
    assert study.main(base + ["--variant", "shed_aim=0.5"]) == 0
    assert "portion_defaults" in json.loads(path.read_text())
