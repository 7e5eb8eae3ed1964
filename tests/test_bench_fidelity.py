"""experiments/bench_fidelity.py's variants and its friction-model table, from results made by hand."""

import dataclasses
import json


def _pile(variant, pile, lifts, cpu_s):
    grasps = [
        {
            "lifted_mass_g": m,
            "flagged": False,
            "action": {"width_mm": 30.0 + 5 * i, "depth_m": 0.005 + 0.005 * i},
            "steps": 100,
            "cpu_s": cpu_s,
            "wall_s": cpu_s,
            "n_dangling": 0,
            "clear_outside_circle": 0,
        }
        for i, m in enumerate(lifts)
    ]
    return {
        "variant": variant,
        "preset": variant,
        "pile": pile,
        "settle_cpu_s": 10.0 * cpu_s,
        "settle": {"settled": pile == 0},
        "pile_top_p90_m": 0.05,
        "strips": 150,
        "strip_mass_g": 2.76,
        "grasps": grasps,
        "chaos": [{"base": lifts[0], "shifted": lifts[0] + 2.76}],
    }


def test_the_elliptic_variants_are_their_presets_under_elliptic_cones(experiment):
    from noodlesim.config import scene_preset

    bf = experiment("bench_fidelity")
    assert bf.variant_config("c") == scene_preset("0.3") and bf.variant_config("d") == scene_preset("thin-band")
    for elliptic, preset in (("e", "0.3"), ("f", "thin-band")):
        base = scene_preset(preset)
        physics = dataclasses.replace(base.physics, cone="elliptic", impratio=10.0)
        assert bf.variant_config(elliptic) == dataclasses.replace(base, physics=physics)


def test_the_friction_table_sets_each_elliptic_variant_beside_its_pyramidal_twin(experiment, tmp_path):
    bf = experiment("bench_fidelity")
    parts = {
        "c": [_pile("c", p, [0.0, 11.0, 22.0, 44.0], 2.0) for p in range(2)],
        "e": [_pile("e", p, [0.0, 0.0, 11.0, 22.0], 3.0) for p in range(2)],
    }
    for v, piles in parts.items():
        for p in piles:
            (tmp_path / f"{v}_pile{p['pile']}.json").write_text(json.dumps(p))
    rows = bf.summarize(tmp_path, ["c", "e"])
    lines = bf.friction_lines(tmp_path, rows)
    (pair,) = [line for line in lines if line.startswith("| e against c |")]
    cells = [c.strip() for c in pair.strip("|").split("|")]
    assert cells[2] == "0.250"  # empty share: 1 of 4 against 2 of 4
    assert cells[-2:] == ["1.50", "1.50"]  # 3 against 2 CPU s per grasp, 30 against 20 per settle
    assert any(line.startswith("| c, half vs half |") for line in lines)
    assert bf.friction_lines(tmp_path, rows[:1]) == []  # no twin, no table
    assert [r["unsettled_piles"] for r in rows] == [1, 1]  # pile 1 of each met no rest criterion
    text = bf.report(tmp_path, rows, reference="e")
    assert "distance_to_e" in text and "| e, half vs half (sampling floor) |" in text
    assert (tmp_path / "table.md").read_text() == text + "\n"
