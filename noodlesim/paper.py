"""The numbers of the paper that noodlesim reproduces (../shared/paper): its Table 1, picked weight
per target weight over about 100 closed-loop picks each (grams), and its setup's sizes.

One place for them: the benchmark's reports (:mod:`noodlesim.bench.report`), its default targets
(:class:`noodlesim.bench.BenchConfig`) and ``experiments/paper_table1.py`` read them from here."""

TABLE1_TARGETS_G = (10, 20, 30, 40, 50, 60, 70, 80)
TABLE1_MEAN_G = (12.3, 23.1, 31.9, 43.9, 52.6, 66.2, 73.8, 82.5)
TABLE1_SD_G = (11.9, 14.7, 17.4, 18.2, 18.5, 18.1, 19.7, 18.0)


def table1(target_g: float) -> tuple[float, float] | None:
    """(mean_g, sd_g) the paper's Table 1 reports for this target, or None if it has no such column."""
    t = float(target_g)
    if t not in TABLE1_TARGETS_G:
        return None
    i = TABLE1_TARGETS_G.index(t)
    return TABLE1_MEAN_G[i], TABLE1_SD_G[i]
