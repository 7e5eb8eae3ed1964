"""The dataset card: ``DIR/README.md``, written by ``noodlesim summarize`` from ``meta/info.json`` and the
summary, in the Hugging Face layout (YAML front matter that ``datasets.load_dataset`` reads for its
``data_files``, then what the data is, how it was made, its columns with their units, how to load and
split it, its license and what it reproduces).

A card is rewritten only if noodlesim wrote it (its marker line is there): a README.md of someone else's
is never overwritten.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from noodlesim.cli_options import OPTION_OF_PATH, SCENE_FIELD_OPTIONS, OptionConfig
from noodlesim.config import SCENE_PRESETS, SceneConfig, literal_values, preset_name
from noodlesim.dataset.config import GenerationConfig
from noodlesim.dataset.generate import config_from_info
from noodlesim.episode import EpisodeConfig
from noodlesim.io import atomic_write_text

MARKER = "<!-- noodlesim dataset card: written by `noodlesim summarize` from meta/info.json; rerun it, do not edit -->"
PAPER = (
    'N. Koomklang, P. Gamolped, E. Hayashi and A. Mowshowitz, "Predicting the Weight of Grappling '
    'Noodle-like Objects using Vision Transformer and Autoencoder"'
)


class CardError(RuntimeError):
    """The dataset's README.md was not written by noodlesim, so it is left as it is."""


def _size_category(n: int) -> str:
    for limit, name in ((1_000, "n<1K"), (10_000, "1K<n<10K"), (100_000, "10K<n<100K"), (1_000_000, "100K<n<1M")):
        if n < limit:
            return name
    return "n>1M"


def _pct(x: float) -> str:
    return "-" if x != x else f"{100 * x:.1f}%"  # NaN: no unflagged sample


def _option_field_values(scene: SceneConfig) -> dict[str, Any]:
    """Every field of the configs that scene options set, by its path (``physics.impratio``: 1.0)."""
    return {
        f"{config}.{f.name}": getattr(getattr(scene, config), f.name)
        for config in literal_values(OptionConfig)
        for f in dataclasses.fields(getattr(scene, config))
    }


def scene_flags(scene: SceneConfig) -> list[str]:
    """``--scene PRESET`` and the strip and physics options that make ``scene`` from it (the first preset
    that does, versioned names first), or ``--scene CUSTOM`` when no preset and options make it (its
    options are in info.json)."""
    values = _option_field_values(scene)
    for name in sorted(SCENE_PRESETS, key=lambda n: not n[0].isdigit()):
        preset = SCENE_PRESETS[name]
        if dataclasses.replace(scene, strips=preset.strips, strip=preset.strip, physics=preset.physics) != preset:
            continue  # the bin or camera differ: no option sets them
        preset_values = _option_field_values(preset)
        changed = {path for path, value in values.items() if value != preset_values[path]}
        if changed - set(OPTION_OF_PATH):
            continue
        flags = [f"--scene {name}"] + ([f"--strips {scene.strips}"] if scene.strips != preset.strips else [])
        for option in SCENE_FIELD_OPTIONS:
            if option.path in changed:
                flags.append(f"{option.flag} {option.to_text(values[option.path])}")
        return flags
    return ["--scene CUSTOM"]


def generate_command(cfg: GenerationConfig) -> str:
    """The ``noodlesim generate`` command of a dataset's config (the pilot's folder and the output are
    placeholders: the card names no path of one machine; a custom scene's options are in info.json)."""
    parts = ["noodlesim generate", *scene_flags(cfg.scene)]
    parts += [f"--samples {cfg.samples}", f"--samples-per-pile {cfg.samples_per_pile}"]
    parts += [f"--samples-per-shard {cfg.samples_per_shard}", f"--seed {cfg.seed}"]
    if cfg.actions != "uniform":
        parts += [f"--actions {cfg.actions}", f"--uniform-samples {cfg.uniform_samples}", "--pilot PILOT"]
    if cfg.episode.fidelity != "full":
        parts.append(f"--fidelity {cfg.episode.fidelity}")
    if cfg.episode.lifted_label != EpisodeConfig().lifted_label:
        parts.append(f"--lifted-label {cfg.episode.lifted_label}")
    return " ".join(parts) + " --out DIR"


def card_markdown(root: str | Path, summary: dict, info: dict, figure: str | None, gallery: str | None = None) -> str:
    """The card's text. ``figure`` and ``gallery``: the summary figure's and the crop gallery's paths
    relative to ``root``, or None."""
    root = Path(root)
    cfg = config_from_info(info)
    n, expected = summary["samples"], summary["expected_samples"]
    scene, strip, episode = cfg.scene, cfg.scene.strip, cfg.episode
    preset = preset_name(scene)
    done = "complete" if not summary["missing_shards"] else f"{len(summary['missing_shards'])} shards still missing"
    lines = [
        "---",
        "license: apache-2.0",
        f"pretty_name: noodlesim {root.name}",
        "task_categories:",
        "- robotics",
        "tags:",
        "- mujoco",
        "- simulation",
        "- grasping",
        "- deformable-objects",
        "- weight-estimation",
        "- rgb-d",
        "size_categories:",
        f"- {_size_category(expected)}",
        "configs:",
        "- config_name: default",
        "  data_files: data/shard-*.parquet",
        "---",
        MARKER,
        "",
        f"# {root.name}",
        "",
        f"Grasps of a six-finger gripper on a Cartesian stage picking rubber strips out of a bin, simulated "
        f"in MuJoCo {info.get('mujoco_version', '?')} by noodlesim {info.get('noodlesim_version', '?')}: "
        f"{n:,} of {expected:,} samples ({done}) on {summary['piles']} piles. Each row is one grasp from an exact "
        "snapshot of its pile: the action, two weight labels, flags, timings and a "
        f"{scene.camera.crop_px} x {scene.camera.crop_px} RGB-D crop of the pile under the gripper, taken before the grasp.",
        "",
        "## Scene",
        "",
        f"- Scene preset `{preset}`" if preset else "- A custom scene (see `meta/info.json`, `generation.scene`)",
        f"- {scene.strips} strips a pile, each {1e3 * strip.width_m:g} x {1e3 * strip.length_m:g} x "
        f"{1e3 * strip.thickness_m:g} mm, {1e3 * strip.mass_kg:.2f} g ({1e3 * strip.mass_kg * scene.strips:.0f} g "
        f"a pile), {strip.segments} rod segments, Young's modulus {strip.young_pa / 1e6:g} MPa"
        + (f", rest curl radius {1e3 * strip.curl_radius_m:g} mm" if strip.curl_radius_m else ", straight")
        + f", friction {strip.friction:g}",
        *(
            [
                f"- Strips differ (drawn once per scene, material seed {strip.material_seed}): mass +/- "
                f"{100 * strip.mass_spread:g}%, friction +/- {100 * strip.friction_spread:g}%, Young's modulus +/- "
                f"{100 * strip.young_spread:g}% of the nominal"
            ]
            if strip.varies
            else []
        ),
        f"- Bin {1e3 * scene.bin.inner_length_m:g} x {1e3 * scene.bin.inner_width_m:g} mm inside; top camera "
        f"{scene.camera.height_m:g} m above the floor; crops {scene.camera.crop_px} px over "
        f"{1e3 * scene.camera.crop_side_m:g} mm",
        f"- Episode: fidelity `{episode.fidelity}`, body-mass label rule `{episode.lifted_label}`, time step "
        f"{1e3 * (episode.timestep_s or scene.physics.timestep_s):g} ms",
        "",
        "## Contents",
        "",
        f"- Flagged (unstable or MuJoCo warnings; kept, labels NaN where the episode failed): {summary['flagged']}",
        f"- Empty grasps {_pct(summary['empty_grasps_share'])}; labels within 10-80 g {_pct(summary['picks_10_80_g_share'])}",
        "",
        "| action sampler | samples | flagged per 100 | empty | 10-80 g | 60-80 g | mean lifted g |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, b in summary["by_sampler"].items():
        mean = b["lifted_mass_g"].get("mean")
        lines.append(
            f"| {name} | {b['samples']:,} | {b['flagged_per_100']:.1f} | {_pct(b['empty_share'])} | "
            f"{_pct(b['share_10_80_g'])} | {_pct(b['share_60_80_g'])} | {'-' if mean is None else f'{mean:.1f}'} |"
        )
    if figure:
        lines += ["", f"![labels, and the label against width and depth]({figure})"]
    if gallery:
        lines += ["", f"![sample crops per range of the lifted mass, with the finger circle]({gallery})"]
    lines += [
        "",
        "## How it was made",
        "",
        "```bash",
        generate_command(cfg),
        "```",
        "",
        "- The seed fixes the dataset: every pile and every action come from (seed, index), whatever the "
        "number of workers or interruptions; only `wall_time_s` differs between runs.",
        f"- Model hash `{info['model_hash'][:12]}`; `noodlesim replay DIR --sample K` re-simulates a row from its "
        "pile's snapshot (`piles/`) and compares every deterministic column.",
    ]
    cov = cfg.covering
    if cfg.actions == "covering" and cov:
        lines.append(
            f"- The first {cfg.uniform_samples:,} samples are the paper's uniform random grasps; the rest "
            f"are drawn so that the lifted mass covers {cov['target_range_g'][0]:g}-{cov['target_range_g'][1]:g} g "
            f"about evenly, from a fit of a pilot dataset ({cov['pilot']}), stored in `meta/info.json`."
        )
    lines += [
        "",
        "## Columns",
        "",
        "| column | type | unit | meaning |",
        "|---|---|---|---|",
    ]
    for name, col in info["columns"].items():
        lines.append(f"| `{name}` | {col['dtype']} | {col['unit']} | {col['description']} |")
    lines += [
        "",
        "## Loading and splitting",
        "",
        "```python",
        "import pandas as pd",
        'df = pd.read_parquet("DIR/data")                 # or datasets.load_dataset("DIR")',
        "from noodlesim.sample import decode_rgb_png, decode_depth_png",
        "rgb, depth_m = decode_rgb_png(df.crop_rgb_png[0]), decode_depth_png(df.crop_depth_png[0])",
        "```",
        "",
        "No split is stored. Split by `pile_index`: the grasps of a pile share its snapshot and images, so a "
        "pile in both parts leaks. `learn.data.test_pile_mask` holds out a fixed share of piles by index alone.",
        "",
        "## License and origin",
        "",
        "Apache-2.0, as noodlesim. The task and the network it feeds reproduce, in simulation, "
        f"{PAPER}; its 20,000 samples were real grasps of 8 x 100 mm rubber strips.",
        "",
    ]
    return "\n".join(lines)


def write_card(
    root: str | Path, summary: dict, info: dict, figure: str | Path | None, gallery: str | Path | None = None
) -> Path:
    """Writes ``root/README.md`` (atomically). Raises :class:`CardError` when a README.md is there that
    noodlesim did not write."""
    root = Path(root)
    path = root / "README.md"
    if path.is_file() and MARKER not in path.read_text(errors="replace"):
        raise CardError(f"{path}: not written by noodlesim, left as it is (remove it to get the card)")

    def inside(p: str | Path | None) -> str | None:  # a figure outside the dataset: the card cannot link it
        if p is None:
            return None
        try:
            return Path(p).resolve().relative_to(root.resolve()).as_posix()
        except ValueError:
            return None

    return atomic_write_text(path, card_markdown(root, summary, info, inside(figure), inside(gallery)))
