"""A synthetic dataset directory in the dataset format, for tests and smoke runs while no simulated
dataset exists.

It is written like a generated one: :class:`noodlesim.sample.SampleRow` rows through the dataset's
writer (:mod:`noodlesim.dataset.writer`, shards with sidecars) and a ``meta/info.json`` of the same
layout (:func:`noodlesim.dataset.generate.build_info` of :func:`synthetic_config`, plus
``"synthetic": true``); it has no pile snapshots, only a ``piles/pile-*.json`` per pile with the
synthetic parameters. The config is the default scene in a 200 x 160 mm bin with grasps 2.5-20 mm deep
(what the synthetic rows hold), so ``learn.normalize`` reads its ranges as for any dataset.

Each pile has a base surface height and a strip density; each sample's crop draws random 8 x 100 mm
strips (4 x 50 px at 2 mm/px) stacked 1.5 mm per layer on that surface. The label is plausible and
learnable, not physical: ``lifted_mass_g ~ 0.016 * width_mm * depth_mm * strip_layers_under_gripper``
(the mean stack count within the finger circle) plus noise, clipped at 0; a few rows are flagged with
NaN labels, as failed simulations are. ``python -m learn.synthetic OUT --piles 10 --per-pile 50``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from noodlesim import io
from noodlesim.action import ActionSpace
from noodlesim.config import DEFAULT_SCENE, BinConfig, SceneConfig, scene_preset
from noodlesim.sample import DEPTH_UNITS_PER_M, SampleRow, encode_depth_png, encode_rgb_png

import cv2
import numpy as np

SYNTHETIC_SCENE: SceneConfig = dataclasses.replace(
    scene_preset(DEFAULT_SCENE), bin=BinConfig(inner_length_m=0.2, inner_width_m=0.16)
)
SYNTHETIC_ACTIONS = ActionSpace(depth_max_m=0.020)
CAMERA_Z_M = SYNTHETIC_SCENE.camera.height_m  # 0.5 m
CROP_PX = SYNTHETIC_SCENE.camera.crop_px  # 50
PX_M = SYNTHETIC_SCENE.camera.crop_side_m / CROP_PX  # 2 mm per pixel


def synthetic_config(piles: int, per_pile: int, seed: int, samples_per_shard: int):
    """The GenerationConfig a synthetic dataset's meta/info.json records."""
    from noodlesim.dataset.config import GenerationConfig
    from noodlesim.episode import EpisodeConfig

    return GenerationConfig(
        samples=piles * per_pile,
        samples_per_pile=per_pile,
        samples_per_shard=samples_per_shard,
        seed=seed,
        scene=SYNTHETIC_SCENE,
        episode=EpisodeConfig(action_space=SYNTHETIC_ACTIONS),
    )


def _crop(rng: np.random.Generator, base_z: float, n_strips: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rgb (H, W, 3) uint8, depth (H, W) float64 m in whole 0.1 mm steps, layers (H, W) int)."""
    layers = np.zeros((CROP_PX, CROP_PX), np.int32)
    colour = np.zeros((CROP_PX, CROP_PX, 3), np.float32)
    colour[:] = (90, 90, 95)  # bin floor / lower strips in shadow
    for _ in range(n_strips):
        cx, cy = rng.uniform(-10, 60, size=2)
        ang = rng.uniform(0, 180)
        box = cv2.boxPoints(((float(cx), float(cy)), (50.0, 4.0), float(ang))).astype(np.int32)
        mask = np.zeros_like(layers, np.uint8)
        cv2.fillConvexPoly(mask, box, 1)
        m = mask.astype(bool)
        layers[m] += 1
        hue = np.array([200, 160, 60], np.float32) * rng.uniform(0.8, 1.1)
        colour[m] = np.clip(hue * (0.7 + 0.1 * np.minimum(layers[m, None], 3)), 0, 255)
    z = base_z + 0.0015 * layers
    depth = np.clip((CAMERA_Z_M - z) * DEPTH_UNITS_PER_M + rng.normal(0, 2, z.shape), 0, 65535).astype(np.uint16)
    rgb = np.clip(colour + rng.normal(0, 4, colour.shape), 0, 255).astype(np.uint8)
    return rgb, depth.astype(np.float64) / DEPTH_UNITS_PER_M, layers


def write_synthetic_dataset(
    out: str | Path,
    piles: int = 4,
    per_pile: int = 20,
    seed: int = 0,
    samples_per_shard: int = 32,
    flag_rate: float = 0.03,
    covering_piles: int = 0,
) -> Path:
    """Writes the dataset to ``out`` (which must hold no file yet); returns ``out``. ``covering_piles``:
    the rows of the last that many piles say ``action_sampler="covering"``, as the 20k dataset's second
    half does (their actions are drawn as the others': the column is for tests of per-sampler code)."""
    from noodlesim.dataset import schema, writer
    from noodlesim.dataset.generate import build_info

    out = Path(out)
    lay = schema.Layout(out)
    cfg = synthetic_config(piles, per_pile, seed, samples_per_shard)
    try:
        io.RunDir(out, "meta/info.json", noun="dataset").open({**build_info(cfg), "synthetic": True}, resume=False)
    except io.RunDirError as e:
        raise ValueError(f"out: {e}") from None
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:CROP_PX, 0:CROP_PX] - (CROP_PX - 1) / 2
    r_px = np.hypot(xx, yy)
    rows: list[SampleRow] = []
    for p in range(piles):
        pile_seed = int(rng.integers(2**31))
        prng = np.random.default_rng(pile_seed)
        base_z = float(prng.uniform(0.0, 0.03))
        density = float(prng.uniform(2, 14))
        io.atomic_write_json(
            lay.pile_json(p), {"pile_seed": pile_seed, "synthetic": True, "base_z_m": base_z, "density": density}
        )
        for _ in range(per_pile):
            sample_seed = int(prng.integers(2**31))
            srng = np.random.default_rng(sample_seed)
            rgb, depth_m, layers = _crop(srng, base_z, int(srng.poisson(density)))
            width = float(srng.uniform(30, 80))
            dep = float(srng.uniform(0.0025, 0.020))
            inside = r_px <= width / 2 / (PX_M * 1e3)
            stack = float(layers[inside].mean())
            mass = max(0.0, 0.004 * width * dep * 1e3 * stack * 4 + srng.normal(0, 0.5))
            flagged = bool(srng.random() < flag_rate)
            surface = base_z + 0.0015 * float(np.percentile(layers[r_px <= 10], 90))
            x_m = float(srng.uniform(-0.05, 0.05))  # the draws in this order: the data of earlier versions
            y_m = float(srng.uniform(-0.04, 0.04))
            load = float("nan") if flagged else mass + float(srng.normal(0, 0.3))
            rows.append(
                SampleRow(
                    sample_index=len(rows),
                    pile_index=p,
                    pile_seed=pile_seed,
                    sample_seed=sample_seed,
                    action_sampler="covering" if p >= piles - covering_piles else "uniform",
                    x_m=x_m,
                    y_m=y_m,
                    width_mm=width,
                    depth_m=dep,
                    lifted_mass_g=float("nan") if flagged else mass,
                    load_mass_g=load,
                    n_clear=int(mass // 0.9),
                    n_dangling=0,
                    dangling_mass_g=0.0,
                    surface_z_m=surface,
                    target_z_m=surface - dep,
                    depth_clamped=False,
                    final_width_mm=max(20.0, width - 10),
                    flagged=flagged,
                    unstable=False,
                    warnings=json.dumps({"synthetic": 1} if flagged else {}),
                    n_simulated_strips=0,
                    sim_time_s=0.0,
                    wall_time_s=0.0,
                    crop_rgb_png=encode_rgb_png(rgb),
                    crop_depth_png=encode_depth_png(depth_m),
                )
            )
    for i in range(cfg.n_shards):
        writer.write_shard(lay, i, [rows[k] for k in cfg.shard_range(i)], {"synthetic": True})
    return out


def main(argv: list[str] | None = None) -> int:
    """CLI entry point: ``python -m learn.synthetic``; returns the exit status."""
    from noodlesim.cli_options import int_in

    positive = int_in(1)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--piles", type=positive, default=10)
    ap.add_argument("--per-pile", type=positive, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--samples-per-shard", type=positive, default=256)
    a = ap.parse_args(argv)
    try:
        write_synthetic_dataset(a.out, a.piles, a.per_pile, a.seed, a.samples_per_shard)
    except ValueError as e:  # an OUT that holds something (ConfigError is a ValueError too)
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {a.piles * a.per_pile} synthetic samples to {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
