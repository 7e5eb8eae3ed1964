"""``noodlesim validate DIR``: checks a dataset against its spec and reports every problem found.

Checks: meta/info.json present, parseable, of a known schema version and consistent with its config;
every expected shard present (and no unexpected ones), its sidecar's sha256 and row count, its Arrow
schema, its sample indices (contiguous, no duplicates), its seeds (re-derived from the dataset seed);
every crop PNG decodes with the right shape and dtype; every pile's files present with the sha256
its .json records, the snapshot loadable and of the dataset's model hash; label sanity (lifted mass
within [0, pile mass] and equal to n_clear strips, NaN only when flagged, counts >= 0, the action
inside the ActionSpace); no temporary files left over. Notes (not problems): the installation's
MuJoCo version or asset hashes differ from the dataset's.

``partial=True`` checks a dataset that is still generating (or was stopped part-way): the shards not
written yet, and the piles none of whose samples is in a written shard, are counted as pending, not
reported as problems, and temporary files are noted (a running generation writes them). Every file
that is there is checked as in a full validation. A pile with a sample in a written shard must be
complete: generation saves a pile before the shards that use it, and a shard's sidecar before the
shard, so a dataset read while it grows is never half-seen.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from noodlesim import io, sample
from noodlesim.dataset import schema
from noodlesim.dataset.generate import (
    GenerationError,
    asset_changes,
    config_from_info,
    pile_seed,
    read_info,
    sample_seed,
)

import numpy as np
import pyarrow.parquet as pq
from tqdm import tqdm

MAX_PER_KIND = 20  # problems of one kind in one file listed one by one, then counted


@dataclass
class Report:
    """What ``validate`` found. ``shards`` and ``piles`` are the dataset's totals (from its config),
    ``samples`` the rows read and ``pending_samples`` those of the missing shards. ``missing_shards``
    and ``missing_piles`` (indices, ascending) are the shards not written and the piles that are not
    there and that no written shard uses. With ``partial`` they are pending, not problems."""

    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    samples: int = 0
    shards: int = 0
    piles: int = 0
    partial: bool = False
    missing_shards: list[int] = field(default_factory=list)
    missing_piles: list[int] = field(default_factory=list)
    pending_samples: int = 0  # the rows of the missing shards
    pending_problems: int = 0  # how many of ``problems`` --partial would not raise (missing, temporary)

    @property
    def ok(self) -> bool:
        """No problem found (with ``partial``, missing shards and piles are not problems)."""
        return not self.problems

    @property
    def complete(self) -> bool:
        """Every shard and pile is there (``ok`` may still be false)."""
        return not self.missing_shards and not self.missing_piles

    def as_dict(self) -> dict:
        """The report as JSON-ready data; missing shards and piles as inclusive ``[first, last]`` runs."""
        return {
            "ok": self.ok,
            "complete": self.complete,
            "partial": self.partial,
            "samples": self.samples,
            "pending_samples": self.pending_samples,
            "shards": self.shards,
            "piles": self.piles,
            "missing_shards": [list(r) for r in _runs(self.missing_shards)],
            "missing_piles": [list(r) for r in _runs(self.missing_piles)],
            "problems": self.problems,
            "notes": self.notes,
        }

    def verdict(self, root: str | Path) -> str:
        """One line: ``OK``, ``OK so far`` (partial, pending work) or the problem count."""
        if not self.ok:
            return f"{len(self.problems)} problem(s) in {root}"
        if self.complete:
            return f"OK: {self.samples} samples in {self.shards} shards, {self.piles} piles ({root})"
        return (
            f"OK so far: {self.samples} of {self.samples + self.pending_samples} samples, "
            f"{self.shards - len(self.missing_shards)} of {self.shards} shards, "
            f"{self.piles - len(self.missing_piles)} of {self.piles} piles ({root}); "
            f"{len(self.missing_shards)} shard(s) still to make: generate --resume makes them"
        )


def _runs(indices: list[int]) -> list[tuple[int, int]]:
    """Ascending indices as inclusive runs of consecutive ones: [1, 2, 3, 7] -> [(1, 3), (7, 7)]."""
    out: list[tuple[int, int]] = []
    for i in indices:
        if out and i == out[-1][1] + 1:
            out[-1] = (out[-1][0], i)
        else:
            out.append((i, i))
    return out


def _decode_checks(tag: str, rgb_b: bytes, depth_b: bytes, px: int) -> list[str]:
    out = []
    try:
        rgb = sample.decode_rgb_png(rgb_b)
        if rgb.shape != (px, px, 3):
            out.append(f"{tag}: crop_rgb_png is {rgb.shape}, expected ({px}, {px}, 3)")
    except ValueError as e:
        out.append(f"{tag}: crop_rgb_png {e}")
    try:
        depth = sample.decode_depth_png(depth_b)
        if depth.shape != (px, px):
            out.append(f"{tag}: crop_depth_png is {depth.shape}, expected ({px}, {px})")
        elif not (depth > 0).all():
            out.append(f"{tag}: crop_depth_png has zero depth pixels")
    except ValueError as e:
        out.append(f"{tag}: crop_depth_png {e}")
    return out


@functools.lru_cache(maxsize=8)
def _sorted_strip_masses_g(scene) -> np.ndarray:
    """The scene's strip masses (g), lightest first (StripConfig.material_factors; a SceneConfig is hashable)."""
    strip = scene.strip
    return np.sort(1e3 * strip.mass_kg * strip.material_factors(scene.strips)[:, 0])


def _label_checks(tag: str, r: dict, info: dict, cfg) -> list[str]:
    from noodlesim.action import Action, ActionError

    out = []
    flagged = bool(r["flagged"])
    pile_g, strip_g = info["pile_mass_g"], info["strip_mass_g"]
    for name in ("lifted_mass_g", "load_mass_g"):
        v = r[name]
        if v is None or (isinstance(v, float) and math.isnan(v)):
            if not flagged:
                out.append(f"{tag}: {name} is NaN but the sample is not flagged")
        elif not math.isfinite(v):
            out.append(f"{tag}: {name} is {v}")
    lifted = r["lifted_mass_g"]
    if lifted is not None and math.isfinite(lifted):
        if not -1e-9 <= lifted <= pile_g + 1e-6:
            out.append(f"{tag}: lifted_mass_g {lifted} outside [0, {pile_g:.3f}] (the pile's mass)")
        n = int(r["n_clear"])
        if cfg.scene.strip.varies:  # strips of their own masses: between the n lightest and the n heaviest
            masses = _sorted_strip_masses_g(cfg.scene)
            lo, hi = float(masses[:n].sum()), float(masses[len(masses) - n :].sum())
            if not lo - 1e-6 <= lifted <= hi + 1e-6:
                out.append(
                    f"{tag}: lifted_mass_g {lifted} is not the mass of n_clear ({n}) strips of this scene "
                    f"([{lo:.4f}, {hi:.4f}] g)"
                )
        elif not math.isclose(lifted, n * strip_g, rel_tol=1e-6, abs_tol=1e-6):
            out.append(f"{tag}: lifted_mass_g {lifted} is not n_clear ({n}) x strip mass {strip_g:.4f} g")
    for name in ("n_clear", "n_dangling", "n_simulated_strips"):
        if not 0 <= r[name] <= cfg.scene.strips:
            out.append(f"{tag}: {name} {r[name]} outside [0, {cfg.scene.strips}]")
    d = r["dangling_mass_g"]
    if d is not None and math.isfinite(d) and not -1e-9 <= d <= pile_g + 1e-6:
        out.append(f"{tag}: dangling_mass_g {d} outside [0, {pile_g:.3f}]")
    if r["unstable"] and not flagged:
        out.append(f"{tag}: unstable but not flagged")
    try:
        w = json.loads(r["warnings"])
        if not isinstance(w, dict):
            out.append(f"{tag}: warnings is not a JSON object")
    except (TypeError, ValueError):
        out.append(f"{tag}: warnings is not valid JSON")
    try:
        Action(r["x_m"], r["y_m"], r["width_mm"], r["depth_m"]).validate(cfg.episode.action_space, cfg.scene.bin)
    except ActionError as e:
        out.append(f"{tag}: action outside the ActionSpace ({e})")
    return out


def _capped(problems: list[str], where: str) -> list[str]:
    if len(problems) <= MAX_PER_KIND:
        return problems
    return problems[:MAX_PER_KIND] + [f"{where}: ... and {len(problems) - MAX_PER_KIND} more problems"]


def _check_shard(lay: schema.Layout, i: int, info: dict, cfg, rep: Report) -> None:
    path = lay.shard(i)
    name = f"data/{path.name}"
    expected = cfg.shard_range(i)
    version = info["schema_version"]
    if not path.exists():
        rep.missing_shards.append(i)
        rep.pending_samples += len(expected)
        return
    sidecar_path = lay.shard_sidecar(i)
    try:
        sidecar = json.loads(sidecar_path.read_text())
        sha = io.sha256_file(path)
        if sidecar.get("sha256") != sha:
            rep.problems.append(
                f"{name}: sha256 {sha[:12]}... does not match the recorded "
                f"{str(sidecar.get('sha256'))[:12]}... (meta/shards/{sidecar_path.name})"
            )
        if sidecar.get("rows") != len(expected):
            rep.problems.append(
                f"meta/shards/{sidecar_path.name}: records {sidecar.get('rows')} rows, expected {len(expected)}"
            )
    except FileNotFoundError:
        rep.problems.append(f"{name}: its sidecar meta/shards/{sidecar_path.name} (sha256, rows) is missing")
    except ValueError as e:
        rep.problems.append(f"meta/shards/{sidecar_path.name}: not valid JSON ({e})")
    try:
        pf = pq.ParquetFile(path)
        file_schema = pf.schema_arrow
        table = pf.read()
    except Exception as e:  # noqa: BLE001  (any reader error is the finding)
        rep.problems.append(f"{name}: unreadable Parquet (truncated or corrupt?): {type(e).__name__}: {e}")
        return
    want_schema = schema.arrow_schema(version)
    if not file_schema.remove_metadata().equals(want_schema):
        got = {f.name: str(f.type) for f in file_schema}
        want = {f.name: str(f.type) for f in want_schema}
        diffs = [
            f"{k}: {got.get(k, 'missing')} (expected {want.get(k, 'no such column')})"
            for k in sorted(set(got) | set(want))
            if got.get(k) != want.get(k)
        ]
        rep.problems.append(
            f"{name}: Arrow schema differs from schema v{version}: "
            + ("; ".join(diffs) if diffs else "nullability or order")
        )
        if set(got) != set(want):
            return
    if table.num_rows != len(expected):
        rep.problems.append(f"{name}: {table.num_rows} rows, expected {len(expected)}")
    rows = table.to_pylist()
    rep.samples += len(rows)
    idx = [r["sample_index"] for r in rows]
    if idx != list(expected):
        dup = sorted({k for k in idx if idx.count(k) > 1})
        rep.problems.append(
            f"{name}: sample_index is not {expected.start}..{expected.stop - 1} in order"
            + (f" (duplicates {dup[:10]})" if dup else f" (got {idx[:5]}...)")
        )
    px = cfg.scene.camera.crop_px
    found: list[str] = []
    for r in rows:
        k = r["sample_index"]
        tag = f"{name} sample {k}"
        p = k // cfg.samples_per_pile
        if r["pile_index"] != p:
            found.append(f"{tag}: pile_index {r['pile_index']}, expected {p}")
        if r["pile_seed"] != pile_seed(cfg.seed, p):
            found.append(f"{tag}: pile_seed does not derive from the dataset seed")
        if r["sample_seed"] != sample_seed(cfg.seed, k):
            found.append(f"{tag}: sample_seed does not derive from the dataset seed")
        if "action_sampler" in r and r["action_sampler"] != cfg.sampler_of(k):
            found.append(
                f"{tag}: action_sampler {r['action_sampler']!r}, its config draws it with {cfg.sampler_of(k)!r}"
            )
        found += _decode_checks(tag, r["crop_rgb_png"], r["crop_depth_png"], px)
        found += _label_checks(tag, r, info, cfg)
    rep.problems += _capped(found, name)


def _check_pile(lay: schema.Layout, p: int, info: dict, cfg, rep: Report) -> None:
    from noodlesim import snapshot

    name = f"piles/{lay.pile_json(p).name}"
    try:
        meta = json.loads(lay.pile_json(p).read_text())
    except FileNotFoundError:
        rep.problems.append(f"{name}: missing (pile {p} incomplete)")
        return
    except ValueError as e:
        rep.problems.append(f"{name}: not valid JSON ({e})")
        return
    seed = pile_seed(cfg.seed, p)
    if meta.get("pile_seed") != seed:
        rep.problems.append(f"{name}: pile_seed {meta.get('pile_seed')}, expected {seed} from the dataset seed")
    files = lay.pile_files(p)
    for key, path in files.items():
        if not path.exists():
            rep.problems.append(f"piles/{path.name}: missing")
            continue
        sha = io.sha256_file(path)
        recorded = meta.get("sha256", {}).get(key)
        if sha != recorded:
            rep.problems.append(
                f"piles/{path.name}: sha256 {sha[:12]}... does not match the recorded {str(recorded)[:12]}... ({name})"
            )
    if files["npz"].exists():
        try:
            snap = snapshot.load(files["npz"])
            if snap.model_hash != info.get("model_hash"):
                rep.problems.append(
                    f"piles/{files['npz'].name}: model hash {snap.model_hash[:12]} is not the "
                    f"dataset's {str(info.get('model_hash'))[:12]}"
                )
            if snap.pile_config.seed != seed:
                rep.problems.append(
                    f"piles/{files['npz'].name}: snapshot seed {snap.pile_config.seed}, expected {seed}"
                )
        except snapshot.SnapshotError as e:
            rep.problems.append(f"piles/{files['npz'].name}: {e}")
    cam = cfg.scene.camera
    for key, decode, shape in (
        ("rgb_png", sample.decode_rgb_png, (cam.height_px, cam.width_px, 3)),
        ("depth_png", sample.decode_depth_png, (cam.height_px, cam.width_px)),
    ):
        if files[key].exists():
            try:
                img = decode(files[key].read_bytes())
                if img.shape != shape:
                    rep.problems.append(f"piles/{files[key].name}: shape {img.shape}, expected {shape}")
            except ValueError as e:
                rep.problems.append(f"piles/{files[key].name}: {e}")


def validate(root: str | Path, partial: bool = False, progress: bool = False) -> Report:
    """Check the dataset at ``root``; see the module docstring. ``progress``: a bar on stderr when it
    is a terminal."""
    lay = schema.Layout(root)
    rep = Report(partial=partial)
    if not lay.root.is_dir():
        rep.problems.append(f"{lay.root}: not a directory")
        return rep
    try:
        info = read_info(lay.root)
    except GenerationError as e:
        rep.problems.append(str(e))
        return rep
    version = info.get("schema_version")
    if version not in schema.SCHEMA_VERSIONS_KNOWN:
        rep.problems.append(
            f"meta/info.json: schema_version {version!r} unknown (this noodlesim reads "
            f"{', '.join(map(str, schema.SCHEMA_VERSIONS_KNOWN))})"
        )
        return rep
    try:
        cfg = config_from_info(info)
    except GenerationError as e:  # it names 'generation' and the field
        rep.problems.append(str(e))
        return rep
    for key, want in (
        ("n_samples", cfg.samples),
        ("samples_per_pile", cfg.samples_per_pile),
        ("samples_per_shard", cfg.samples_per_shard),
        ("seed", cfg.seed),
        ("n_shards", cfg.n_shards),
        ("n_piles", cfg.n_piles),
    ):
        if info.get(key) != want:
            rep.problems.append(f"meta/info.json: {key} {info.get(key)!r} disagrees with its config ({want})")
    if set(info.get("columns", {})) != {c.name for c in schema.columns_of(version)}:
        rep.problems.append("meta/info.json: 'columns' do not list the schema's columns")
    for key in ("mujoco_version", "model_hash", "asset_hashes", "camera", "pile_mass_g", "strip_mass_g"):
        if key not in info:
            rep.problems.append(f"meta/info.json: '{key}' missing")
    if "pile_mass_g" not in info or "strip_mass_g" not in info:
        return rep

    rep.shards, rep.piles = cfg.n_shards, cfg.n_piles
    bar = tqdm(total=cfg.n_shards + cfg.n_piles, desc="validating", unit="file", disable=None if progress else True)
    for i in range(cfg.n_shards):
        _check_shard(lay, i, info, cfg, rep)
        bar.update()
    if rep.missing_shards and not partial:
        shard_runs = _runs(rep.missing_shards)
        rep.pending_problems += len(shard_runs)
        for a, b in shard_runs:
            first, last = cfg.shard_range(a).start, cfg.shard_range(b).stop - 1
            if a == b:
                rep.problems.append(
                    f"data/{lay.shard(a).name}: missing (samples {first}-{last}); run generate --resume to make it"
                )
            else:
                rep.problems.append(
                    f"data/{lay.shard(a).stem}..{lay.shard(b).name}: {b - a + 1} shards missing "
                    f"(samples {first}-{last}); run generate --resume to make them"
                )
    expected_names = {lay.shard(i).name for i in range(cfg.n_shards)}
    for p in sorted(lay.data.glob("*")) if lay.data.is_dir() else []:
        # a writer's temporary files are hidden (".NAME.XXXX.tmp", reported below); any other name is not ours
        if p.name not in expected_names and not (p.name.startswith(".") and p.name.endswith(io.TMP_SUFFIX)):
            rep.problems.append(f"data/{p.name}: unexpected file (the dataset has {cfg.n_shards} shards)")
    if (
        rep.samples != cfg.samples
        and not rep.missing_shards
        and not any("missing" in x or "unreadable" in x for x in rep.problems)
    ):
        rep.problems.append(f"{rep.samples} rows in the shards, meta/info.json says n_samples = {cfg.samples}")
    written = set(range(cfg.n_shards)) - set(rep.missing_shards)
    used = {k // cfg.samples_per_pile for i in written for k in cfg.shard_range(i)}
    for pile in range(cfg.n_piles):
        if pile not in used and not lay.pile_json(pile).exists():
            rep.missing_piles.append(pile)  # not started, or still being built
        else:
            _check_pile(lay, pile, info, cfg, rep)
        bar.update()
    bar.close()
    if rep.missing_piles and not partial:
        pile_runs = _runs(rep.missing_piles)
        rep.pending_problems += len(pile_runs)
        for a, b in pile_runs:
            if a == b:
                rep.problems.append(
                    f"piles/{lay.pile_json(a).name}: missing (pile {a}; no written shard uses it yet, "
                    "generate --resume builds it)"
                )
            else:
                rep.problems.append(
                    f"piles/{lay.pile_json(a).stem}..{lay.pile_json(b).name}: {b - a + 1} piles missing "
                    f"(piles {a}-{b}; no written shard uses them yet, generate --resume builds them)"
                )
    for folder in (lay.meta, lay.meta / "shards", lay.data, lay.piles):
        for t in sorted(folder.glob(f".*{io.TMP_SUFFIX}")) if folder.is_dir() else []:
            if partial:
                rep.notes.append(
                    f"{t.relative_to(lay.root)}: temporary file (a running generation's, or an interrupted one's)"
                )
            else:
                rep.pending_problems += 1
                rep.problems.append(
                    f"{t.relative_to(lay.root)}: temporary file left by an interrupted run (generate --resume removes it)"
                )

    import mujoco

    if info.get("mujoco_version") != mujoco.__version__:
        rep.notes.append(
            f"dataset made with MuJoCo {info.get('mujoco_version')}, this is {mujoco.__version__}: "
            "replay will not reproduce its labels exactly"
        )
    changed = asset_changes(info.get("asset_hashes", {}))
    if changed:
        rep.notes.append(f"assets differ from this installation's: {', '.join(changed[:10])}")
    return rep
