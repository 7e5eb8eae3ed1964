"""Dataset generation: planning, piles on demand, shard tasks, local and Ray backends.

Unit of work: the shard. Shard ``i`` holds samples ``[i*S, (i+1)*S)``; it is complete iff
``data/shard-{i:06d}.parquet`` exists (written by :mod:`noodlesim.dataset.writer`: atomically, after
its sidecar ``meta/shards/shard-{i:06d}.json`` with its sha256 and row count), so ``--resume``
regenerates exactly the missing shards. A task needs only the dataset directory and the shard index:
it reads the config from ``meta/info.json``. A sample is a :class:`noodlesim.sample.SampleRow`.

Randomness: sample ``k``'s action comes from ``np.random.default_rng(sample_seed(seed, k))``, pile
``p``'s PileConfig seed is ``pile_seed(seed, p)``, both from ``numpy.random.SeedSequence(seed,
spawn_key=(stream, index))`` (the streams of :mod:`noodlesim.io`). Nothing depends on the worker
count, the order in which shards run, or whether a pile was built by this process or loaded from
disk, so any schedule and any number of interruptions give the same rows (``wall_time_s`` aside).

Piles: :class:`noodlesim.dataset.piles.DatasetPiles` (built on demand under a per-pile lock, files
byte-reproducible, reused iff their recorded hashes match).
"""

from __future__ import annotations

import functools
import json
import multiprocessing as mp
import os
import queue as queue_mod
import re
import signal
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path

import noodlesim  # first: MUJOCO_GL=egl before mujoco, numpy off its AVX-512 kernels
from noodlesim import io, sample
from noodlesim.action import Action, ActionSpace
from noodlesim.config import BinConfig, ConfigError, literal_values, preset_name
from noodlesim.dataset import actions, schema, writer
from noodlesim.dataset.config import DEFAULT_SHARD_ORDER, GenerationConfig, ShardOrder
from noodlesim.dataset.piles import DatasetPiles, pile_seed
from noodlesim.ray_tasks import DEFAULT_BACKEND, Backend, check_backend
from noodlesim.sample import SampleContext, SampleRow


class GenerationError(RuntimeError):
    """The dataset directory or its stored config does not allow this run; the message says why."""


class GenerationFailed(GenerationError):
    """A shard task raised; the shards completed so far are kept and ``--resume`` continues."""


# ----------------------------------------------------------------------------------------- seeds
def sample_seed(seed: int, sample_index: int) -> int:
    """Seed of sample ``sample_index``'s action draw (:data:`noodlesim.io.SAMPLE_ACTION_STREAM`)."""
    return io.stream_seed(seed, io.SAMPLE_ACTION_STREAM, sample_index)


def sample_action(space: ActionSpace, bin_: BinConfig, seed: int) -> Action:
    """The paper's random action (:func:`noodlesim.dataset.actions.sample_uniform`)."""
    return actions.sample_uniform(space, bin_, seed)


def dataset_action(cfg: GenerationConfig, sample_index: int) -> tuple[str, Action]:
    """(sampler name, action) of sample ``sample_index``: what generate draws and replay checks."""
    sampler = cfg.sampler_of(sample_index)
    seed = sample_seed(cfg.seed, sample_index)
    space, bin_ = cfg.episode.action_space, cfg.scene.bin
    if sampler == "covering":
        fit = cfg.covering_fit
        assert fit is not None  # GenerationConfig requires a fit with actions covering
        return sampler, actions.sample_covering(space, bin_, seed, fit)
    return sampler, actions.sample_uniform(space, bin_, seed)


def fit_from_pilot(pilot: str | Path, scene, space: ActionSpace) -> actions.CoveringFit:
    """The covering fit from a pilot dataset of uniform grasps on the same scene (its unflagged uniform
    rows). Raises GenerationError naming what does not match."""
    from noodlesim.config import SceneConfig
    from noodlesim.dataset.summarize import read_scalars

    info, cols, _ = read_scalars(pilot)
    pilot_scene = SceneConfig.from_dict(info["generation"]["scene"])
    if pilot_scene != scene:
        raise GenerationError(
            f"--pilot {pilot}: its scene ({info.get('scene_preset', 'custom')}) is not this "
            f"dataset's ({preset_name(scene) or 'custom'}); a covering fit holds for one scene only"
        )
    keep = (cols["action_sampler"] == "uniform") & ~cols["flagged"].astype(bool)
    try:
        return actions.fit_covering(
            cols["width_mm"][keep],
            cols["depth_m"][keep],
            cols["lifted_mass_g"][keep],
            space,
            pilot=f"{Path(pilot).name}: {int(keep.sum())} uniform grasps, model {info['model_hash'][:12]}",
        )
    except ConfigError as e:
        raise GenerationError(f"--pilot {pilot}: {e}") from e


# ----------------------------------------------------------------------------------------- meta
def asset_hashes() -> dict[str, str]:
    """``{path under assets/: sha256}`` of every asset file, sorted, hidden files and folders left out."""
    from noodlesim import assets

    root = Path(assets.ASSETS_DIR)
    return {
        str(p.relative_to(root)): io.sha256_file(p)
        for p in sorted(root.rglob("*"))
        if p.is_file() and not any(part.startswith(".") for part in p.relative_to(root).parts)
    }


ASSET_DOCUMENTS = frozenset({"README.md", "CHANGELOG.md", "LICENSE"})


def model_asset_hashes(hashes: dict[str, str]) -> dict[str, str]:
    """The entries of :func:`asset_hashes` (``{path under assets/: sha256}``) that can change a model:
    every file but the folders' documents (``README.md``, ``CHANGELOG.md``, ``LICENSE``) and pictures
    (``.png``) that no asset XML names in a ``file=`` attribute. A dataset records every file's hash;
    ``--resume``, ``validate`` and ``replay`` compare these only, so that correcting an asset's README
    does not read as a changed model."""
    named = _files_named_by_asset_xml()
    return {
        k: v
        for k, v in hashes.items()
        if (name := k.rsplit("/", 1)[-1]) not in ASSET_DOCUMENTS and (not name.endswith(".png") or name in named)
    }


@functools.cache
def _files_named_by_asset_xml() -> frozenset[str]:
    """Base names of the files the asset XMLs name in ``file=`` attributes (meshes, textures, includes)."""
    from noodlesim import assets

    return frozenset(
        m.group(1).rsplit("/", 1)[-1]
        for xml in Path(assets.ASSETS_DIR).rglob("*.xml")
        for m in re.finditer(r'\bfile="([^"]+)"', xml.read_text())
    )


def asset_changes(stored: dict[str, str], here: dict[str, str] | None = None) -> list[str]:
    """Paths under assets/ whose model files (:func:`model_asset_hashes`) differ between a dataset's
    recorded ``asset_hashes`` and ``here`` (default: this installation's), sorted."""
    a, b = model_asset_hashes(stored), model_asset_hashes(asset_hashes() if here is None else here)
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))


def build_info(cfg: GenerationConfig) -> dict:
    """meta/info.json: deterministic for a config and an installation (no timestamps)."""
    from noodlesim.rendering import camera_model
    from noodlesim.scene import build_scene, new_data

    import mujoco

    scene = build_scene(cfg.scene)
    cam = cfg.scene.camera
    camera = camera_model(scene.model, new_data(scene), "top", cam.width_px, cam.height_px).to_dict()
    camera.update(name="top", crop_px=cam.crop_px, crop_side_m=cam.crop_side_m, height_m=cam.height_m)
    strip_mass_g = 1e3 * cfg.scene.strip.mass_kg
    # Strips that differ (StripConfig's spreads): the nominal strip mass stays, the pile weighs its own
    # strips, and the range says how far one strip may be from the nominal.
    varies = cfg.scene.strip.varies
    masses_g = 1e3 * scene.strip_mass_kg
    spread = {"strip_mass_range_g": [float(masses_g.min()), float(masses_g.max())]} if varies else {}
    return {
        "format": "noodlesim grasp dataset, see docs/dataset_format.md",
        "schema_version": schema.SCHEMA_VERSION,
        "n_samples": cfg.samples,
        "samples_per_pile": cfg.samples_per_pile,
        "samples_per_shard": cfg.samples_per_shard,
        "n_shards": cfg.n_shards,
        "n_piles": cfg.n_piles,
        "seed": cfg.seed,
        "generation": cfg.to_dict(),
        # The named scene preset the config equals (noodlesim.config.SCENE_PRESETS), or "custom".
        "scene_preset": preset_name(cfg.scene) or "custom",
        "mujoco_version": mujoco.__version__,
        "noodlesim_version": noodlesim.__version__,
        # Every pile has the same scene config (piles differ only in their seed), so one model.
        "model_hash": scene.model_hash,
        "asset_hashes": asset_hashes(),
        "camera": camera,
        "strip_mass_g": strip_mass_g,
        "pile_mass_g": float(masses_g.sum()) if varies else strip_mass_g * cfg.scene.strips,
        **spread,
        "depth_png": {"units_per_m": sample.DEPTH_UNITS_PER_M, "max_value": sample.DEPTH_MAX_VALUE},
        "columns": schema.columns_info(),
        "nondeterministic_columns": list(schema.NONDETERMINISTIC_COLUMNS),
    }


# Keys of info.json that must agree for --resume (everything else follows from them).
RESUME_KEYS = ("schema_version", "generation", "mujoco_version", "noodlesim_version", "model_hash", "asset_hashes")


def read_info(root: str | Path) -> dict:
    """The dataset's ``meta/info.json``; GenerationError if it is missing or unreadable."""
    path = schema.Layout(root).info
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise GenerationError(f"{path}: missing (not a noodlesim dataset, or its generation never started)") from None
    except (OSError, ValueError) as e:
        raise GenerationError(f"{path}: unreadable ({e})") from e


def config_from_info(info: dict) -> GenerationConfig:
    """The dataset's GenerationConfig as it ran (stored configs from before a field take the value they
    ran with, :func:`noodlesim.episode.config.upgrade_episode`). GenerationError naming
    ``meta/info.json``'s ``generation`` (and the field) if it is missing or not a valid config."""
    from noodlesim.episode.config import upgrade_episode

    stored = info.get("generation") if isinstance(info, dict) else None
    if not isinstance(stored, dict):
        raise GenerationError(
            "meta/info.json: 'generation' must be the generation config (a JSON object), got "
            f"{type(stored).__name__ if stored is not None else 'nothing'}"
        )
    gen = dict(stored)
    try:
        gen["episode"] = upgrade_episode(gen.get("episode", {}))
        return GenerationConfig.from_dict(gen)
    except Exception as e:  # noqa: BLE001  (stored input: whatever fails to build it makes it invalid)
        raise GenerationError(f"meta/info.json: 'generation' is not a valid config ({type(e).__name__}: {e})") from e


def _resume_differences(stored: dict, info: dict) -> list[str]:
    """Differences of the RESUME_KEYS between a stored info.json and this run's."""
    stored = dict(stored)
    try:  # the stored config resolved: fields added since it was written take their defaults
        stored["generation"] = config_from_info(stored).to_dict()
    except GenerationError:  # an unreadable stored config shows up as a difference
        pass
    if isinstance(stored.get("asset_hashes"), dict):  # compared on the model files (documents left out)
        stored["asset_hashes"] = model_asset_hashes(stored["asset_hashes"])
    info = {**info, "asset_hashes": model_asset_hashes(info["asset_hashes"])}
    diffs = []
    for key in RESUME_KEYS:
        diffs += io.config_differences(
            json.loads(json.dumps(stored.get(key, "<missing>"))), json.loads(json.dumps(info[key])), key
        )
    return diffs


def prepare(root: str | Path, cfg: GenerationConfig, resume: bool) -> tuple[dict, list[int]]:
    """Creates (or, with ``resume``, checks) the dataset directory; returns info and the shards to do."""
    lay = schema.Layout(root)
    info = build_info(cfg)
    run_dir = io.RunDir(lay.root, "meta/info.json", noun="dataset")
    try:
        stored = run_dir.open(info, resume, differences=_resume_differences, why="a different config or installation")
    except io.RunDirError as e:
        raise GenerationError(str(e)) from None
    if stored is not None:
        io.remove_stray_temps(lay.meta, lay.meta / "shards", lay.data, lay.piles)
    for d in (lay.meta, lay.data, lay.piles):
        d.mkdir(parents=True, exist_ok=True)
    todo = [i for i in range(cfg.n_shards) if not lay.shard(i).exists()]
    return info, todo


# ----------------------------------------------------------------------------------------- worker
_WORKER: dict = {}  # per process: the compiled full scene and the top camera, reused across piles
_PROGRESS = None  # per process: a multiprocessing queue that gets 1 per finished sample, or None


def _init_worker(progress_queue=None) -> None:
    global _PROGRESS
    os.environ.setdefault("MUJOCO_GL", "egl")
    _PROGRESS = progress_queue


def _scene_and_camera(cfg: GenerationConfig):
    from noodlesim.rendering import RgbdCamera
    from noodlesim.scene import build_scene

    key = cfg.scene.to_json()
    if _WORKER.get("key") != key:
        if "camera" in _WORKER:
            _WORKER["camera"].close()
        scene = build_scene(cfg.scene)
        _WORKER.update(key=key, scene=scene, camera=RgbdCamera(scene.model, cfg.scene.camera))
    return _WORKER["scene"], _WORKER["camera"]


def sample_context(cfg: GenerationConfig, k: int) -> SampleContext:
    """Sample ``k``'s indices, seeds and drawn action: everything of its row but the episode."""
    p = k // cfg.samples_per_pile
    sampler, action = dataset_action(cfg, k)
    return SampleContext(k, p, pile_seed(cfg.seed, p), sample_seed(cfg.seed, k), action, sampler)


def run_sample(ep, cfg: GenerationConfig, k: int) -> SampleRow:
    """One sample on an open Episode of its pile: the action from its seed, the episode, the row."""
    from noodlesim.rendering import crop_rgbd

    context = sample_context(cfg, k)
    action = context.action
    t0 = time.perf_counter()
    try:
        result = ep.run(action)
    except Exception as e:  # noqa: BLE001  (recorded in the row's warnings)
        crop = crop_rgbd(ep.frame, action.x_m, action.y_m, cfg.scene.camera)
        return SampleRow.failed(context, e, crop, time.perf_counter() - t0)
    return SampleRow.from_episode(context, result)


def run_shard(root: str, shard: int) -> dict:
    """The task: makes shard ``shard`` of the dataset at ``root`` (a no-op if it exists)."""
    from noodlesim.episode import Episode

    lay = schema.Layout(root)
    if lay.shard(shard).exists():
        return {"shard_index": shard, "rows": 0, "skipped": True}
    if problem := noodlesim.numpy_kernel_problem():  # rows of this process would be another dataset's
        raise GenerationError(f"shard {shard} not made: {problem}")
    info = read_info(root)
    cfg = config_from_info(info)
    scene, camera = _scene_and_camera(cfg)
    piles = DatasetPiles(lay, cfg, scene, camera, info["model_hash"])
    t0, cpu0 = time.perf_counter(), time.process_time()
    samples = cfg.shard_range(shard)
    rows: list[SampleRow] = []
    piles_built = []
    for p in sorted({k // cfg.samples_per_pile for k in samples}):
        snap, built = piles.ensure(p)
        if built:
            piles_built.append(p)
        with Episode(snap, cfg.episode, scene=scene, camera=camera) as ep:
            for k in samples:
                if k // cfg.samples_per_pile == p:
                    rows.append(run_sample(ep, cfg, k))
                    if _PROGRESS is not None:
                        _PROGRESS.put(1)
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    # cpu_s: this process's CPU seconds (all its threads), the per-core cost whatever shared the machine
    extra = {"piles_built": piles_built, "wall_s": wall, "cpu_s": cpu, "pid": os.getpid()}
    sidecar = writer.write_shard(lay, shard, rows, extra)
    return {"shard_index": shard, "rows": sidecar["rows"], "skipped": False, "wall_s": wall}


# ----------------------------------------------------------------------------------------- backends
def _bar(total: int, initial: int, progress: bool):
    from tqdm import tqdm

    return tqdm(
        total=total,
        initial=initial,
        unit="sample",
        desc="generating",
        disable=not progress,
        smoothing=0.1,
        dynamic_ncols=True,
    )


def _run_local(root: str, todo: list[int], workers: int, bar) -> None:
    ctx = mp.get_context("spawn")  # MuJoCo's EGL contexts are not fork-safe
    progress_queue = ctx.Queue()  # workers put 1 per finished sample: a per-sample progress bar

    def drain() -> None:
        try:
            while True:
                progress_queue.get_nowait()
                bar.update(1)
        except queue_mod.Empty:
            pass

    with ProcessPoolExecutor(
        max_workers=workers, mp_context=ctx, initializer=_init_worker, initargs=(progress_queue,)
    ) as pool:
        pending = {pool.submit(run_shard, root, i): i for i in todo}
        try:
            while pending:
                done, _ = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
                drain()
                for f in done:
                    pending.pop(f)
                    f.result()  # raises the worker's exception here
        except BaseException:
            # Interrupted (Ctrl-C, SIGTERM) or a worker failed: stop the workers too, or they would go on
            # writing shards as orphans. A shard is written atomically, so killing one mid-shard loses
            # only that shard's unfinished work, which --resume redoes.
            for f in pending:
                f.cancel()
            for proc in list((pool._processes or {}).values()):
                proc.terminate()
            raise
        drain()


def _run_ray(root: str, todo: list[int], workers: int, bar, address: str | None) -> None:
    from noodlesim.ray_tasks import RayUnavailable, run_tasks

    try:
        run_tasks(run_shard, [(root, i) for i in todo], workers, address, on_done=lambda r: bar.update(r["rows"]))
    except RayUnavailable as e:
        raise GenerationError(str(e)) from None


def shard_order(cfg: GenerationConfig, todo: list[int], order: str = DEFAULT_SHARD_ORDER) -> list[int]:
    """The shards of ``todo`` in the order they are made. ``index``: ascending. ``alternate`` (the
    default): one shard of each action sampler's part in turn (uniform, covering, uniform, ...; a shard
    counts as its first sample's), each part ascending, so that a dataset read while it generates holds
    both samplers in about equal numbers; with one sampler it is ascending. The order never changes the
    data: rows depend only on the seed and their index."""
    if order not in literal_values(ShardOrder):
        raise GenerationError(f"shard order: must be one of {', '.join(literal_values(ShardOrder))}, got {order!r}")
    if order == "index":
        return sorted(todo)
    parts: dict[str, list[int]] = {}
    for i in sorted(todo):
        parts.setdefault(cfg.sampler_of(cfg.shard_range(i)[0]), []).append(i)
    queues = list(parts.values())
    return [q[k] for k in range(max(map(len, queues), default=0)) for q in queues if k < len(q)]


def _raise_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def generate(
    root: str | Path,
    cfg: GenerationConfig,
    workers: int = 1,
    backend: Backend = DEFAULT_BACKEND,
    resume: bool = False,
    progress: bool = True,
    ray_address: str | None = None,
    order: str = DEFAULT_SHARD_ORDER,
) -> dict:
    """Makes (or completes) the dataset at ``root``, its shards in ``order`` (:func:`shard_order`);
    returns a summary dict."""
    check_backend(backend, GenerationError)
    root = Path(root)
    info, todo = prepare(root, cfg, resume)
    todo = shard_order(cfg, todo, order)
    lay = schema.Layout(root)
    done_before = sum(len(cfg.shard_range(i)) for i in range(cfg.n_shards) if i not in set(todo))
    t0 = time.perf_counter()
    if todo:
        workers = max(1, min(workers, len(todo)))
        bar = _bar(cfg.samples, done_before, progress)
        previous_sigterm = None
        if threading.current_thread() is threading.main_thread():
            # SIGTERM (kill, a cluster scheduler) stops the workers like Ctrl-C does (see _run_local).
            previous_sigterm = signal.signal(signal.SIGTERM, _raise_interrupt)
        try:
            if backend == "local":
                _run_local(str(root.resolve()), todo, workers, bar)
            else:
                _run_ray(str(root.resolve()), todo, workers, bar, ray_address)
            bar.n = cfg.samples
            bar.refresh()
        except GenerationError:
            raise
        except Exception as e:  # noqa: BLE001  (a worker's error, re-raised with what to do)
            done = sum(lay.shard(i).exists() for i in range(cfg.n_shards))
            raise GenerationFailed(
                f"a shard task failed ({type(e).__name__}: {e}); the {done} complete shards "
                f"of {cfg.n_shards} are kept, and the same command with --resume continues"
            ) from e
        finally:
            bar.close()
            if previous_sigterm is not None:
                signal.signal(signal.SIGTERM, previous_sigterm)
    missing = [i for i in range(cfg.n_shards) if not lay.shard(i).exists()]
    if not missing and lay.locks.exists():
        for f in lay.locks.iterdir():
            f.unlink(missing_ok=True)
        lay.locks.rmdir()
    return {
        "samples": cfg.samples,
        "shards": cfg.n_shards,
        "piles": cfg.n_piles,
        "shards_made": len(todo),
        "samples_before": done_before,
        "missing_shards": missing,
        "wall_s": time.perf_counter() - t0,
        "workers": workers,
        "backend": backend,
        "shard_order": order,
    }
