"""A dataset's crops cut again from its stored pile frames at another crop geometry.

Every row of a noodlesim dataset holds the 50 x 50 RGB-D crop the episode cut around its grasp centre
(``camera.crop_side_m`` = 0.100 m at the bin floor). The pile's full top-down frame (320 x 240 px, about
1 px per mm at the floor) is stored once per pile, and every grasp on a pile starts from that same view
(``docs/dataset_format.md``). So a crop of any other side, or pixel count, can be cut again from the
frame without simulating anything: :func:`recrop` writes a dataset view whose rows are the source's
rows with only ``crop_rgb_png`` and ``crop_depth_png`` replaced, cut by
:func:`noodlesim.rendering.crop_rgbd` from the decoded frame, and whose ``meta/info.json`` records the
new geometry (``camera.crop_side_m``, ``camera.crop_px``) and where it came from (``recrop``).

The frame is stored quantised (8-bit RGB, depth in 0.1 mm), the episode cut its crop from the float
render. A recrop at the stored geometry therefore equals the stored crops to within that quantisation;
:func:`recrop` measures the difference on every row it writes at the source's own geometry, and the
tests check it.

    python -m learn.recrop --data DATA --out RUNS/crop-150mm --crop-side-mm 150

A view is an input for ``learn.train``; it is not a generated dataset (``noodlesim validate`` checks
generated ones) and it keeps no shard sidecars.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

from noodlesim import sample
from noodlesim.config import CameraConfig, ConfigError
from noodlesim.dataset.schema import Layout
from noodlesim.io import sha256_bytes
from noodlesim.rendering import CameraModel, RgbdFrame, crop_rgbd

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from learn.data import DatasetError

CROP_COLUMNS = ("crop_rgb_png", "crop_depth_png")


def camera_of(info: dict) -> tuple[CameraModel, CameraConfig]:
    """The top camera (intrinsics, pose, image size) and the crop geometry a dataset's info.json records."""
    cam: dict = info.get("camera") or {}
    try:
        model = CameraModel(
            int(cam["width_px"]),
            int(cam["height_px"]),
            np.asarray(cam["intrinsics"], np.float64),
            np.asarray(cam["world_from_camera"], np.float64),
        )
        crop = CameraConfig(crop_px=int(cam["crop_px"]), crop_side_m=float(cam["crop_side_m"]))
    except (TypeError, KeyError, ValueError) as e:
        raise DatasetError(
            f"meta/info.json: camera: needs width_px, height_px, intrinsics, world_from_camera, "
            f"crop_px and crop_side_m ({type(e).__name__}: {e})"
        ) from None
    return model, crop


def pile_frame(root: Path, pile: int, camera: CameraModel, pile_seed: int | None = None) -> RgbdFrame:
    """Pile ``pile``'s stored top-down frame, decoded: rgb (H, W, 3) uint8, depth (H, W) float32 m.

    The frame files must match the sha256 that the pile's ``.json`` records, and with ``pile_seed``
    the pile must be that one (frames taken from another dataset than the rows are refused)."""
    lay = Layout(root)
    name = f"piles/pile-{pile:06d}"
    try:
        meta = json.loads(lay.pile_json(pile).read_text())
        rgb_bytes, depth_bytes = lay.pile_rgb(pile).read_bytes(), lay.pile_depth(pile).read_bytes()
        rgb = sample.decode_rgb_png(rgb_bytes)
        depth = sample.decode_depth_png(depth_bytes)
    except (OSError, ValueError) as e:
        raise DatasetError(f"{name}: its frame cannot be read ({e})") from None
    sha = meta.get("sha256") or {}
    for key, data in (("rgb_png", rgb_bytes), ("depth_png", depth_bytes)):
        if sha.get(key) != sha256_bytes(data):
            raise DatasetError(f"{name}: its {key} does not match the sha256 in {lay.pile_json(pile).name}")
    if pile_seed is not None and meta.get("pile_seed") != pile_seed:
        raise DatasetError(
            f"{name}: pile_seed {meta.get('pile_seed')} in {root}, the rows say {pile_seed} "
            "(--frames is another dataset than --data?)"
        )
    if rgb.shape[:2] != (camera.height_px, camera.width_px) or depth.shape != rgb.shape[:2]:
        raise DatasetError(
            f"piles/pile-{pile:06d}: frame is {rgb.shape[1]}x{rgb.shape[0]} px (depth {depth.shape[::-1]}), "
            f"info.json's camera is {camera.width_px}x{camera.height_px}"
        )
    return RgbdFrame(rgb=rgb, depth_m=depth, camera=camera)


def recrop(
    data: Path,
    out: Path,
    crop_side_m: float,
    crop_px: int | None = None,
    frames: Path | None = None,
    progress: bool = True,
) -> dict:
    """Writes ``out`` (``out/data/shard-*.parquet`` and ``out/meta/info.json``): ``data``'s rows with
    their crops cut again at ``crop_side_m`` (m at the bin floor) and ``crop_px`` (px; default the
    source's). ``frames`` is the dataset whose ``piles/`` hold the frames (default ``data``; a frozen
    view of a dataset has no ``piles/``). Returns the ``recrop`` record written into info.json, with the
    largest difference to the stored crops when the geometry is the source's own.

    The view is built under ``out.partial`` and renamed into place when whole; an ``out`` that already
    holds a view of the same source and geometry is kept as it is (and its record returned)."""
    data, out = Path(data), Path(out)
    frames = Path(frames) if frames is not None else data
    info_path = Layout(data).info
    if not info_path.is_file():
        raise DatasetError(f"--data {data}: not a noodlesim dataset (no meta/info.json)")
    info = json.loads(info_path.read_text())
    camera, source_crop = camera_of(info)
    try:
        crop = CameraConfig(crop_px=source_crop.crop_px if crop_px is None else crop_px, crop_side_m=crop_side_m)
    except ConfigError as e:
        raise DatasetError(str(e).removeprefix("camera.")) from None  # "crop_side_m: must be ..."
    record = {
        "source": str(data),
        "frames": str(frames),
        "source_crop_side_m": source_crop.crop_side_m,
        "source_crop_px": source_crop.crop_px,
        "crop_side_m": crop.crop_side_m,
        "crop_px": crop.crop_px,
    }
    done = out / "meta" / "info.json"
    if done.is_file():
        old = json.loads(done.read_text()).get("recrop", {})
        if {k: old.get(k) for k in record} != record:
            raise DatasetError(f"--out {out}: holds another recrop ({old}); choose another --out")
        return old
    if out.exists() and any(out.iterdir()):
        raise DatasetError(f"--out {out}: exists and holds files, but no finished recrop; choose another --out")
    shards = sorted(Layout(data).data.glob("shard-*.parquet"))
    if not shards:
        raise DatasetError(f"--data {data}: no data/shard-*.parquet")
    same_geometry = crop == source_crop
    tmp = out.with_name(out.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    (tmp / "data").mkdir(parents=True)
    try:
        t0 = time.perf_counter()
        cached: dict[int, RgbdFrame] = {}
        rows, max_rgb, max_depth_m = 0, 0, 0.0
        bar = tqdm(total=len(shards), desc="recropping", unit="shard", disable=None if progress else True)
        for shard in shards:
            try:
                table = pq.read_table(shard)
            except (pa.ArrowException, OSError) as e:
                raise DatasetError(f"{shard}: not a readable shard: {e}") from None
            piles = table.column("pile_index").to_numpy()
            seeds = table.column("pile_seed").to_numpy()
            xs, ys = table.column("x_m").to_numpy(), table.column("y_m").to_numpy()
            rgb_png, depth_png = [], []
            for i, pile in enumerate(piles):
                pile = int(pile)
                if pile not in cached:
                    cached.clear()  # rows are grouped by pile: one frame in memory at a time
                    cached[pile] = pile_frame(frames, pile, camera, int(seeds[i]))
                cut = crop_rgbd(cached[pile], float(xs[i]), float(ys[i]), crop)
                rgb_b, depth_b = sample.encode_crop(cut)
                rgb_png.append(rgb_b)
                depth_png.append(depth_b)
                if same_geometry:
                    old_rgb = sample.decode_rgb_png(table.column("crop_rgb_png")[i].as_py()).astype(np.int16)
                    old_depth = sample.decode_depth_png(table.column("crop_depth_png")[i].as_py())
                    max_rgb = max(max_rgb, int(np.abs(sample.decode_rgb_png(rgb_b).astype(np.int16) - old_rgb).max()))
                    max_depth_m = max(max_depth_m, float(np.abs(sample.decode_depth_png(depth_b) - old_depth).max()))
            for name, values in zip(CROP_COLUMNS, (rgb_png, depth_png), strict=True):
                k = table.schema.get_field_index(name)
                table = table.set_column(k, table.schema.field(k), pa.array(values, type=pa.binary()))
            pq.write_table(table, tmp / "data" / shard.name)
            rows += table.num_rows
            bar.update()
        bar.close()
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)  # no half-written view is left behind
        raise
    record.update(rows=rows, shards=len(shards), wall_s=round(time.perf_counter() - t0, 1))
    if same_geometry:
        record.update(max_abs_diff_rgb=max_rgb, max_abs_diff_depth_m=max_depth_m)
    info = dict(info, camera={**info["camera"], "crop_px": crop.crop_px, "crop_side_m": crop.crop_side_m})
    info["recrop"] = record
    (tmp / "meta").mkdir()
    (tmp / "meta" / "info.json").write_text(json.dumps(info, indent=2, sort_keys=True))
    if out.exists():
        out.rmdir()  # empty, or the rename below fails with a clear OSError
    tmp.rename(out)
    return record


def main(argv: list[str] | None = None) -> int:
    """CLI entry point: ``python -m learn.recrop``; returns the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="a noodlesim dataset, or a frozen view of one")
    ap.add_argument("--out", type=Path, required=True, help="the view to write (a new folder)")
    ap.add_argument("--crop-side-mm", type=float, required=True, help="the crop's side at the bin floor, mm")
    ap.add_argument("--crop-px", type=int, default=None, help="the crop's side in pixels (default: the source's)")
    ap.add_argument(
        "--frames", type=Path, default=None, help="the dataset whose piles/ hold the frames (default --data)"
    )
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    try:
        rec = recrop(args.data, args.out, args.crop_side_mm / 1000.0, args.crop_px, args.frames, not args.no_progress)
    except DatasetError as e:
        msg = str(e)
        if msg.startswith("crop_side_m:"):
            msg = f"--crop-side-mm: must be a number in [5, 1000] mm, got {args.crop_side_mm}"
        elif msg.startswith("crop_px:"):
            msg = "--crop-px" + msg.removeprefix("crop_px")
        print(f"error: {msg}", file=sys.stderr)
        return 2
    print(json.dumps(rec, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
