"""MuJoCo Warp against C MuJoCo on stored grasps: label agreement and batched throughput.

The reference is a set of piles and the C MuJoCo labels of grasps on them, as made by
``experiments/warp_fixture.py`` (``tests/fixtures/warp-c-labels`` is one, committed):

    fixture = load_fixture("tests/fixtures/warp-c-labels")
    rows = agreement_rows(fixture, device="cuda:0")       # every stored grasp once, in Warp
    print(agreement(rows, fixture.strip_mass_g))           # bias, |diff|, share within one strip
    print(throughput(fixture, worlds=1024, device="cuda:0"))

``experiments/device_check.py`` runs both at 64, 256 and 1,024 worlds on a GPU (``--dry-run``: a few
worlds on Warp's CPU device). Needs the optional extra ``.[warp]``.
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from noodlesim import snapshot as snapshot_mod
from noodlesim.action import Action

import numpy as np

SHIFTED_FILE = "labels-shifted.csv"
HEAVY_G = 25.0  # the heavy-grasp class of the Warp bias study (issue 18): 25 g and more by C's label


@dataclass(frozen=True)
class StoredGrasp:
    """One grasp and its C MuJoCo labels (grams; the action in the bin frame, metres / mm)."""

    sample_index: int
    pile_index: int
    action: Action
    lifted_mass_g: float
    load_mass_g: float
    n_clear: int


@dataclass(frozen=True)
class Fixture:
    """Piles (exact snapshots, by pile index) and the C labels of stored grasps on them."""

    root: Path
    piles: dict[int, snapshot_mod.Snapshot]
    grasps: tuple[StoredGrasp, ...]
    source: dict
    strip_mass_g: float
    # C's labels of stored grasps moved in x (``labels-shifted.csv``, experiments/warp_fixture.py
    # --shift): sample index -> {dx_mm: lifted_mass_g}; empty where the fixture has none
    shifted: dict[int, dict[float, float]] = field(default_factory=dict)

    @property
    def episode_config(self):
        """The episode options its C labels were made with: the body-mass rule its source records
        (fixtures from before the rule counted every clear strip)."""
        from noodlesim.episode import EpisodeConfig
        from noodlesim.episode.config import upgrade_episode

        return EpisodeConfig(**upgrade_episode({k: self.source[k] for k in ("lifted_label",) if k in self.source}))

    def of_pile(self, pile: int) -> list[StoredGrasp]:
        """The stored grasps on pile index ``pile``, in the fixture's order."""
        return [g for g in self.grasps if g.pile_index == pile]

    def c_envelope(self, sample_index: int) -> tuple[float, ...]:
        """The lifted masses (g) C MuJoCo gives the stored grasp and the same grasp moved by the
        fixture's shifts (a tenth of a millimetre or two), sorted and distinct: the outcomes of that
        grasp within C's own chaos. Just the stored label where no shifted labels are stored."""
        stored = next(g.lifted_mass_g for g in self.grasps if g.sample_index == sample_index)
        return tuple(sorted({round(v, 6) for v in (stored, *self.shifted.get(sample_index, {}).values())}))


class FixtureError(ValueError):
    """The fixture directory is incomplete or its files do not parse."""


def load_fixture(root: str | Path) -> Fixture:
    """Reads ``labels.csv``, ``source.json`` and the ``pile-NNNNNN.npz`` snapshots of ``root``.
    Flagged grasps are left out (their C labels are not a reference)."""
    root = Path(root)
    for name in ("labels.csv", "source.json"):
        if not (root / name).is_file():
            raise FixtureError(f"fixture {root}: {name} is missing (make one with experiments/warp_fixture.py)")
    source = json.loads((root / "source.json").read_text())
    grasps = []
    with open(root / "labels.csv", newline="") as f:
        for i, r in enumerate(csv.DictReader(f)):
            try:
                if r["flagged"] == "True":
                    continue
                grasps.append(
                    StoredGrasp(
                        sample_index=int(r["sample_index"]),
                        pile_index=int(r["pile_index"]),
                        action=Action(float(r["x_m"]), float(r["y_m"]), float(r["width_mm"]), float(r["depth_m"])),
                        lifted_mass_g=float(r["lifted_mass_g"]),
                        load_mass_g=float(r["load_mass_g"]),
                        n_clear=int(r["n_clear"]),
                    )
                )
            except (KeyError, ValueError) as e:
                raise FixtureError(f"fixture {root}: labels.csv row {i + 1}: {e}") from e
    piles = {}
    for p in sorted({g.pile_index for g in grasps}):
        path = root / f"pile-{p:06d}.npz"
        if not path.is_file():
            raise FixtureError(f"fixture {root}: {path.name} is missing (labels.csv has grasps on pile {p})")
        piles[p] = snapshot_mod.load(path)
    strip_mass_g = float(next(iter(piles.values())).scene_config.strip.mass_kg * 1e3)
    shifted: dict[int, dict[float, float]] = {}
    if (root / SHIFTED_FILE).is_file():
        with open(root / SHIFTED_FILE, newline="") as f:
            for i, r in enumerate(csv.DictReader(f)):
                try:
                    if r["flagged"] == "True":
                        continue
                    shifted.setdefault(int(r["sample_index"]), {})[float(r["dx_mm"])] = float(r["lifted_mass_g"])
                except (KeyError, ValueError) as e:
                    raise FixtureError(f"fixture {root}: {SHIFTED_FILE} row {i + 1}: {e}") from e
    return Fixture(root, piles, tuple(grasps), source, strip_mass_g, shifted)


def agreement_rows(
    fixture: Fixture,
    device: str | None = None,
    piles: list[int] | None = None,
    per_pile: int | None = None,
    select: str = "first",
    progress=None,
) -> list[dict]:
    """Runs stored grasps in Warp, one batch per pile, one world per grasp; returns a row per grasp
    with both labels. ``per_pile`` caps the grasps per pile: its first ones, or (``select='light'``)
    its lightest non-empty ones by C's label (below :data:`HEAVY_G`), or (``select='heavy'``) those of
    :data:`HEAVY_G` or more. ``progress(pile, n, seconds)`` is
    called after each batch."""
    from noodlesim.warp_episodes import WarpEpisodes

    rows = []
    for p in piles if piles is not None else sorted(fixture.piles):
        grasps = select_grasps(fixture, p, select, per_pile)
        if not grasps:
            continue
        t = time.perf_counter()
        with WarpEpisodes(fixture.piles[p], fixture.episode_config, device=device) as batch:
            results = batch.run([g.action for g in grasps])
        if progress:
            progress(p, len(grasps), time.perf_counter() - t)
        for g, r in zip(grasps, results):
            rows.append(
                {
                    "pile": p,
                    "sample_index": g.sample_index,
                    "c_lifted_mass_g": g.lifted_mass_g,
                    "warp_lifted_mass_g": float(r.lifted_mass_g),
                    "c_load_mass_g": g.load_mass_g,
                    "warp_load_mass_g": float(r.load_mass_g),
                    "c_n_clear": g.n_clear,
                    "warp_n_clear": int(r.n_clear),
                    "warp_flagged": bool(r.flagged),
                    "warp_warnings": dict(r.warnings),
                    "c_envelope_g": list(fixture.c_envelope(g.sample_index)),
                }
            )
    return rows


def within_envelope(row: dict, strip_mass_g: float) -> bool:
    """Warp's lifted mass within one strip of one of C's outcomes of that grasp (``c_envelope_g``:
    the stored label and the labels of the grasp moved by the fixture's shifts)."""
    env = row.get("c_envelope_g") or [row["c_lifted_mass_g"]]
    return any(abs(row["warp_lifted_mass_g"] - c) <= strip_mass_g + 1e-6 for c in env)


def select_grasps(fixture: Fixture, pile: int, select: str = "first", per_pile: int | None = None) -> list[StoredGrasp]:
    """The stored grasps of ``pile`` that a study runs: all (``first``), the lightest non-empty ones
    (``light``: C below :data:`HEAVY_G`, lightest first) or the heavy ones (``heavy``: :data:`HEAVY_G`
    or more), at most ``per_pile``."""
    grasps = fixture.of_pile(pile)
    if select == "light":
        grasps = [g for g in grasps if 0 < g.lifted_mass_g < HEAVY_G]
        grasps = sorted(grasps, key=lambda g: (g.lifted_mass_g, g.sample_index))
    elif select == "heavy":
        grasps = [g for g in grasps if g.lifted_mass_g >= HEAVY_G]
    elif select != "first":
        raise ValueError(f"select: 'first', 'light' or 'heavy', got {select!r}")
    return grasps[:per_pile] if per_pile else grasps


def c_shift_rows(
    fixture: Fixture,
    offsets_mm: tuple[float, ...] = (0.1, -0.1),
    select: str = "heavy",
    per_pile: int | None = None,
    progress=None,
) -> list[dict]:
    """C MuJoCo's own spread, the floor any other simulator is judged against: each selected stored
    grasp rerun in C with its x moved by each offset (mm), one row per grasp and offset with the
    stored and the moved label. ``progress(pile, n, seconds)`` is called after each pile."""
    rows = []
    for p in sorted(fixture.piles):
        grasps = select_grasps(fixture, p, select, per_pile)
        if not grasps:
            continue
        t = time.perf_counter()
        jobs = [(k, g.action, dx) for k, g in enumerate(grasps) for dx in offsets_mm]
        for k, dx, mass, flagged in _c_task((fixture.piles[p], jobs, fixture.episode_config)):
            rows.append(
                {
                    "pile": p,
                    "sample_index": grasps[k].sample_index,
                    "dx_mm": dx,
                    "c_lifted_mass_g": grasps[k].lifted_mass_g,
                    "moved_lifted_mass_g": mass,
                    "moved_flagged": flagged,
                }
            )
        if progress:
            progress(p, len(grasps), time.perf_counter() - t)
    return rows


def shift_spread(rows: list[dict], strip_mass_g: float) -> dict:
    """C's spread over :func:`c_shift_rows` (unflagged rows): mean |moved - stored| (g), its bias and
    the share within one strip, pooled over the offsets and per offset."""

    def stats(rs: list[dict]) -> dict:
        d = np.array([r["moved_lifted_mass_g"] - r["c_lifted_mass_g"] for r in rs], dtype=float)
        if not d.size:
            return {"n": 0}
        return {
            "n": int(d.size),
            "mean_abs_diff_g": float(np.abs(d).mean()),
            "bias_g": float(d.mean()),
            "within_one_strip": float(np.mean(np.abs(d) <= strip_mass_g + 1e-6)),
        }

    ok = [r for r in rows if not r["moved_flagged"]]
    return {
        "all": stats(ok),
        "flagged": len(rows) - len(ok),
        "per_offset": {str(dx): stats([r for r in ok if r["dx_mm"] == dx]) for dx in sorted({r["dx_mm"] for r in ok})},
    }


def _class_stats(c: np.ndarray, w: np.ndarray, strip_mass_g: float) -> dict:
    if not c.size:
        return {"n": 0}
    st = run_stats(w, c, strip_mass_g)
    return {"n": int(c.size), "c_mean_g": float(c.mean()), "warp_mean_g": st.pop("mean_g"), **st}


def _envelope_share(rows: list[dict], strip_mass_g: float) -> float | None:
    return float(np.mean([within_envelope(r, strip_mass_g) for r in rows])) if rows else None


def agreement(rows: list[dict], strip_mass_g: float, heavy_g: float = HEAVY_G) -> dict:
    """Warp-vs-C label agreement over the unflagged rows of :func:`agreement_rows`: overall, for light
    (C below ``heavy_g``) and heavy grasps. ``bias_pct`` is Warp's mean minus C's over C's mean;
    ``within_one_strip`` the share of grasps whose lifted masses differ by at most one strip."""
    ok = [r for r in rows if not r["warp_flagged"]]
    c = np.array([r["c_lifted_mass_g"] for r in ok], dtype=float)
    w = np.array([r["warp_lifted_mass_g"] for r in ok], dtype=float)
    heavy = c >= heavy_g
    load = np.array([abs(r["warp_load_mass_g"] - r["c_load_mass_g"]) for r in ok], dtype=float)
    light_rows = [r for r, h in zip(ok, heavy) if not h]
    heavy_rows = [r for r, h in zip(ok, heavy) if h]
    return {
        "grasps": len(rows),
        "flagged": len(rows) - len(ok),
        "all": {**_class_stats(c, w, strip_mass_g), "within_c_envelope": _envelope_share(ok, strip_mass_g)},
        "light": {
            **_class_stats(c[~heavy], w[~heavy], strip_mass_g),
            "within_c_envelope": _envelope_share(light_rows, strip_mass_g),
        },
        "heavy": {
            **_class_stats(c[heavy], w[heavy], strip_mass_g),
            "within_c_envelope": _envelope_share(heavy_rows, strip_mass_g),
        },
        "load_mean_abs_diff_g": float(load.mean()) if load.size else None,
        "heavy_g": heavy_g,
    }


def device_memory(device: str) -> dict:
    """Warp's view of the device's memory (bytes): total, free, and the memory pool's high-water mark
    since the process started (``None`` where Warp has no such figure, e.g. on the CPU)."""
    import warp as wp

    d = wp.get_device(device)
    out: dict = {"device": str(d), "total_bytes": None, "free_bytes": None, "pool_high_bytes": None}
    if d.is_cuda:
        out["total_bytes"] = int(d.total_memory)
        out["free_bytes"] = int(d.free_memory)
        if wp.is_mempool_enabled(d):
            out["pool_high_bytes"] = int(wp.get_mempool_used_mem_high(d))
    return out


def throughput(
    fixture: Fixture, worlds: int, device: str | None = None, pile: int | None = None, graph: bool = True
) -> dict:
    """One batch of ``worlds`` worlds on one pile (its stored grasps repeated to fill the batch):
    samples/s over the batch's wall time (plans, ``put_data``, stepping and labels), the flagged worlds,
    and the device's memory after it; ``graph``: the step replayed as a Warp graph (``WarpEpisodes``),
    and whether it was. The first batch of a process also compiles Warp's kernels: run a warm-up first
    (``throughput(..., worlds=1)``) when the figure is to be reported."""
    from noodlesim.warp_episodes import WarpEpisodes

    p = pile if pile is not None else sorted(fixture.piles)[0]
    grasps = fixture.of_pile(p)
    actions = [grasps[i % len(grasps)].action for i in range(worlds)]
    t = time.perf_counter()
    with WarpEpisodes(fixture.piles[p], fixture.episode_config, device=device, graph=graph) as batch:
        t_run = time.perf_counter()
        results = batch.run(actions)
        run_s = time.perf_counter() - t_run
        dev, graph_used = batch.device, batch.graph
    total_s = time.perf_counter() - t
    return {
        "worlds": worlds,
        "pile": p,
        "device": dev,
        "run_s": run_s,
        "setup_s": total_s - run_s,
        "samples_per_s": worlds / run_s,
        "graph": graph_used,
        "flagged": int(sum(r.flagged for r in results)),
        "memory": device_memory(dev),
    }


def c_baseline(fixture: Fixture, pile: int | None = None, grasps: int = 1) -> dict:
    """C MuJoCo on the same machine and pile, one grasp after another: the baseline of the speed
    ratio (seconds per sample of one process, i.e. of one CPU core)."""
    from noodlesim.episode import Episode

    p = pile if pile is not None else sorted(fixture.piles)[0]
    todo = fixture.of_pile(p)[:grasps]
    with Episode(fixture.piles[p], fixture.episode_config) as ep:
        t = time.perf_counter()
        for g in todo:
            ep.run(g.action, keep_images=False)
        s = (time.perf_counter() - t) / len(todo)
    return {"pile": p, "grasps": len(todo), "s_per_sample": s, "samples_per_s": 1.0 / s}


def _contact_keys(flex: np.ndarray, elem: np.ndarray, geom: np.ndarray) -> list[tuple]:
    """One key per contact: its two sides, each (flex id, element id) or (-1, geom id), sorted."""
    keys = []
    for f, e, g in zip(flex, elem, geom, strict=True):
        a = (int(f[0]), int(e[0])) if f[0] >= 0 else (-1, int(g[0]))
        b = (int(f[1]), int(e[1])) if f[1] >= 0 else (-1, int(g[1]))
        keys.append(tuple(sorted((a, b))))
    return keys


def rest_contacts(
    snap: snapshot_mod.Snapshot, device: str | None = None, flex_dedup_m: float = 0.0, config=None
) -> dict:
    """The contacts of a pile at rest (its restored state, one forward pass with the episode's
    options) in C MuJoCo and in MuJoCo Warp, compared pair by pair: the minimal reproduction of the
    heavy-grasp bias of issue 18. ``flex_dedup_m`` is MuJoCo Warp's flex-contact merge distance (0:
    :class:`noodlesim.warp_episodes.WarpEpisodes`' default; 0.001: MuJoCo Warp's own, 4.0.0 and 4.1.0).

    Returns counts (``c``, ``warp``), the element pairs in contact in only one of them, the contacts
    of element pairs C has more of, and ``max_pos_mismatch_m``: the largest distance from a Warp
    contact to the nearest C contact of the same element pair (0 when Warp's are a subset of C's)."""
    from noodlesim.episode import Episode, EpisodeConfig, grasp_solver_options
    from noodlesim.warp_episodes import flex_dedup, import_warp

    import mujoco

    wp, mjw = import_warp()
    if device is not None:
        wp.set_device(device)
    cfg = config or EpisodeConfig()
    with Episode(snap, cfg) as ep:
        m = ep.scene.model
        d = mujoco.MjData(m)
        mujoco.mj_copyData(d, m, ep.start_data)
        with grasp_solver_options(m, cfg):
            mujoco.mj_forward(m, d)
            mw = mjw.put_model(m)
        nc = d.ncon
        cc = d.contact
        c_active = cc.efc_address[:nc] >= 0
        c_keys = _contact_keys(cc.flex[:nc][c_active], cc.elem[:nc][c_active], cc.geom[:nc][c_active])
        c_pos = cc.pos[:nc][c_active]
        dw = mjw.put_data(m, d, nworld=1, nconmax=max(4 * nc, 64), njmax=max(16 * nc, 64))
        with flex_dedup(mjw, flex_dedup_m):
            mjw.forward(mw, dw)
        wp.synchronize()
    n = int(dw.nacon.numpy()[0])
    wc = dw.contact
    keep = ((wc.type.numpy()[:n] & 1) != 0) & (wc.efc_address.numpy()[:n, 0] >= 0)
    w_keys = _contact_keys(wc.flex.numpy()[:n][keep], wc.elem.numpy()[:n][keep], wc.geom.numpy()[:n][keep])
    w_pos = wc.pos.numpy()[:n][keep]
    by_c: dict[tuple, list[int]] = {}
    by_w: dict[tuple, list[int]] = {}
    for i, k in enumerate(c_keys):
        by_c.setdefault(k, []).append(i)
    for i, k in enumerate(w_keys):
        by_w.setdefault(k, []).append(i)
    mismatch = 0.0
    for k, iw in by_w.items():
        ic = by_c.get(k)
        if not ic:
            mismatch = float("inf")
            continue
        dist = np.linalg.norm(w_pos[iw][:, None] - c_pos[ic][None], axis=2)
        mismatch = max(mismatch, float(dist.min(axis=1).max()))
    strip_strip = sum(1 for k in c_keys if k[0][0] >= 0 and k[1][0] >= 0)
    return {
        "flex_dedup_m": flex_dedup_m,
        "c": len(c_keys),
        "warp": len(w_keys),
        "c_strip_strip": strip_strip,
        "warp_strip_strip": sum(1 for k in w_keys if k[0][0] >= 0 and k[1][0] >= 0),
        "elem_pairs_only_c": sum(1 for k in by_c if k not in by_w),
        "elem_pairs_only_warp": sum(1 for k in by_w if k not in by_c),
        "elem_pairs_c_more": sum(1 for k, ic in by_c.items() if k in by_w and len(ic) > len(by_w[k])),
        "elem_pairs_warp_more": sum(1 for k, iw in by_w.items() if k in by_c and len(iw) > len(by_c[k])),
        "max_pos_mismatch_m": mismatch,
    }


# ---------------------------------------------------------------- heavy grasps chosen by their action
HEAVY_WIDTH_MM = (55.0, 80.0)  # deep, wide grasps: heavy by expectation (fixture: 20 such, C 19-88 g)
HEAVY_DEPTH_M = (0.035, 0.055)


def heavy_study_grasps(fixture: Fixture, per_pile: int, seed: int = 0) -> list[tuple[int, Action]]:
    """``per_pile`` new grasps per fixture pile, deep and wide (:data:`HEAVY_WIDTH_MM`,
    :data:`HEAVY_DEPTH_M`, uniform), at uniform positions that keep the fingers inside the walls:
    heavy by their action, so that comparing simulators on them selects on no simulated outcome (a
    selection by C's label makes every re-run of the grasps, C's own included, come out lighter)."""
    from noodlesim.episode import EpisodeConfig

    space = EpisodeConfig().action_space
    out = []
    for p in sorted(fixture.piles):
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(p,)))
        bin_ = fixture.piles[p].scene_config.bin
        for _ in range(per_pile):
            width = float(rng.uniform(*HEAVY_WIDTH_MM))
            depth = float(rng.uniform(*HEAVY_DEPTH_M))
            hx, hy = space.xy_limits_m(bin_, width)
            out.append((p, Action(float(rng.uniform(-hx, hx)), float(rng.uniform(-hy, hy)), width, depth)))
    return out


def _c_task(args: tuple) -> list[tuple[int, float, float, bool]]:
    """C MuJoCo on one pile (``args``: its snapshot, (index, action, dx_mm) jobs and the fixture's
    episode config), the grasps moved in x by dx: (index, dx_mm, lifted_mass_g, flagged) rows in job
    order. One process's share of :func:`c_labels`; :func:`c_shift_rows` runs it in-process."""
    from dataclasses import replace

    from noodlesim.episode import Episode

    snap, jobs, config = args
    out = []
    with Episode(snap, config) as ep:
        for i, action, dx in jobs:
            r = ep.run(replace(action, x_m=action.x_m + 1e-3 * dx), keep_images=False)
            out.append((i, dx, float(r.lifted_mass_g), bool(r.flagged)))
    return out


def c_labels(
    fixture: Fixture,
    grasps: list[tuple[int, Action]],
    offsets_mm: tuple[float, ...] = (0.0, 0.1, -0.1),
    workers: int = 1,
    progress=None,
) -> dict[float, np.ndarray]:
    """C MuJoCo's lifted mass (g) of each grasp (pile, action) moved in x by each offset (mm):
    {offset: (len(grasps),) array, NaN where flagged}. ``workers`` processes share the runs (spawned:
    each compiles its piles and opens its own renderer); C is deterministic, so the result does not
    depend on ``workers``. ``progress(done, total)`` after each finished share."""
    jobs = [(i, p, a, dx) for i, (p, a) in enumerate(grasps) for dx in offsets_mm]
    n_tasks = max(1, min(len(jobs), workers * 2))
    by_pile: dict[int, list] = {}
    for i, p, a, dx in jobs:
        by_pile.setdefault(p, []).append((i, a, dx))
    tasks = []
    per_task = max(1, -(-len(jobs) // n_tasks))
    for p, js in sorted(by_pile.items()):
        for k in range(0, len(js), per_task):
            tasks.append((fixture.piles[p], js[k : k + per_task], fixture.episode_config))
    out = {dx: np.full(len(grasps), np.nan) for dx in offsets_mm}
    done = 0

    def take(rows) -> None:
        nonlocal done
        for i, dx, mass, flagged in rows:
            out[dx][i] = np.nan if flagged else mass
        done += len(rows)
        if progress:
            progress(done, len(jobs))

    if workers <= 1:
        for t in tasks:
            take(_c_task(t))
        return out
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        for fut in as_completed([pool.submit(_c_task, t) for t in tasks]):
            take(fut.result())
    return out


def warp_labels(fixture: Fixture, grasps: list[tuple[int, Action]], device: str | None = None) -> np.ndarray:
    """MuJoCo Warp's lifted mass (g) of each grasp, one batch per pile (NaN where flagged)."""
    from noodlesim.warp_episodes import WarpEpisodes

    out = np.full(len(grasps), np.nan)
    for p in sorted({p for p, _ in grasps}):
        idx = [i for i, (q, _) in enumerate(grasps) if q == p]
        with WarpEpisodes(fixture.piles[p], fixture.episode_config, device=device) as batch:
            results = batch.run([grasps[i][1] for i in idx])
        for i, r in zip(idx, results):
            out[i] = np.nan if r.flagged else float(r.lifted_mass_g)
    return out


def run_stats(x: np.ndarray, c: np.ndarray, strip_mass_g: float | None = None, boot_idx=None) -> dict:
    """One run's labels ``x`` against C's labels ``c`` of the same grasps ((grasps,) each, grams): its mean,
    bias (g, % of C's mean), mean |diff| and share lighter; with ``boot_idx`` ((resamples, grasps)
    indices) the bias's 95% bootstrap interval, with ``strip_mass_g`` the share within one strip."""
    d = x - c
    out: dict = {
        "mean_g": float(x.mean()),
        "bias_g": float(d.mean()),
        "bias_pct": float(100 * d.mean() / c.mean()) if c.mean() > 0 else None,
        "mean_abs_diff_g": float(np.abs(d).mean()),
        "lighter_share": float(np.mean(d < 0)),
    }
    if boot_idx is not None:
        out["bias_95_g"] = [float(v) for v in np.percentile(d[boot_idx].mean(axis=1), [2.5, 97.5])]
    if strip_mass_g is not None:
        out["within_one_strip"] = float(np.mean(np.abs(d) <= strip_mass_g + 1e-6))
    return out


def like_for_like(
    c: np.ndarray,
    c_moved: list[np.ndarray],
    warp: np.ndarray,
    boot: int = 10_000,
    strip_mass_g: float | None = None,
) -> dict:
    """Warp against C on the same grasps, beside C against itself moved: the bias (g, % of C's mean)
    and mean |diff| of Warp and of each moved C run against C's label (:func:`run_stats`), Warp minus
    the mean of the moved C runs (the bias left once C's own spread is taken out), each with a 95%
    bootstrap interval over grasps. ``pairwise_mean_abs_diff_g`` compares re-draws with re-draws: Warp
    with each moved C run, and each pair of moved C runs. With ``strip_mass_g``, each run also gets its
    share within one strip of C's label. Without moved runs, Warp's figures only. Rows with any NaN are
    left out. All arrays are (grasps,), grams."""
    ok = np.isfinite(c) & np.isfinite(warp)
    for m in c_moved:
        ok &= np.isfinite(m)
    c, warp = c[ok], warp[ok]
    moved = [m[ok] for m in c_moved]
    if not len(c):
        return {"n": 0}
    idx = np.random.default_rng(0).integers(0, len(c), size=(boot, len(c)))
    out = {
        "n": int(len(c)),
        "c_mean_g": float(c.mean()),
        "warp": run_stats(warp, c, strip_mass_g, idx),
        "c_moved": [run_stats(m, c, strip_mass_g, idx) for m in moved],
    }
    if not moved:
        return out
    resid = warp - np.mean(moved, axis=0)
    pairwise = {f"warp-c_moved[{k}]": float(np.abs(warp - m).mean()) for k, m in enumerate(moved)}
    pairwise.update(
        {
            f"c_moved[{i}]-c_moved[{j}]": float(np.abs(moved[i] - moved[j]).mean())
            for i in range(len(moved))
            for j in range(i + 1, len(moved))
        }
    )
    return {
        **out,
        "warp_minus_c_moved_g": float(resid.mean()),
        "warp_minus_c_moved_pct": float(100 * resid.mean() / c.mean()) if c.mean() > 0 else None,
        "warp_minus_c_moved_95_g": [float(v) for v in np.percentile(resid[idx].mean(axis=1), [2.5, 97.5])],
        "pairwise_mean_abs_diff_g": pairwise,
    }
