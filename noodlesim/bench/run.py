"""Running a benchmark: held-out piles, the policy's decisions, the executed grasps, one trial file each
(resumable, a process pool over piles). See :mod:`noodlesim.bench` for the design."""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import noodlesim  # first: MUJOCO_GL before mujoco, numpy off its AVX-512 kernels
from noodlesim import io, plugins, sample, sensor
from noodlesim.bench.config import (
    BenchConfig,
    BenchError,
    calibration_bench_seeds,
    same_run,
    stored_run,
    trial_path,
    upgrade_config,
)
from noodlesim.bench.report import write_reports
from noodlesim.estimator import WeightEstimator, load_weight_estimator
from noodlesim.io import BENCH_DECISION_STREAM, BENCH_PILE_STREAM, atomic_write_text
from noodlesim.policy import CUSTOM_POLICY, LEARNED_POLICIES, PolicyContext, PolicyError, make_policy, policy_factory
from noodlesim.ray_tasks import Backend, check_backend

import numpy as np


def bench_pile_seed(seed: int, k: int) -> int:
    """``PileConfig.seed`` of held-out pile ``k`` of a benchmark seeded ``seed`` (stream :data:`BENCH_PILE_STREAM`)."""
    return io.stream_seed(seed, BENCH_PILE_STREAM, k)


def decision_seed(seed: int, k: int, target_index: int) -> int:
    """The policy's seed at trial ``k``'s target ``target_index`` (stream :data:`BENCH_DECISION_STREAM`)."""
    return io.stream_seed(seed, BENCH_DECISION_STREAM, k, target_index)


def decision_context(cfg: BenchConfig, k: int, target_index: int, episode) -> PolicyContext:
    """What the policy sees besides the frame at trial ``k``'s target ``target_index``: its own decision
    seed, and a design seed per pile, not per target, since a resumed pile's first target may be any.
    The design seed is the decision seed of the pile's target 0: what an uninterrupted benchmark always
    drew its oracle design from, so the stored benchmarks made before reproduce."""
    from noodlesim.episode import EpisodeConfig

    scene = cfg.scene
    return PolicyContext(
        action_space=EpisodeConfig(fidelity=cfg.fidelity, lifted_label=cfg.lifted_label).action_space,
        bin=scene.bin,
        camera=scene.camera,
        seed=decision_seed(cfg.seed, k, target_index),
        episode=episode,
        design_seed=decision_seed(cfg.seed, k, 0),
    )


# ----------------------------------------------------------------------------------------- worker
_WORKER: dict = {}


def _init_worker() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


def _ray_pile(out: str, k: int, pile_cache: str | None, outcome_cache: str | None, cwd: str | None = None) -> int:
    """:func:`run_pile` as a Ray task: the worker set up as the local pool's are, in the driver's working
    directory ``cwd`` where a node has it (a custom policy's relative factory path is read from there)."""
    _init_worker()
    if cwd and os.path.isdir(cwd):
        os.chdir(cwd)
    return run_pile(out, k, None, pile_cache, outcome_cache)


def _policy(cfg: BenchConfig, run: Path | None, estimator: WeightEstimator | None = None):
    """The worker's policy (estimator loaded once, from ``run``: :func:`stored_run`). Called before any
    Episode is opened: importing torch in a process that already holds a MuJoCo EGL context segfaults
    (MuJoCo 4.0.1, torch 2.x, this machine). A custom policy's factory is loaded only from the source
    the benchmark started with (``policy_factory_sha256``)."""
    name = cfg.grasp_policy  # a portion's grasps are chosen by its single-grasp policy
    if name == CUSTOM_POLICY:
        check_factory_source(cfg)
    key = (
        name,
        run,
        cfg.depths_m,
        cfg.oracle_budget,
        cfg.oracle_search,
        cfg.policy_factory,
        cfg.policy_factory_sha256,
        cfg.policy_options,
        id(estimator),
    )
    if _WORKER.get("policy_key") != key:
        if estimator is None and (name in LEARNED_POLICIES or (name == CUSTOM_POLICY and run is not None)):
            # The default loader (learn.runs.load_weight_model) limits torch to one thread, as in the pool workers.
            assert run is not None  # BenchConfig requires a run for the learned policies
            estimator = load_weight_estimator(run)
        assert cfg.depths_m is not None  # resolved by BenchConfig.__post_init__
        try:
            policy = make_policy(
                name,
                estimator,
                list(cfg.depths_m),
                cfg.oracle_budget,
                cfg.oracle_search,
                cfg.policy_factory,
                dict(cfg.policy_options),
            )
        except PolicyError as e:
            raise BenchError(str(e)) from None
        _WORKER.update(policy_key=key, policy=policy)
    return _WORKER["policy"]


def check_factory_source(cfg: BenchConfig) -> None:
    """Raises BenchError unless the custom policy's source file is the one the benchmark started with."""
    assert cfg.policy_factory is not None  # BenchConfig requires one for the custom policy
    try:
        now = plugins.source_sha256(cfg.policy_factory, "policy_factory")
    except ValueError as e:
        raise BenchError(str(e)) from None
    if now != cfg.policy_factory_sha256:
        raise BenchError(
            f"policy_factory: the source of {cfg.policy_factory} changed since this benchmark started "
            f"(sha256 {now[:12]}, stored {str(cfg.policy_factory_sha256)[:12]}): restore that file, or "
            "benchmark the new version in another --out"
        )


def pile_snapshot(out: Path, cfg: BenchConfig, k: int, pile_cache: str | Path | None = None, keep: bool = True):
    """Pile k's snapshot: from OUT/piles, else from ``pile_cache`` (a directory of piles other
    benchmarks on the same seed and scene built: settling a pile costs ~30 s), else settled now.
    ``keep`` False (a replay, which checks and changes nothing): OUT/piles is read, never written, and
    a pile settled now is saved only into ``pile_cache``."""
    seed = bench_pile_seed(cfg.seed, k)
    if keep:
        return io.PileStore(cfg.scene, [out / "piles", pile_cache]).get(seed, k)
    own = io.PileStore(cfg.scene).load_pile(out / "piles", k, seed)
    return own if own is not None else io.PileStore(cfg.scene, [pile_cache]).get(seed, k)


def run_pile(
    out: str | Path, k: int, estimator=None, pile_cache: str | None = None, outcome_cache: str | None = None
) -> int:
    """Runs every unfinished trial on pile k; returns how many it ran. A grasp already simulated on this
    pile's snapshot with the same episode config (by an earlier target here, or by any benchmark sharing
    ``outcome_cache``, see :mod:`noodlesim.outcome_cache`) is not simulated again: its stored outcome is
    the one the simulation gives (episodes are deterministic), and the row says ``outcome_stored``."""
    from noodlesim.episode import Episode, EpisodeConfig
    from noodlesim.outcome_cache import OutcomeCache

    out = Path(out)
    record = json.loads((out / "config.json").read_text())
    cfg = BenchConfig.from_dict(record)
    todo = [(i, t) for i, t in enumerate(cfg.targets_g) if not trial_path(out, t, k).is_file()]
    if not todo:
        return 0
    if problem := noodlesim.numpy_kernel_problem():  # its piles would not be the ones stored elsewhere
        raise BenchError(f"pile {k} not run: {problem}")
    policy = _policy(cfg, stored_run(out, record), estimator)
    snap = pile_snapshot(out, cfg, k, pile_cache)
    noise = sensor.sensor_preset(cfg.sensor_noise)

    def view(j: int, frame):  # what the policy sees before grasp j (of a portion; 0: the trial's only grasp)
        return sensor.observe(frame, noise, sensor.view_rng(cfg.seed, k, j))

    ecfg = EpisodeConfig(fidelity=cfg.fidelity, lifted_label=cfg.lifted_label)
    with Episode(snap, ecfg) as ep:
        cache = OutcomeCache(outcome_cache)  # in memory only when no directory is shared
        for i, target in todo:
            ctx = decision_context(cfg, k, i, ep)
            row = {"target_g": float(target), "trial": k, "pile_seed": snap.pile_config.seed, "policy": cfg.policy}
            if cfg.policy == "portion":
                row.update(_portion_row(cfg, snap, ep, policy, float(target), decision_seed(cfg.seed, k, i), view))
                atomic_write_text(trial_path(out, target, k), json.dumps(row, default=float))
                continue
            try:
                d = policy.choose(float(target), view(0, ep.frame), ctx)
                t0 = time.perf_counter()
                r, stored = (d.result, False) if d.result is not None else cache.run(ep, d.action)
                row.update(
                    d.action.to_dict(),
                    predicted_mean_g=d.predicted_mean_g,
                    predicted_std_g=d.predicted_std_g,
                    objective=d.objective,
                    n_candidates=d.n_candidates,
                    decision_wall_s=d.wall_s,
                    lifted_mass_g=r.lifted_mass_g,
                    load_mass_g=r.load_mass_g,
                    n_clear=r.n_clear,
                    n_dangling=r.n_dangling,
                    flagged=bool(r.flagged),
                    warnings=sample.warnings_json(r.warnings),
                    outcome_stored=stored,
                    episode_wall_s=r.wall_time_s if (d.result is not None or stored) else time.perf_counter() - t0,
                )
                if d.tried:
                    row["oracle_tried"] = [[a.x_m, a.y_m, a.width_mm, a.depth_m, m, f] for a, m, f in d.tried]
            except Exception as e:  # noqa: BLE001  (kept as a flagged row, never dropped)
                row.update(
                    lifted_mass_g=math.nan,
                    load_mass_g=math.nan,
                    flagged=True,
                    warnings=sample.exception_json(e),
                )
            atomic_write_text(trial_path(out, target, k), json.dumps(row, default=float))
    return len(todo)


def _portion_row(cfg: BenchConfig, snap, ep, policy, target_g: float, seed: int, view=None) -> dict:
    """One portion (noodlesim.portion) toward ``target_g`` on the pile, as a trial row: ``lifted_mass_g``
    is the tray's mass (the outcome), ``load_mass_g`` the scale's sum (what the policy believed),
    ``grasps`` and ``portion_wall_s`` the portion's cost; ``portion`` lists the grasps."""
    from noodlesim.portion import run_portion

    try:
        pcfg = cfg.portion_config(target_g)
        res = run_portion(snap, policy, pcfg, seed, ep.config, scene=ep.scene, view=view)
    except Exception as e:  # noqa: BLE001  (kept as a flagged row, never dropped)
        return {
            "lifted_mass_g": math.nan,
            "load_mass_g": math.nan,
            "flagged": True,
            "warnings": sample.exception_json(e),
        }
    first = res.grasps[0] if res.grasps else None
    warnings: dict = {}
    for g in res.grasps:
        warnings.update(g.warnings)
    return {
        **(first.action if first else {}),
        "predicted_mean_g": first.predicted_mean_g if first else math.nan,
        "predicted_std_g": math.nan,
        "objective": math.nan,
        "n_candidates": 0,
        "decision_wall_s": float(np.mean([g.decision_wall_s for g in res.grasps])) if res.grasps else 0.0,
        "lifted_mass_g": res.tray_mass_g,
        "load_mass_g": res.scale_total_g,
        "n_clear": sum(len(g.tray_rows) for g in res.grasps),
        "n_dangling": 0,
        "flagged": res.flagged,
        "warnings": sample.warnings_json(warnings),
        "outcome_stored": False,
        "episode_wall_s": float(sum(g.episode_wall_s for g in res.grasps)),
        "grasps": len(res.grasps),
        "portion_wall_s": res.wall_s,
        "portion_stop": res.stop,
        "portion": [
            {k: v for k, v in vars(g).items() if k not in ("warnings",)}
            | {"warnings": sample.warnings_json(g.warnings)}
            for g in res.grasps
        ],
    }


def prepare(out: Path, cfg: BenchConfig, resume: bool) -> None:
    """Starts the benchmark in ``out`` (no file there yet) or, with ``resume``, checks it holds this config."""

    def differences(stored: dict, requested: dict) -> list[str]:
        old = upgrade_config(stored)
        if same_run(out, stored, cfg.run):  # the folders moved together: the same run at another path
            old["run"] = requested["run"]
        return io.config_differences(old, requested)

    try:
        io.RunDir(out, "config.json", noun="benchmark").open(
            cfg.to_dict(), resume, differences=differences, text=json.dumps(cfg.record(out), indent=2)
        )
    except io.RunDirError as e:
        raise BenchError(str(e)) from None


def run_bench(
    out: str | Path,
    cfg: BenchConfig,
    workers: int = 1,
    resume: bool = False,
    estimator: WeightEstimator | None = None,
    progress: bool = False,
    pile_cache: str | Path | None = None,
    outcome_cache: str | Path | None = None,
    backend: Backend = "local",
    ray_address: str | None = None,
) -> dict:
    """Runs (or completes) the benchmark in ``out`` and writes its reports. ``estimator``: an in-memory
    :class:`~noodlesim.estimator.WeightEstimator` instead of ``cfg.run`` (``workers == 1`` and the local
    backend only). ``backend``: ``local``, ``workers`` processes on this machine; ``ray``, one task per pile
    on a Ray cluster (``ray_address``; default a local Ray instance of ``workers`` CPUs), where ``out``,
    ``cfg.run`` and the caches must be paths that every node reads at the same place (results do not
    depend on the backend). ``pile_cache``:
    a directory where settled piles are looked up and stored, shared between benchmarks (results do
    not depend on it: a cached pile is used only if its seed and scene config match). ``outcome_cache``: a
    directory of episode outcomes shared between benchmarks on the same piles (results do not depend on it
    either: an outcome is keyed by snapshot, episode config, action and versions)."""
    check_backend(backend, BenchError)
    if estimator is not None and (workers > 1 or backend != "local"):
        raise BenchError("--workers, --backend: an in-memory estimator needs workers=1 and the local backend")
    cache = str(Path(pile_cache).resolve()) if pile_cache else None
    outcomes = str(Path(outcome_cache).resolve()) if outcome_cache else None
    if cfg.run and cfg.seed in calibration_bench_seeds(cfg.run):
        raise BenchError(
            f"--seed {cfg.seed}: the run {cfg.run} was calibrated on trials of these very piles; "
            "benchmark it on piles of another seed"
        )
    if cfg.grasp_policy == CUSTOM_POLICY:  # before any file or worker: a bad factory fails once, here
        check_factory_source(cfg)
        try:
            policy_factory(str(cfg.policy_factory), dict(cfg.policy_options))
        except PolicyError as e:
            raise BenchError(str(e)) from None
    out = Path(out)
    prepare(out, cfg, resume)
    piles = [k for k in range(cfg.trials) if any(not trial_path(out, t, k).is_file() for t in cfg.targets_g)]
    t0 = time.perf_counter()
    from tqdm import tqdm

    bar = tqdm(
        total=cfg.trials,
        initial=cfg.trials - len(piles),
        unit="pile",
        disable=not progress,
        desc=f"bench {cfg.policy} ({len(cfg.targets_g)} targets per pile)",
    )
    if backend == "ray" and piles:
        from noodlesim.ray_tasks import RayUnavailable, run_tasks

        try:
            calls = [(str(out.resolve()), k, cache, outcomes, os.getcwd()) for k in piles]
            run_tasks(_ray_pile, calls, workers, ray_address, on_done=lambda _: bar.update(1))
        except RayUnavailable as e:
            raise BenchError(str(e)) from None
    elif workers <= 1 or len(piles) <= 1:
        for k in piles:
            run_pile(str(out), k, estimator, cache, outcomes)
            bar.update(1)
    else:
        ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker) as pool:
            futs = {pool.submit(run_pile, str(out), k, None, cache, outcomes): k for k in piles}
            for f in as_completed(futs):
                f.result()
                bar.update(1)
    bar.close()
    summary = write_reports(out, cfg)
    summary["wall_s"] = time.perf_counter() - t0
    summary["piles_run_now"] = len(piles)
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, default=float))
    return summary
