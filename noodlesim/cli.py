"""The ``noodlesim`` command line.

noodlesim pile --strips 200 --seed 0 --out pile.npz
noodlesim render pile.npz --out frame.png
noodlesim demo --out runs/demo
noodlesim generate --samples 20000 --out DIR [--workers N] [--backend local|ray] [--resume]
noodlesim validate DIR
noodlesim info                       # versions, rendering, GPU: for bug reports
noodlesim replay DIR --sample K [--video out.mp4]
noodlesim summarize DIR
noodlesim bench --policy paper --run RUN --targets 10,20,30 --trials 100 --out DIR [--workers N] [--resume]
noodlesim compare BENCH_A BENCH_B ... --out DIR   # side by side on the piles they share, paired
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import noodlesim
from noodlesim.bench import BenchConfig
from noodlesim.cli_options import SCENE_FIELD_OPTIONS, click_option, field_spec, scene_changes
from noodlesim.config import (
    DEFAULT_SCENE,
    ConfigError,
    PileConfig,
    SceneConfig,
    ScenePresetName,
    literal_values,
    scene_preset,
)
from noodlesim.config import preset_name as scene_preset_name
from noodlesim.dataset.config import DEFAULT_SHARD_ORDER, GenerationConfig, ShardOrder
from noodlesim.episode import EpisodeConfig
from noodlesim.policy import CUSTOM_POLICY, LEARNED_POLICIES
from noodlesim.ray_tasks import BACKENDS, DEFAULT_BACKEND
from noodlesim.sensor import SensorName

import click

# The option of each config field that a command line sets, for the errors of the configs (a
# ConfigError names the field; a field not here is looked up by its dotted parents, e.g. every
# covering.* field by "covering").
FLAG_OF_FIELD = {
    # the scene options (SceneConfig, StripConfig, PhysicsConfig) and the pile seed (PileConfig)
    "scene": "--scene",
    "strips": "--strips",
    **{o.path: o.flag for o in SCENE_FIELD_OPTIONS},
    "seed": "--seed",
    # generate (GenerationConfig, EpisodeConfig, CoveringFit)
    "generation.samples": "--samples",
    "generation.samples_per_pile": "--samples-per-pile",
    "generation.samples_per_shard": "--samples-per-shard",
    "generation.seed": "--seed",
    "generation.scene.strips": "--strips",
    "generation.actions": "--actions",
    "generation.uniform_samples": "--uniform-samples",
    "generation.covering": "--pilot",
    "covering": "--pilot",
    "episode.fidelity": "--fidelity",
    "episode.lifted_label": "--lifted-label",
    # bench (BenchConfig; its seed, strips, section and segments are above)
    "policy": "--policy",
    "policy_factory": "--policy-factory",
    "policy_options": "--policy-option",
    "run": "--run",
    "targets_g": "--targets",
    "trials": "--trials",
    "fidelity": "--fidelity",
    "lifted_label": "--lifted-label",
    "oracle_budget": "--oracle-budget",
    "oracle_search": "--oracle-search",
    "depths_m": "--depths",
    "portion_inner": "--portion-inner",
    "portion_tolerance_g": "--portion-tolerance-g",
    "portion_max_grasps": "--portion-max-grasps",
    "portion_undershoot": "--portion-undershoot",
    "portion_shed_speed_mm_s": "--portion-shed-speed-mm-s",
    "portion_overshoot": "--portion-overshoot",
    "portion_overshoot_max_g": "--portion-overshoot-max-g",
    "portion_shed_max_s": "--portion-shed-max-s",
    "portion_shed_stage_g": "--portion-shed-stage-g",
    "portion_transfer_lift_m": "--portion-transfer-lift-m",
    "portion_shed_regrip": "--portion-shed-regrip",
    "portion_shed_aim": "--portion-shed-aim",
    "portion_still_g": "--portion-still-g",
    "portion_transfer_still_windows": "--portion-transfer-still-windows",
}


def flag_of(field: str) -> str | None:
    """The option that sets config field ``field`` (FLAG_OF_FIELD), or None."""
    parts = field.split(".")
    for n in range(len(parts), 0, -1):
        flag = FLAG_OF_FIELD.get(".".join(parts[:n]))
        if flag is not None:
            return flag
    return None


@contextlib.contextmanager
def options_of_config_errors() -> Iterator[None]:
    """A ConfigError raised inside becomes a usage error (exit 2) naming the option of its field."""
    try:
        yield
    except ConfigError as e:
        flag = flag_of(e.field)
        if flag is None:
            raise click.UsageError(str(e)) from e
        raise click.BadParameter(str(e), param_hint=[flag]) from e


def _fail(message: str) -> None:
    raise click.UsageError(message)


def _scene_config(scene: str | SceneConfig, strips: int | None = None, **field_options: Any) -> SceneConfig:
    """The preset ``scene`` (a name, or a scene config) with the options given on the command line (None:
    the preset's value); ``field_options`` are :func:`scene_options`' strip and physics parameters
    (``noodlesim.cli_options.SCENE_FIELD_OPTIONS``, e.g. ``curl_radius_mm``, ``young_mpa``, ``impratio``)."""
    import dataclasses

    preset = scene_preset(scene) if isinstance(scene, str) else scene
    changes = scene_changes(field_options)
    with options_of_config_errors():
        return dataclasses.replace(
            preset,
            strips=preset.strips if strips is None else strips,
            strip=dataclasses.replace(preset.strip, **changes["strip"]),
            physics=dataclasses.replace(preset.physics, **changes["physics"]),
        )


def _make_and_save_pile(scene_config: SceneConfig, seed: int, out: Path, progress: bool) -> dict:
    from noodlesim import snapshot
    from noodlesim.pile import PileError, make_pile

    with options_of_config_errors():
        pile_config = PileConfig(seed=seed)
    t0 = time.perf_counter()
    try:
        pile = make_pile(scene_config, pile_config, progress=progress)
    except PileError as e:
        _fail(str(e))
    report = pile.report.to_dict()
    report["build_and_settle_wall_s"] = time.perf_counter() - t0
    snapshot.save(out, snapshot.capture(pile.scene, pile.data, pile_config, report))
    status = "settled" if pile.report.settled else "NOT settled (max_settle_s reached)"
    click.echo(
        f"{scene_config.strips} strips {status} in {pile.report.settle_time_s:.2f} sim s "
        f"({report['build_and_settle_wall_s']:.1f} s wall), rms speed {1e3 * pile.report.rms_speed_m_s:.2f} mm/s"
        + (f", MuJoCo warnings {pile.report.warnings}" if pile.report.warnings else "")
        + f" -> {out}"
    )
    strip = scene_config.strip
    if strip.varies:
        f = strip.material_factors(scene_config.strips)
        mass_g, mu, e_mpa = 1e3 * strip.mass_kg * f[:, 0], strip.friction * f[:, 1], strip.young_pa / 1e6 * f[:, 2]
        click.echo(
            f"strips differ (material seed {strip.material_seed}): mass {mass_g.min():.2f}-{mass_g.max():.2f} g, "
            f"friction {mu.min():.2f}-{mu.max():.2f}, Young's modulus {e_mpa.min():.3g}-{e_mpa.max():.3g} MPa"
        )
    return report


def _load_snapshot(path: Path):
    from noodlesim import snapshot

    try:
        return snapshot.restore(snapshot.load(path))
    except snapshot.SnapshotError as e:
        _fail(str(e))


def _render_snapshot(
    path: Path, out: Path, ply: Path | None = None, sensor_noise: str = "none", noise_seed: int = 0
) -> dict:
    from noodlesim import sensor
    from noodlesim.rendering import RgbdCamera, depth_colormap

    import numpy as np
    from PIL import Image, PngImagePlugin

    scene, data = _load_snapshot(path)
    cfg = scene.config
    with RgbdCamera(scene.model, cfg.camera) as cam:
        frame = cam.render(data)
    noise = sensor.sensor_preset(sensor_noise)
    frame = sensor.observe(frame, noise, np.random.default_rng(noise_seed))
    floor_depth = cfg.camera.height_m
    near = floor_depth - cfg.bin.wall_height_m
    side_by_side = np.concatenate([frame.rgb, depth_colormap(frame.depth_m, near, floor_depth)], axis=1)
    meta = {
        "snapshot": str(path),
        "camera": frame.camera.to_dict(),
        "left": "RGB",
        "right": f"depth colour map (turbo), red = {near:.3f} m, blue = {floor_depth:.3f} m (bin floor)",
        "scene_config": cfg.to_dict(),
        "model_hash": scene.model_hash,
        "noodlesim_version": noodlesim.__version__,
        "sensor_noise": {"preset": sensor_noise, "seed": noise_seed, **noise.to_dict()},
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    info = PngImagePlugin.PngInfo()
    info.add_text("noodlesim", json.dumps(meta))
    Image.fromarray(side_by_side).save(out, pnginfo=info)
    out.with_suffix(".json").write_text(json.dumps(meta, indent=2))
    np.save(out.with_suffix(".depth.npy"), frame.depth_m)
    click.echo(f"rendered {frame.rgb.shape[1]}x{frame.rgb.shape[0]} RGB-D -> {out} (+ .json, .depth.npy)")
    if ply is not None:
        from noodlesim.export import export_ply

        cloud = export_ply(frame, ply)
        click.echo(f"point cloud of the frame (world frame, m, RGB colours) -> {cloud}")
    return meta


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(noodlesim.__version__, prog_name="noodlesim")
def main() -> None:
    """noodlesim: target-weight picking of tangled rubber strips in MuJoCo."""


FIDELITY_HELP = "Episode fidelity: full simulates the whole pile, local only the strips a grasp can move."
LIFTED_LABEL_HELP = (
    "The body-mass label: carried counts the strips clear of the pile that the gripper carries; clear "
    "counts every strip clear of the pile (the rule of datasets made before the carried label, which also "
    "counted strips left on the bin's rim and strips falling out of the fingers)."
)
SECTION_HELP = "Rod cross-section: box (flat strip, faithful) or circle (cheaper)."


_SCENE_FIELD_OPTION_HELP = {
    "section": SECTION_HELP,
    "segments": "Rod segments per strip.",
    "curl_radius_m": "Rest curl radius of the strips in mm, 0 for straight strips.",
    "young_pa": "Young's modulus of the strips in MPa: their bending stiffness.",
    "friction": "Friction coefficient of the strips.",
    "mass_spread": "Strips differ: each strip's mass is the nominal times a factor drawn once per scene within "
    "+/- this share (0.1: +/-10%), so labels are no longer whole numbers of strips (0 for every preset).",
    "friction_spread": "Each strip's friction within +/- this share of --friction (0 for every preset).",
    "young_spread": "Each strip's Young's modulus within +/- this share (0 for every preset).",
    "material_seed": "Seed of the strips' material draws (the spreads above; one model serves every pile).",
    "cone": "MuJoCo's friction cone; elliptic with --impratio 10 slows the creep of a resting pile tenfold "
    "(every preset: pyramidal).",
    "impratio": "MuJoCo's ratio of friction to normal contact impedance, above 1 only with elliptic cones "
    "(every preset: 1).",
}


def scene_options(scene_default: str | None = DEFAULT_SCENE, scene_help: str = ""):
    """--scene PRESET and the strip options that override it (each defaults to the preset's value); with
    ``scene_default`` None the command resolves the preset itself (``scene_help`` says how)."""
    preset = " [default: the preset's]"
    options = [
        click.option(
            "--scene",
            type=click.Choice(literal_values(ScenePresetName)),
            default=scene_default,
            show_default=scene_default is not None,
            help="Scene preset (noodlesim.config.SCENE_PRESETS); the options below override it." + scene_help,
        ),
        click_option(SceneConfig, "strips", default=None, help="Number of strips in the bin." + preset),
        *(
            click_option(o.config_class, o.field, o.flag, default=None, help=_SCENE_FIELD_OPTION_HELP[o.field] + preset)
            for o in SCENE_FIELD_OPTIONS
        ),
    ]

    def decorate(command):
        for option in reversed(options):
            command = option(command)
        return command

    return decorate


SCENE_OPTIONS = scene_options()  # --scene (default DEFAULT_SCENE) and the strip and physics options over it

SEED = click_option(PileConfig, "seed", help="Pile seed.")
PROGRESS = click.option("--progress/--no-progress", default=True, help="Show a progress bar.")


def parallel_options(default_workers: int, task: str):
    """``--workers``, ``--backend`` and ``--ray-address`` of the commands that spread their work over
    processes or a Ray cluster (generate, bench); ``task``: the unit of work."""

    def apply(f):
        f = click.option(
            "--ray-address", default=None, help="Ray cluster address (default: start a local Ray instance)."
        )(f)
        f = click.option(
            "--backend",
            type=click.Choice(BACKENDS),
            default=DEFAULT_BACKEND,
            show_default=True,
            help=f"local: a process pool on this machine; ray: a task per {task} on a Ray cluster (--out and what "
            "it reads on storage every node reads at the same path). The results do not depend on it.",
        )(f)
        return click.option(
            "--workers",
            type=click.IntRange(min=1, max=512),
            default=default_workers,
            show_default=True,
            help=f"Parallel worker processes (local) or Ray tasks in flight; a {task} per task.",
        )(f)

    return apply


@main.command()
@SCENE_OPTIONS
@SEED
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True, help="Snapshot file (.npz).")
@PROGRESS
def pile(scene, seed: int, out: Path, progress: bool, **field_options) -> None:
    """Drop the strips from seeded random poses, settle them, and save the exact state."""
    _make_and_save_pile(_scene_config(scene, **field_options), seed, out, progress)


@main.command()
@click.argument("snapshot_file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True, help="PNG to write.")
@click.option(
    "--ply",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write the frame as a coloured point cloud (PLY, world frame, m) from the depth and the camera model.",
)
@click.option(
    "--sensor-noise",
    type=click.Choice(literal_values(SensorName)),
    default="none",
    show_default=True,
    help="The frame as a stereo RGB-D sensor reports it (noodlesim.sensor): depth noise growing with the "
    "square of the distance, 1 mm units, colour read noise; d435-shadows also loses the stereo shadows beside depth edges and fills them.",
)
@click.option(
    "--noise-seed", type=click.IntRange(min=0), default=0, show_default=True, help="Seed of the sensor noise."
)
def render(snapshot_file: Path, out: Path, ply: Path | None, sensor_noise: str, noise_seed: int) -> None:
    """Render a pile snapshot from the top-down camera: RGB and a depth colour map side by side."""
    _render_snapshot(snapshot_file, out, ply, sensor_noise, noise_seed)


@main.command()
@click.argument("snapshot_file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True, help="GLB file to write.")
@click.option("--gripper/--no-gripper", default=True, show_default=True, help="Include the gripper's visual geoms.")
def export(snapshot_file: Path, out: Path, gripper: bool) -> None:
    """Export a pile snapshot as meshes (GLB, world frame, m): a node per strip, the bin and the gripper."""
    from noodlesim.export import export_glb

    if out.suffix.lower() != ".glb":
        raise click.BadParameter(f"must end in .glb, got {out.name!r}", param_hint="--out")
    scene, data = _load_snapshot(snapshot_file)
    export_glb(scene, data, out, gripper=gripper)
    click.echo(f"{len(scene.strip_ids)} strips, the bin" + (" and the gripper" if gripper else "") + f" -> {out}")


@main.command()
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("runs/demo"),
    show_default=True,
    help="Output folder.",
)
@SCENE_OPTIONS
@SEED
@PROGRESS
def demo(out: Path, scene, seed: int, progress: bool, **field_options) -> None:
    """The default job: build the default pile, save its snapshot, render it, write a summary."""
    scene_config = _scene_config(scene, **field_options)
    out.mkdir(parents=True, exist_ok=True)
    report = _make_and_save_pile(scene_config, seed, out / "pile.npz", progress)
    _render_snapshot(out / "pile.npz", out / "frame.png")
    summary = {
        "scene": scene_preset_name(scene_config),
        "scene_config": scene_config.to_dict(),
        "seed": seed,
        "settle_report": report,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    click.echo(f"summary -> {out / 'summary.json'}")


@main.command()
@click_option(GenerationConfig, "samples", help="Grasps in the dataset.")
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Dataset directory (must be new or empty, unless --resume).",
)
@click_option(GenerationConfig, "samples_per_pile", help="A new pile every this many samples.")
@click_option(
    GenerationConfig, "samples_per_shard", help="Rows per Parquet shard (the unit of work and of resumption)."
)
@click_option(GenerationConfig, "seed", help="Dataset seed: every pile and action derives from it and its index.")
@parallel_options(os.cpu_count() or 1, "shard")
@click.option(
    "--shard-order",
    type=click.Choice(literal_values(ShardOrder)),
    default=DEFAULT_SHARD_ORDER,
    show_default=True,
    help="alternate: a shard of each action sampler's part in turn, so a dataset read while it generates "
    "holds both; index: ascending. The finished dataset is the same either way.",
)
@click.option("--resume", is_flag=True, help="Complete an interrupted dataset in --out (same config required).")
@click_option(EpisodeConfig, "fidelity", help=FIDELITY_HELP)
@click_option(EpisodeConfig, "lifted_label", help=LIFTED_LABEL_HELP)
@click_option(
    GenerationConfig,
    "actions",
    "--actions",
    "action_sampler",
    help="uniform: the paper's random grasps; covering: width and depth drawn so that the lifted mass "
    "covers 0-90 g about evenly (needs --pilot).",
)
@click_option(
    GenerationConfig,
    "uniform_samples",
    help="With --actions covering: the first this many samples are uniform all the same.",
)
@click.option(
    "--pilot",
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    default=None,
    help="With --actions covering: a dataset of uniform grasps on the same scene to fit the covering draw "
    "from (the fit is stored in meta/info.json).",
)
@SCENE_OPTIONS
@PROGRESS
def generate(
    samples,
    out,
    samples_per_pile,
    samples_per_shard,
    seed,
    workers,
    backend,
    ray_address,
    shard_order,
    resume,
    fidelity,
    lifted_label,
    action_sampler,
    uniform_samples,
    pilot,
    scene,
    progress,
    **field_options,
) -> None:
    """Generate a dataset of random grasps, headless and in parallel (resumable)."""
    from noodlesim.dataset.generate import GenerationError, GenerationFailed, fit_from_pilot
    from noodlesim.dataset.generate import generate as run_generate

    scene_config = _scene_config(scene, **field_options)
    with options_of_config_errors():
        episode = EpisodeConfig(fidelity=fidelity, lifted_label=lifted_label)
    if (action_sampler == "covering") != (pilot is not None):
        raise click.BadParameter("--actions covering and --pilot go together", param_hint="--pilot")
    if uniform_samples and action_sampler != "covering":
        raise click.BadParameter("only with --actions covering", param_hint="--uniform-samples")
    covering = None
    if pilot is not None:
        try:
            covering = fit_from_pilot(pilot, scene_config, episode.action_space).to_dict()
        except GenerationError as e:
            raise click.BadParameter(str(e), param_hint="--pilot") from e
    with options_of_config_errors():
        cfg = GenerationConfig(
            samples=samples,
            samples_per_pile=samples_per_pile,
            samples_per_shard=samples_per_shard,
            seed=seed,
            scene=scene_config,
            episode=episode,
            actions=action_sampler,
            uniform_samples=uniform_samples,
            covering=covering,
        )
    try:
        summary = run_generate(
            out,
            cfg,
            workers=workers,
            backend=backend,
            resume=resume,
            progress=progress,
            ray_address=ray_address,
            order=shard_order,
        )
    except GenerationFailed as e:
        click.echo(f"generation stopped: {e}", err=True)
        sys.exit(1)
    except GenerationError as e:
        _fail(str(e))
    made = summary["samples"] - summary["samples_before"]
    click.echo(
        f"{summary['samples']} samples in {summary['shards']} shards from {summary['piles']} piles -> {out} "
        f"({made} made now in {summary['wall_s']:.1f} s, {summary['workers']} {backend} workers"
        + (f", {summary['samples_before']} were already there" if summary["samples_before"] else "")
        + ")"
    )


@main.command()
@click.argument("dataset", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option(
    "--partial",
    is_flag=True,
    help="The dataset is still generating (or was stopped part-way): shards not written yet, and piles "
    "no written shard uses, are counted as pending, not problems. Every file that is there is checked.",
)
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON (missing shards and piles as runs).")
def validate(dataset: Path, partial: bool, as_json: bool) -> None:
    """Check a dataset (schema, counts, images, hashes, labels); list every problem, exit 1 if any."""
    from noodlesim.dataset.validate import validate as run_validate

    rep = run_validate(dataset, partial=partial, progress=not as_json)
    if as_json:
        click.echo(json.dumps(rep.as_dict(), indent=1))
        sys.exit(0 if rep.ok else 1)
    for note in rep.notes:
        click.echo(f"note: {note}")
    click.echo(rep.verdict(dataset) + (":" if not rep.ok else ""))
    if rep.ok:
        return
    for problem in rep.problems:
        click.echo(f"  - {problem}")
    if rep.missing_shards and len(rep.problems) == rep.pending_problems:
        click.echo(
            "Each of these is a shard or pile not made yet, or a temporary file: still generating? "
            "--partial checks what is there."
        )
    sys.exit(1)


@main.command()
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
@click.option("--render/--no-render", default=True, show_default=True, help="Render a tiny model off-screen.")
@click.option("--gpu/--no-gpu", default=True, show_default=True, help="Ask torch for CUDA devices (imports torch).")
def info(as_json: bool, render: bool, gpu: bool) -> None:
    """What this installation is and can do: versions against their pins, rendering, GPU; exit 1 on a problem.

    Paste its output into a bug report."""
    from noodlesim import sysinfo

    rep = sysinfo.report(render=render, gpu=gpu)
    problems = sysinfo.problems(rep)
    if as_json:
        click.echo(json.dumps({**rep, "problems": problems}, indent=2))
        sys.exit(1 if problems else 0)
    git = rep["noodlesim"]["git"]
    where = f"git {git['commit'][:12]}{', with local changes' if git['dirty'] else ''}" if git else "not a git checkout"
    plat = rep["platform"]
    click.echo(f"noodlesim {rep['noodlesim']['version']} ({where})")
    click.echo(f"Python {plat['python']} on {plat['system']}: {plat['cpus']} CPUs, {plat['usable_cpus']} usable")
    k = rep.get("cpu_kernels")
    if k is not None:
        state = "OTHER than the datasets' (see the problems)" if k["problem"] else "the datasets' own"
        blas = ", ".join(sorted(set(k["openblas"]))) or "none loaded"
        torch_kernels = f", torch {k['torch']}" if k.get("torch") else ""
        click.echo(
            f"CPU kernels: numpy without {k['numpy_disabled'] or 'nothing'}, OpenBLAS {blas}{torch_kernels}: {state}"
        )
    r = rep.get("rendering")
    if r is not None:
        state = f"ok ({r['seconds']:.2f} s)" if r["ok"] else f"FAILED: {r['error']}"
        click.echo(f"rendering: MUJOCO_GL={r['backend']}, off-screen RGB-D {state}")
    v = rep.get("viewer")
    if v is not None:
        where = f"display {v['display']}" if v["ok"] else f"not here: {v['reason']}"
        click.echo(f"interactive viewer (noodlesim view, replay --viewer): {where}")
    a = rep.get("accelerator")
    if a is not None:
        if a["torch"] is None:
            click.echo("accelerator: torch not installed (the learn extra)")
        else:
            gpus = ", ".join(a["devices"]) if a["cuda"] else "no CUDA device"
            click.echo(f"accelerator: torch {a['torch']}, {gpus}")
    groups: dict[str, list[str]] = {}
    absent = []
    for pkg in rep["packages"]:
        group = sysinfo.extra_name(pkg["extras"])
        if pkg["installed"] is None:
            absent.append(f"{pkg['name']} ({group})")
            continue
        mark = "" if pkg["matches"] else f" (pin {pkg['pin']})"
        groups.setdefault(group, []).append(f"{pkg['name']} {pkg['installed']}{mark}")
    click.echo(f"packages (pins from {rep['pins_from']}):")
    for group, names in groups.items():
        click.echo(f"  {group}: {', '.join(names)}")
    if absent:
        click.echo(f"  not installed: {', '.join(absent)}")
    if problems:
        click.echo(f"{len(problems)} problem(s):")
        for problem in problems:
            click.echo(f"  - {problem}")
        sys.exit(1)
    click.echo("no problems found")


@main.command()
@click.argument("path", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option(
    "--sample", "sample_index", type=click.IntRange(min=0), default=None, help="A dataset's sample index to replay."
)
@click.option("--target-g", type=float, default=None, help="A benchmark's target (g) whose trial to replay.")
@click.option("--trial", type=click.IntRange(min=0), default=None, help="A benchmark's trial (held-out pile) index.")
@click.option(
    "--pile-cache",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Benchmark: settled piles shared by benchmarks (noodlesim bench --pile-cache); else OUT/piles, else settled again.",
)
@click.option(
    "--video",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Film the episode from the side camera: .mp4, or .png for a strip of key frames.",
)
@click.option(
    "--every",
    type=click.IntRange(1, 1000),
    default=5,
    show_default=True,
    help="Video: one frame every this many physics steps (the viewer: one update).",
)
@click.option(
    "--viewer",
    is_flag=True,
    help="Watch the grasp in MuJoCo's interactive viewer as it runs (needs a display; macOS: mjpython).",
)
@click.option(
    "--speed",
    type=click.FloatRange(min=0.01, max=100.0),
    default=1.0,
    show_default=True,
    help="Viewer: at most this many times real time (a 150-strip pile simulates slower than real time).",
)
@click.option(
    "--hold/--no-hold",
    default=True,
    show_default=True,
    help="Viewer: keep the window open on the last frame until it is closed.",
)
def replay(
    path: Path,
    sample_index: int | None,
    target_g: float | None,
    trial: int | None,
    pile_cache: Path | None,
    video: Path | None,
    every: int,
    viewer: bool,
    speed: float,
    hold: bool,
) -> None:
    """Re-simulate a dataset sample (PATH a dataset, --sample K) or a benchmark trial (PATH a noodlesim bench
    directory, --target-g G --trial K) and check its stored outcome (exit 1 if it differs)."""
    is_bench = (path / "config.json").is_file() and (path / "trials").is_dir()
    if is_bench:
        if sample_index is not None:
            raise click.UsageError("--sample: PATH is a benchmark directory; name a trial with --target-g and --trial")
        if target_g is None or trial is None:
            raise click.UsageError("--target-g and --trial: both are needed to replay a benchmark trial")
        title = f"{target_g:g} g, trial {trial}"
    else:
        if target_g is not None or trial is not None or pile_cache is not None:
            raise click.UsageError("--target-g, --trial, --pile-cache: for a benchmark directory; PATH is a dataset")
        if sample_index is None:
            raise click.UsageError("--sample: which sample of the dataset to replay")
        title = f"sample {sample_index}"
    watch = None
    if viewer:
        from noodlesim.viewer import ViewerRecorder, display_problem

        if problem := display_problem():
            raise click.UsageError(f"--viewer: {problem}")
        watch = ViewerRecorder(speed=speed, every=every, title=title)
    done = False
    try:
        if is_bench:
            assert target_g is not None and trial is not None
            reproduced = _replay_trial(path, target_g, trial, pile_cache, video, every, watch)
        else:
            assert sample_index is not None
            reproduced = _replay_sample(path, sample_index, video, every, watch)
        done = True
    finally:  # the window stays open only to be held on the last frame of a finished replay
        if watch is not None and not (done and hold and watch.syncs and not watch.closed_by_user):
            watch.close()
    if watch is not None:
        if watch.closed_by_user:
            click.echo("viewer: closed during the episode (the episode ran on without it)")
        elif hold and watch.syncs:
            click.echo("viewer: showing the last frame; close its window to finish")
            watch.hold()
            watch.close()
    if not reproduced:
        sys.exit(1)


def _replay_sample(dataset: Path, sample_index: int, video: Path | None, every: int, watch) -> bool:
    from noodlesim.dataset.replay import COMPARED, ReplayError
    from noodlesim.dataset.replay import replay as run_replay

    try:
        res = run_replay(dataset, sample_index, video=video, every=every, viewer=watch)
    except ReplayError as e:
        click.echo(f"cannot replay: {e}", err=True)
        sys.exit(1)
    s = res.stored
    header = (
        f"sample {sample_index}: pile {s['pile_index']}, action x={s['x_m']:.4f} m y={s['y_m']:.4f} m "
        f"width={s['width_mm']:.2f} mm depth={1e3 * s['depth_m']:.2f} mm"
    )
    exact = f"{len(COMPARED)} columns; wall_time_s is not compared"
    return _report_replay(res, header, list(COMPARED), exact)


def _replay_trial(
    out: Path, target_g: float, trial: int, pile_cache: Path | None, video: Path | None, every: int, watch
) -> bool:
    from noodlesim.bench import BenchError
    from noodlesim.bench.replay import COMPARED, replay_trial

    try:
        res = replay_trial(out, target_g, trial, pile_cache=pile_cache, video=video, every=every, viewer=watch)
    except BenchError as e:
        click.echo(f"cannot replay: {e}", err=True)
        sys.exit(1)
    s = res.stored
    predicted = (
        f", predicted {s['predicted_mean_g']:.2f} +/- {s['predicted_std_g']:.2f} g"
        if _finite(s, "predicted_mean_g")
        else ""
    )
    header = (
        f"{s.get('policy')} trial {trial} of {target_g:g} g: pile seed {s['pile_seed']}, action x={s['x_m']:.4f} m "
        f"y={s['y_m']:.4f} m width={s['width_mm']:.2f} mm depth={1e3 * s['depth_m']:.2f} mm{predicted}"
    )
    columns = [n for n in COMPARED if n in s]
    return _report_replay(res, header, columns, ", ".join(columns))


def _report_replay(res, header: str, columns: list[str], exact: str) -> bool:
    """Prints a replay's notes, the compared columns side by side and the verdict; True if reproduced."""
    for note in res.notes:
        click.echo(f"note: {note}")
    click.echo(header)
    for name in columns:
        a, b = res.stored[name], res.replayed[name]
        if isinstance(a, bytes):
            a, b = f"<{len(a)} B PNG>", f"<{len(b)} B PNG>"
        mark = "differs" if name in res.differences else "same"
        click.echo(f"  {name:20s} stored {a!s:>24}  replayed {b!s:>24}  {mark}")
    if res.video is not None:
        click.echo(f"video: {res.frames} frames -> {res.video}")
    if res.reproduced:
        click.echo(f"reproduced exactly ({exact})")
    else:
        click.echo(f"NOT reproduced: {', '.join(res.differences)} differ", err=True)
    return res.reproduced


def _finite(row: dict, key: str) -> bool:
    v = row.get(key)
    return isinstance(v, float | int) and math.isfinite(v)


@main.command()
@click.argument("snapshot_file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
def view(snapshot_file: Path) -> None:
    """Open a pile snapshot (noodlesim pile's .npz, or a dataset's piles/pile-NNNNNN.npz) in MuJoCo's
    interactive viewer, its physics running live from the stored state (needs a display)."""
    from noodlesim import snapshot
    from noodlesim.viewer import ViewerError, view_snapshot

    try:
        view_snapshot(snapshot_file)
    except ViewerError as e:
        raise click.UsageError(str(e)) from e
    except snapshot.SnapshotError as e:
        _fail(str(e))


@main.command()
@click.argument("dataset", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option(
    "--out",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Figure (PNG) to write [default: DATASET/meta/summary.png].",
)
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@click.option(
    "--card/--no-card",
    default=True,
    help="Write the dataset card, DATASET/README.md (Hugging Face layout); a README.md that noodlesim did not "
    "write is left as it is.",
)
@click.option(
    "--gallery/--no-gallery",
    default=True,
    show_default=True,
    help="Also draw sample crops per label range, with the finger circle, beside the figure (crops.png, or "
    "OUT's name + '-crops.png').",
)
def summarize(dataset: Path, out: Path | None, as_json: bool, card: bool, gallery: bool) -> None:
    """Counts and label statistics; a PNG with the label histogram and the label against width and depth;
    a gallery of crops per label range; the dataset card."""
    from noodlesim.dataset.card import CardError, write_card
    from noodlesim.dataset.generate import GenerationError, read_info
    from noodlesim.dataset.summarize import cost_lines
    from noodlesim.dataset.summarize import summarize as run_summarize

    figure = out or dataset / "meta" / "summary.png"
    crops = None
    if gallery:
        from noodlesim.dataset.gallery import GALLERY_FILE

        crops = figure.with_name(GALLERY_FILE) if out is None else figure.with_name(f"{figure.stem}-crops.png")
    try:
        s = run_summarize(dataset, figure, gallery=crops)
    except GenerationError as e:
        _fail(str(e))
    card_note = None
    if card:
        try:
            card_note = f"card -> {write_card(dataset, s, read_info(dataset), s.get('figure'), s.get('gallery'))}"
        except CardError as e:
            card_note = f"card: {e}"
    if as_json:
        click.echo(json.dumps(s, indent=2))
        return
    click.echo(
        f"{s['samples']} of {s['expected_samples']} samples from {s['piles']} piles"
        + (f" ({len(s['missing_shards'])} shards missing)" if s["missing_shards"] else "")
    )
    click.echo(
        f"flagged {s['flagged']} (unstable {s['unstable']})"
        + (f": {', '.join(f'{k} x{v}' for k, v in sorted(s['flag_reasons'].items()))}" if s["flag_reasons"] else "")
    )
    click.echo(
        f"empty grasps {100 * s['empty_grasps_share']:.0f}%, picks within 10-80 g {100 * s['picks_10_80_g_share']:.0f}%"
        " (unflagged)"
    )
    if len(s["by_sampler"]) > 1:
        for name, b in s["by_sampler"].items():
            click.echo(
                f"  {name:9s} {b['samples']:6d} samples, flagged {b['flagged_per_100']:.1f}/100, empty "
                f"{100 * b['empty_share']:.0f}%, 10-80 g {100 * b['share_10_80_g']:.0f}%, "
                f"60-80 g {100 * b['share_60_80_g']:.1f}%"
            )
    for name in ("lifted_mass_g", "load_mass_g", "n_clear", "wall_time_s"):
        st = s[name]
        if st["n"]:
            click.echo(
                f"  {name:14s} n {st['n']:6d}  mean {st['mean']:8.3f}  median {st['median']:8.3f}  "
                f"p90 {st['p90']:8.3f}  max {st['max']:8.3f}"
            )
    g, d = s["generation"], s["disk_bytes"]
    for k, line in enumerate(cost_lines(g)):
        click.echo(("generation: " if k == 0 else "") + line)
    click.echo(
        f"on disk: {d['total'] / 2**20:.1f} MiB of files ("
        + ", ".join(f"{k} {v / 2**20:.1f}" for k, v in d.items() if not k.startswith(("total", ".")))
        + f"), {d['total_allocated'] / 2**20:.1f} MiB allocated"
    )
    if "figure" in s:
        click.echo(f"figure -> {s['figure']}")
    if "gallery" in s:
        click.echo(f"crops -> {s['gallery']}")
    if card_note:
        click.echo(card_note)


# The benchmark's defaults are BenchConfig's; its scene defaults to the estimator run's training data.
@main.command()
@click_option(
    BenchConfig,
    "policy",
    help="paper: max likelihood of the target; tolerance: max P(within +/-10%); robust: max P(within "
    "+/-10%) under the ensemble's mixture, out-of-support candidates discounted; random: uniform action; "
    "oracle: best of --oracle-budget simulated candidates; custom: your own, built by --policy-factory; "
    "portion: several grasps of --portion-inner toward the target, the z-stage scale read after each "
    "(noodlesim.portion).",
)
@click_option(
    BenchConfig,
    "policy_factory",
    type=str,
    help="--policy custom (or --portion-inner custom): 'module:attribute' or 'path/to/file.py:attribute' of a "
    "callable factory(estimator=, depths_m=) returning a policy with choose(target_g, frame, context) -> "
    "noodlesim.policy.Decision; the estimator is --run's, or None. Its file's sha256 is stored: a --resume "
    "under another version of it is refused.",
)
@click.option(
    "--policy-option",
    "policy_option",
    multiple=True,
    metavar="NAME=TEXT",
    help="--policy custom: a keyword for --policy-factory, as text (repeat for more): e.g. weights=runs/mine.safetensors.",
)
@click_option(
    BenchConfig,
    "run",
    "--run",
    "run_dir",
    type=click.Path(file_okay=False, path_type=Path),
    help="Estimator run directory (learn.train estimator), for --policy paper/tolerance/robust (and, "
    "optionally, custom).",
)
@click_option(
    BenchConfig,
    "targets_g",
    "--targets",
    type=str,
    default=",".join(f"{t:g}" for t in field_spec(BenchConfig, "targets_g").default),
    help="Target weights in g, comma-separated.",
)
@click_option(BenchConfig, "trials", help="Trials (held-out piles) per target.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True, help="Output directory.")
@click_option(
    BenchConfig,
    "seed",
    help="Benchmark seed: pile k's seed is SeedSequence(seed, spawn_key=(2, k)), never a generate pile.",
)
@parallel_options(1, "pile (all its targets)")
@click.option("--resume", is_flag=True, help="Complete an interrupted benchmark in --out (same config required).")
@click.option(
    "--report-only",
    is_flag=True,
    help="Only (re)write the reports of --out from the trials finished so far (config from --out).",
)
@click_option(BenchConfig, "fidelity", help=FIDELITY_HELP)
@click_option(BenchConfig, "lifted_label", help=LIFTED_LABEL_HELP)
@click_option(BenchConfig, "oracle_budget", help="Simulated candidates per oracle decision.")
@click_option(
    BenchConfig,
    "oracle_search",
    help="adaptive: half the budget a width x depth stratified design shared by a pile's targets, half "
    "a search directed at the target; random: a random subset of the candidate grid.",
)
@click_option(
    BenchConfig,
    "depths_m",
    "--depths",
    type=str,
    help="Candidate depths in mm, comma-separated (default: 2.5 mm steps over the action space's 2.5-55 mm).",
)
@click_option(BenchConfig, "portion_inner", help="--policy portion: the policy that chooses each grasp.")
@click_option(
    BenchConfig, "portion_tolerance_g", help="--policy portion: stop once the scale is this close to the target (g)."
)
@click_option(BenchConfig, "portion_max_grasps", help="--policy portion: grasps per portion at most.")
@click_option(
    BenchConfig,
    "portion_undershoot",
    help="--policy portion without shedding: each grasp aims at the remainder times (1 - this), at least one strip.",
)
@click_option(
    BenchConfig,
    "portion_shed_speed_mm_s",
    help="--policy portion: over-grasp, then open the fingers this fast above the pile until the scale reads "
    "the remainder (0: never shed).",
)
@click_option(
    BenchConfig,
    "portion_overshoot",
    help="--policy portion with shedding: each grasp aims at the remainder times (1 + this), at least one strip.",
)
@click_option(
    BenchConfig,
    "portion_overshoot_max_g",
    help="--policy portion with shedding: ...but at most this many grams above the remainder (0: no bound).",
)
@click_option(
    BenchConfig,
    "portion_shed_max_s",
    help="--policy portion: simulated seconds of shedding per grasp at most.",
)
@click_option(
    BenchConfig,
    "portion_shed_stage_g",
    help="--policy portion: each opening of a shed also stops once the scale has dropped this much (g); the "
    "fingers close back and the scale is read still before the next (0: one opening).",
)
@click_option(
    BenchConfig,
    "portion_transfer_lift_m",
    help="--policy portion: after each grasp's hold the gripper rises this much more (m) before the scale is "
    "read and the held strips go to the tray (0: at the hold height).",
)
@click_option(
    BenchConfig,
    "portion_shed_regrip",
    "--portion-shed-regrip/--no-portion-shed-regrip",
    help="--policy portion: once a shed reaches the remainder, the fingers close back onto the rest (else a "
    "loosened bundle keeps slipping out).",
)
@click_option(
    BenchConfig,
    "portion_shed_aim",
    help="--policy portion: a shed stops at the remainder plus this fraction of --portion-tolerance-g (1: at its edge).",
)
@click_option(
    BenchConfig,
    "portion_still_g",
    help="--policy portion: each scale reading repeats until two windows in a row agree within this (g; 0: the "
    "first window counts); at the transfer height, --portion-transfer-still-windows of them.",
)
@click_option(
    BenchConfig,
    "portion_transfer_still_windows",
    help="--policy portion: how many 0.15 s windows in a row the reading at the transfer height needs (2-10; a "
    "shed's readings need two).",
)
@click_option(
    BenchConfig,
    "sensor_noise",
    help="What the policy sees through: the exact render, or a stereo RGB-D sensor's errors on every view it "
    "decides on (noodlesim.sensor; d435-shadows also loses the stereo shadows beside depth edges and fills them). Grasps still "
    "plan from the exact depth.",
)
@click.option(
    "--pile-cache",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Directory of settled benchmark piles shared between runs on the same --seed (saves ~30 s a pile).",
)
@click.option(
    "--outcome-cache",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Directory of simulated grasp outcomes shared between runs on the same piles: a grasp another "
    "policy already executed on a pile (same snapshot, episode config, action, versions) is not "
    "simulated again (episodes are deterministic; rows say outcome_stored).",
)
@scene_options(
    None,
    " [default: the scene of the estimator run's training data for --policy paper/tolerance/robust or a portion of "
    f"them, else {DEFAULT_SCENE}]",
)
@PROGRESS
def bench(
    policy,
    policy_factory,
    policy_option,
    run_dir,
    targets,
    trials,
    out,
    seed,
    workers,
    backend,
    ray_address,
    resume,
    report_only,
    fidelity,
    lifted_label,
    oracle_budget,
    oracle_search,
    depths,
    portion_inner,
    portion_tolerance_g,
    portion_max_grasps,
    portion_undershoot,
    portion_shed_speed_mm_s,
    portion_overshoot,
    portion_overshoot_max_g,
    portion_shed_max_s,
    portion_shed_stage_g,
    portion_transfer_lift_m,
    portion_shed_regrip,
    portion_shed_aim,
    portion_still_g,
    portion_transfer_still_windows,
    sensor_noise,
    pile_cache,
    outcome_cache,
    scene,
    progress,
    **field_options,
) -> None:
    """Closed-loop benchmark: Table 1 and Figure 5 of the paper for a policy, on held-out piles (resumable)."""
    from noodlesim.bench import (
        BenchError,
        parse_depths_mm,
        parse_policy_options,
        parse_targets,
        report_bench,
        run_bench,
    )
    from noodlesim.bench.config import run_scene

    if report_only:
        try:
            summary = report_bench(out)
        except BenchError as e:
            raise click.BadParameter(str(e), param_hint="--out") from e
        o = summary["overall"]
        click.echo(
            f"{summary['trials_done']}/{summary['trials_expected']} trials reported -> {out}"
            + (f"; MAE {o['mae_g']:.1f} g, within +/-10% {100 * o['within_10pct']:.0f}%" if o else "")
        )
        return

    with options_of_config_errors():
        target_values = parse_targets(targets)
        depth_values = parse_depths_mm(depths)
        option_pairs = parse_policy_options(policy_option)
    grasp_policy = portion_inner if policy == "portion" else policy
    reads_run = grasp_policy in LEARNED_POLICIES or (grasp_policy == CUSTOM_POLICY and run_dir is not None)
    if reads_run:
        if run_dir is None:
            raise click.BadParameter(f"the {grasp_policy!r} policy needs an estimator run", param_hint="--run")
        if not (run_dir / "config.json").is_file() and not (run_dir / "ensemble.json").is_file():
            raise click.BadParameter(
                f"{run_dir} is not a learn.train run (no config.json) nor a learn.ensemble (no ensemble.json)",
                param_hint="--run",
            )
    trained_on = run_scene(run_dir) if reads_run and run_dir is not None else None
    base: str | SceneConfig = scene if scene is not None else (trained_on or DEFAULT_SCENE)
    scene_config = _scene_config(base, **field_options)
    if trained_on is not None and scene_config != trained_on:
        click.echo(
            f"note: the estimator was trained on scene {scene_preset_name(trained_on) or 'custom'} piles; this "
            f"benchmark runs scene {scene_preset_name(scene_config) or 'custom'} (--scene and the strip options)",
            err=True,
        )
    with options_of_config_errors():
        cfg = BenchConfig(
            policy=policy,
            run=str(run_dir) if run_dir else None,
            policy_factory=policy_factory,
            policy_options=option_pairs,
            targets_g=target_values,
            trials=trials,
            seed=seed,
            scene=scene_config,
            fidelity=fidelity,
            lifted_label=lifted_label,
            oracle_budget=oracle_budget,
            depths_m=depth_values,
            oracle_search=oracle_search,
            portion_inner=portion_inner,
            portion_tolerance_g=portion_tolerance_g,
            portion_max_grasps=portion_max_grasps,
            portion_undershoot=portion_undershoot,
            portion_shed_speed_mm_s=portion_shed_speed_mm_s,
            portion_overshoot=portion_overshoot,
            portion_overshoot_max_g=portion_overshoot_max_g,
            portion_shed_max_s=portion_shed_max_s,
            portion_shed_stage_g=portion_shed_stage_g,
            portion_transfer_lift_m=portion_transfer_lift_m,
            portion_shed_regrip=portion_shed_regrip,
            portion_shed_aim=portion_shed_aim,
            portion_still_g=portion_still_g,
            portion_transfer_still_windows=portion_transfer_still_windows,
            sensor_noise=sensor_noise,
        )
    try:
        summary = run_bench(
            out,
            cfg,
            workers=workers,
            resume=resume,
            progress=progress,
            pile_cache=pile_cache,
            outcome_cache=outcome_cache,
            backend=backend,
            ray_address=ray_address,
        )
    except BenchError as e:
        _fail(str(e))
    o = summary["overall"]
    click.echo(
        f"{summary['trials_done']}/{summary['trials_expected']} trials -> {out} "
        f"(trials.csv, summary.json, table.md, figure5.png; {summary['wall_s']:.1f} s)"
        + (f"; MAE {o['mae_g']:.1f} g, within +/-10% {100 * o['within_10pct']:.0f}%" if o else "")
    )


@main.command()
@click.argument("dirs", nargs=-1, required=True, type=click.Path(file_okay=False, exists=True, path_type=Path))
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True, help="Output directory.")
@click.option(
    "--name",
    "names",
    multiple=True,
    help="A name for each benchmark, in the order of DIRS (default: its policy, a custom one's factory file).",
)
@click.option(
    "--unpaired",
    is_flag=True,
    help="Report benchmarks that ran on other piles (another seed or scene) side by side, without the paired table.",
)
@click.option(
    "--bootstrap",
    type=click.IntRange(100, 100_000),
    default=2000,
    show_default=True,
    help="Resamples of the piles for the paired table's 95% intervals (seeded: the same report each time).",
)
def compare(dirs, out, names, unpaired, bootstrap) -> None:
    """Benchmarks side by side on the trials they share: Table 1, our metrics, Figure 5 for every policy,
    and each one paired against the first, pile by pile (OUT/compare.md, compare.json, figure5_all.png)."""
    from noodlesim.bench import BenchError
    from noodlesim.bench.compare import compare_benchmarks

    try:
        record = compare_benchmarks(list(dirs), out, list(names), unpaired=unpaired, n_boot=bootstrap)
    except BenchError as e:
        _fail(str(e))
    click.echo(
        f"{len(record['benchmarks'])} benchmarks on {record['cells']} shared trials ({record['piles']} piles) -> "
        f"{out}/compare.md, figure5_all.png"
    )
    for name, p in record["paired"].items():
        if p.get("n"):
            lo, hi = p["mae_diff_ci_g"]
            click.echo(
                f"  {name} vs {record['reference']}: MAE {p['mae_diff_g']:+.2f} g [{lo:+.2f}, {hi:+.2f}], "
                f"within +/-10% {p['within_10pct_diff_pp']:+.1f} points"
            )


if __name__ == "__main__":
    sys.exit(main())
