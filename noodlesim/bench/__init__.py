"""Closed-loop benchmark of a picking policy (paper section 3, Table 1 and Figure 5).

For each target T and trial k: the held-out pile k (built from its seed, see below), the policy's
decision on the pile's top-down RGB-D view, and the grasp executed from the pile's exact snapshot.
One row per trial: the executed action, the predicted mean/std, the lifted mass.

Held-out piles: pile k's PileConfig seed is ``SeedSequence(seed, spawn_key=(2, k))`` (63 bits,
:func:`noodlesim.io.stream_seed`). ``noodlesim generate`` uses spawn-key streams 0 (actions) and 1
(piles) only (:data:`noodlesim.io.SEED_STREAMS`), so no benchmark pile is a training pile whatever the
dataset's ``--seed`` (collisions of the 63-bit seeds aside). Paired design: trial k of every target uses the
same pile k (from the same snapshot), so differences between targets and between policies on the same
``--seed`` are not pile-to-pile noise. Random and oracle decisions draw from
``SeedSequence(seed, spawn_key=(3, k, T_index))``.

Files in OUT: ``config.json`` (the resolved config; ``--resume`` refuses another one), ``piles/pile-K.npz``
(snapshots, written atomically), ``trials/T{T}-K{k}.json`` (one per finished trial, written
atomically: the unit of resumption), then ``trials.csv``, ``summary.json``, ``table.md``, ``figure5.png``.
The unit of parallel work is a pile (all targets on it, in a spawn process pool of ``workers``).
"""

from noodlesim.bench.config import (
    BenchConfig,
    BenchError,
    parse_depths_mm,
    parse_policy_options,
    parse_targets,
    trial_path,
)
from noodlesim.bench.metrics import EMPTY_BELOW_G, summarize
from noodlesim.bench.report import CSV_COLUMNS, figure5, load_trials, report_bench, table_markdown, write_reports
from noodlesim.bench.run import bench_pile_seed, decision_seed, prepare, run_bench, run_pile
from noodlesim.io import BENCH_DECISION_STREAM, BENCH_PILE_STREAM
from noodlesim.paper import TABLE1_MEAN_G as PAPER_MEAN_G
from noodlesim.paper import TABLE1_SD_G as PAPER_SD_G
from noodlesim.paper import TABLE1_TARGETS_G as PAPER_TARGETS_G

__all__ = [
    "BENCH_DECISION_STREAM",
    "BENCH_PILE_STREAM",
    "CSV_COLUMNS",
    "EMPTY_BELOW_G",
    "PAPER_MEAN_G",
    "PAPER_SD_G",
    "PAPER_TARGETS_G",
    "BenchConfig",
    "BenchError",
    "bench_pile_seed",
    "decision_seed",
    "figure5",
    "load_trials",
    "parse_depths_mm",
    "parse_policy_options",
    "parse_targets",
    "prepare",
    "report_bench",
    "run_bench",
    "run_pile",
    "summarize",
    "table_markdown",
    "trial_path",
    "write_reports",
]
