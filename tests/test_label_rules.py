"""experiments/label_rules.py's table, from rows made by hand (no simulation)."""


def _run(clear, carried, load, flagged=False):
    return {"clear_g": clear, "carried_g": carried, "load_g": load, "flagged": flagged}


def test_the_table_counts_rule_differences_scale_agreement_and_shift_changes(experiment):
    rules = experiment("label_rules")
    rows = [
        # a strip slipped out at the end of the hold: clear counts it, the scale felt part of it
        {"runs": {"0": _run(8.28, 5.52, 6.8), "+0.1": _run(8.28, 8.28, 8.2), "-0.1": _run(5.52, 5.52, 5.5)}},
        {"runs": {"0": _run(2.76, 2.76, 2.7), "+0.1": _run(2.76, 2.76, 2.8), "-0.1": _run(2.76, 2.76, 2.7)}},
        # a flagged run leaves its grasp out of every figure
        {"runs": {"0": _run(99.0, 0.0, 0.0), "+0.1": _run(0, 0, 0, flagged=True), "-0.1": _run(0, 0, 0)}},
    ]
    lines = rules.summary(rows, strip_g=2.76)
    assert lines[0].startswith("2 grasps (1 with a flagged run left out); rules differ on 50% of them")
    cells = [[c.strip() for c in line.strip().strip("|").split("|")] for line in lines[4:]]
    table = {row[0]: row[1:] for row in cells}
    # off the scale: clear by 1.48 g (more than half a strip, 1.38 g) and carried by 1.28 g on the first
    # grasp; both by 0.06 g on the second
    assert table["clear"][:2] == ["0.77", "50%"] and table["carried"][:2] == ["0.67", "0%"]
    # +0.1 mm: clear unchanged, carried up a strip on the first grasp; -0.1 mm the other way round
    assert table["clear"][2:] == ["0.00 / 0%", "1.38 / 50%"]
    assert table["carried"][2:] == ["1.38 / 50%", "0.00 / 0%"]
    assert table["load"][:2] == ["-", "-"] and table["load"][2] == "0.75 / 50%"


def test_a_grasp_stored_with_another_shift_is_refused_before_any_simulation(experiment, tmp_path, capsys):
    import json
    from pathlib import Path

    import pytest

    rules = experiment("label_rules")
    data = Path(__file__).parent / "fixtures" / "dataset-v03c-d73b645"
    grasps = tmp_path / "out" / "grasps"
    grasps.mkdir(parents=True)
    for k in range(3):  # the fixture's samples, as a run with --shift-mm 0.5 left them
        runs = {name: _run(0.0, 0.0, 0.0) for name in ("0", "+0.5", "-0.5")}
        (grasps / f"s{k:06d}.json").write_text(json.dumps({"sample_index": k, "stored_lifted_g": 0.0, "runs": runs}))
    with pytest.raises(SystemExit) as e:
        rules.main(["--data", str(data), "--out", str(tmp_path / "out"), "--piles", "0", "--per-pile", "1"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "--shift-mm 0.1: " in err and "was run with ['+0.5', '-0.5', '0']" in err, err
