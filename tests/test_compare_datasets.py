"""experiments/compare_datasets.py's comparison, on columns made by hand (no simulation)."""

import numpy as np


def _cols(lifted, load, x):
    n = len(lifted)
    cols: dict[str, np.ndarray] = {
        name: np.zeros(n) for name in ("y_m", "depth_m", "dangling_mass_g", "surface_z_m", "target_z_m")
    }
    cols |= {name: np.zeros(n) for name in ("final_width_mm", "sim_time_s")}
    cols |= {name: np.zeros(n, dtype=np.int64) for name in ("pile_index", "pile_seed", "sample_seed")}
    cols |= {name: np.zeros(n, dtype=np.int32) for name in ("n_dangling", "n_simulated_strips", "n_clear")}
    cols |= {name: np.zeros(n, dtype=bool) for name in ("depth_clamped", "flagged", "unstable")}
    cols["warnings"] = np.array(["{}"] * n, dtype=object)
    cols["sample_index"] = np.arange(n, dtype=np.int64)
    cols["x_m"], cols["width_mm"] = np.asarray(x, dtype=float), np.full(n, 60.0)
    cols["lifted_mass_g"], cols["load_mass_g"] = np.asarray(lifted, dtype=float), np.asarray(load, dtype=float)
    return cols


def test_rows_of_the_same_grasp_compare_labels_and_require_the_same_physics(experiment):
    cmp = experiment("compare_datasets")
    first = _cols([0.0, 2.76, 8.28, 5.52], [0.0, 2.7, 6.8, 5.5], [0.0, 0.01, 0.02, 0.03])
    # the second rule drops a strip from sample 2; sample 3 is another grasp (another covering fit)
    second = _cols([0.0, 2.76, 5.52, 0.0], [0.0, 2.7, 6.8, 0.0], [0.0, 0.01, 0.02, -0.03])
    lines, physics_ok = cmp.compare(first, second, strip_g=2.76)
    assert physics_ok and lines[0] == "4 samples in both; 1 with other actions left out; 3 compared"
    assert lines[1].startswith("every physics column identical")
    assert lines[2] == "lifted_mass_g differs on 33.3% of 3 samples; mean first - second +0.920 g"
    assert lines[3] == "first - second, in strips: +0: 2, +1: 1"
    assert "| 0-10 g | 3 | 33% | +0.92 |" in lines
    second["load_mass_g"][1] = 2.9  # a physics column that moved: reported, and the comparison fails
    lines, physics_ok = cmp.compare(first, second, strip_g=2.76)
    assert not physics_ok and "PHYSICS DIFFERS: load_mass_g on 1 samples (first: sample 1)" in lines
