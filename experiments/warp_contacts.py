"""Steps stored grasps of the Warp fixture in C MuJoCo and in MuJoCo Warp (one world each, Warp's CPU
device by default) and prints, at the end of every phase and every ``--every`` steps, what each
simulator has in contact and how it solves it: the active contacts by pair class (strip-strip,
strip-finger, strip-bin), the constraint rows, the solver's iterations, the z-stage force and the
strips clear of the pile (the body-mass label's count).

    python experiments/warp_contacts.py --fixture tests/fixtures/warp-c-labels --samples 40,39 --json OUT.json

This is the evidence for issue 18's heavy-grasp bias: which contacts Warp makes fewer (or more) of,
and in which phase the two simulators' held strips part. Warp options can be overridden for both
simulators with ``--iterations``, ``--timestep-s`` and ``--tolerance`` (the episode's own otherwise).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import noodlesim  # noqa: F401
from noodlesim.episode import Episode, EpisodeConfig
from noodlesim.episode.labels import classify_strips
from noodlesim.scene import GRIPPER_PREFIX
from noodlesim.warp_check import load_fixture

import mujoco
import numpy as np

CLASSES = ("strip_strip", "strip_finger", "strip_bin", "other")


def geom_classes(m: mujoco.MjModel) -> np.ndarray:
    """Per geom: 1 for a gripper geom (a geom of a gripper body), 2 for anything else (the bin), as used
    by :func:`pair_counts`."""
    return np.array([1 if _in_gripper(m, g) else 2 for g in range(m.ngeom)])


def _in_gripper(m: mujoco.MjModel, g: int) -> bool:
    return m.body(int(m.geom_bodyid[g])).name.startswith(GRIPPER_PREFIX)


def pair_counts(geom: np.ndarray, flex: np.ndarray, gclass: np.ndarray) -> dict[str, int]:
    """Contacts by pair class from (n, 2) geom ids (-1: a flex side) and (n, 2) flex ids (-1: a geom side)."""
    nflex = (flex >= 0).sum(axis=1)
    counts = dict.fromkeys(CLASSES, 0)
    counts["strip_strip"] = int((nflex == 2).sum())
    one = nflex == 1
    g = np.where(geom[:, 0] >= 0, geom[:, 0], geom[:, 1])
    gc = np.where(g >= 0, gclass[np.clip(g, 0, None)], 0)
    counts["strip_finger"] = int((one & (gc == 1)).sum())
    counts["strip_bin"] = int((one & (gc == 2)).sum())
    counts["other"] = int((nflex == 0).sum())
    return counts


def probe_steps(plan, every: int) -> set[int]:
    """0-based step indices to record: every ``every`` steps and the last step of each phase."""
    ends, k = set(), 0
    for _, n in plan.phases:
        k += n
        ends.add(k - 1)
    return ends | set(range(every - 1, k, every))


def phase_of(plan, k: int) -> str:
    """The phase of the plan's 0-based step ``k`` (the last phase for a step past the end)."""
    start = 0
    for name, n in plan.phases:
        if k < start + n:
            return name
        start += n
    return plan.phases[-1][0]


def run_c(ep: Episode, action, steps: set[int], gclass: np.ndarray) -> tuple[list[dict], dict]:
    """Runs ``action`` in C MuJoCo; (a row per step of ``steps``: the contacts with constraint rows by pair
    class, ``nefc``, the solver's iterations, the z-stage force in N and the clear strips; the labels and wall s)."""
    scene = ep.scene
    iz = scene.model.actuator(GRIPPER_PREFIX + "stage_z").id
    rows: list[dict] = []
    counter = {"k": 0}

    def recorder(phase, sc, d):
        k = counter["k"]
        counter["k"] += 1
        if k not in steps:
            return
        nc = d.ncon
        c = d.contact
        active = c.efc_address[:nc] >= 0
        counts = pair_counts(c.geom[:nc][active], c.flex[:nc][active], gclass)
        clear, _ = classify_strips(sc.vertex_positions(d), ep.pile_top_z_m, ep.config.clear_margin_m)
        rows.append(
            {
                "k": k,
                "phase": phase,
                **counts,
                "nefc": int(d.nefc),
                "niter": int(d.solver_niter[0]),
                "z_force_n": float(d.actuator_force[iz]),
                "n_clear": int(clear.sum()),
            }
        )

    t = time.perf_counter()
    r = ep.run(action, keep_images=False, recorder=recorder)
    return rows, {"lifted_mass_g": r.lifted_mass_g, "load_mass_g": r.load_mass_g, "wall_s": time.perf_counter() - t}


def run_warp(batch, action, steps: set[int], gclass: np.ndarray) -> tuple[list[dict], dict]:
    """The same as :func:`run_c` in MuJoCo Warp (``batch``, a ``WarpEpisodes``; one world), with Warp's
    warnings in the result."""
    ep = batch.episode
    scene = ep.scene
    iz = scene.model.actuator(GRIPPER_PREFIX + "stage_z").id
    plan = ep.plan(action, keep_images=False)
    vb = scene.strip_vertex_body_ids
    rows: list[dict] = []

    def probe(k, dw):
        if k not in steps:
            return
        n = int(dw.nacon.numpy()[0])
        world = dw.contact.worldid.numpy()[:n]
        ctype = dw.contact.type.numpy()[:n]
        efc = dw.contact.efc_address.numpy()[:n, 0]
        keep = (world == 0) & ((ctype & 1) != 0) & (efc >= 0)
        counts = pair_counts(dw.contact.geom.numpy()[:n][keep], dw.contact.flex.numpy()[:n][keep], gclass)
        pos = dw.xpos.numpy()[0][vb]
        clear, _ = classify_strips(pos, ep.pile_top_z_m, ep.config.clear_margin_m)
        rows.append(
            {
                "k": k,
                "phase": phase_of(plan, k),
                **counts,
                "nefc": int(dw.nefc.numpy()[0]),
                "niter": int(dw.solver_niter.numpy()[0]),
                "z_force_n": float(dw.actuator_force.numpy()[0, iz]),
                "n_clear": int(clear.sum()),
            }
        )

    t = time.perf_counter()
    (r,) = batch.run([action], probe=probe)
    return rows, {
        "lifted_mass_g": r.lifted_mass_g,
        "load_mass_g": r.load_mass_g,
        "wall_s": time.perf_counter() - t,
        "warnings": {k: v for k, v in r.warnings.items()},
    }


def print_side_by_side(sample: int, c_rows: list[dict], w_rows: list[dict], c_res: dict, w_res: dict) -> None:
    """Prints one sample's C and Warp rows as one markdown table, a line per recorded step (``C / Warp``)."""
    print(f"\n## sample {sample}: C lifted {c_res['lifted_mass_g']:.2f} g, Warp {w_res['lifted_mass_g']:.2f} g")
    cols = ("strip_strip", "strip_finger", "strip_bin", "nefc", "niter", "z_force_n", "n_clear")
    print("| step | phase | " + " | ".join(f"{c} C / Warp" for c in cols) + " |")
    print("|---|---|" + "---|" * len(cols))
    for a, b in zip(c_rows, w_rows, strict=True):
        cells = []
        for c in cols:
            if c == "z_force_n":
                cells.append(f"{a[c]:.2f} / {b[c]:.2f}")
            else:
                cells.append(f"{a[c]} / {b[c]}")
        print(f"| {a['k']} | {a['phase']} | " + " | ".join(cells) + " |")


def main(argv=None) -> None:
    """CLI entry point (see the module docstring); ``--static`` prints only the piles' contacts at rest."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fixture", type=Path, default=Path("tests/fixtures/warp-c-labels"))
    ap.add_argument("--samples", required=True, help="sample indices of the fixture, comma-separated")
    ap.add_argument("--every", type=int, default=25, help="record every N steps (and each phase's last)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--iterations", type=int, default=None, help="solver iterations (both simulators)")
    ap.add_argument("--tolerance", type=float, default=None, help="episode solver tolerance (both)")
    ap.add_argument("--timestep-s", type=float, default=None, help="episode time step (both)")
    ap.add_argument(
        "--flex-dedup-m",
        type=float,
        default=0.0,
        help="MuJoCo Warp's flex-contact merge distance (m): 0 as C (WarpEpisodes' default), 0.001 Warp's own (4.0.0, 4.1.0)",
    )
    ap.add_argument(
        "--static",
        action="store_true",
        help="only the contacts of each sample's pile at rest, C vs Warp, pair by pair (the minimal reproduction)",
    )
    ap.add_argument("--no-c", action="store_true", help="Warp only (C rows from a previous --json are not read)")
    ap.add_argument("--json", type=Path, default=None, help="write every row here")
    args = ap.parse_args(argv)

    from noodlesim.warp_episodes import WarpEpisodes

    fx = load_fixture(args.fixture)
    wanted = [int(s) for s in args.samples.split(",") if s.strip()]
    by_index = {g.sample_index: g for g in fx.grasps}
    missing = [s for s in wanted if s not in by_index]
    if missing:
        raise SystemExit(f"--samples: {missing} are not (unflagged) grasps of {args.fixture}")
    cfg = EpisodeConfig()
    if args.tolerance is not None:
        cfg = replace(cfg, solver_tolerance=args.tolerance)
    if args.timestep_s is not None:
        cfg = replace(cfg, timestep_s=args.timestep_s)
    out: dict = {"args": {k: str(v) for k, v in vars(args).items()}, "samples": {}}
    if args.static:
        from noodlesim.warp_check import rest_contacts

        print(
            "| pile | merge distance | C contacts | Warp contacts | strip-strip C / Warp | element pairs only in C | C has more | Warp not among C's |"
        )
        print("|---|---|---|---|---|---|---|---|")
        for p in sorted({by_index[s].pile_index for s in wanted}):
            r = rest_contacts(fx.piles[p], args.device, args.flex_dedup_m, cfg)
            out["samples"][f"pile-{p}"] = r
            print(
                f"| {p} | {1e3 * r['flex_dedup_m']:g} mm | {r['c']} | {r['warp']} | "
                f"{r['c_strip_strip']} / {r['warp_strip_strip']} | {r['elem_pairs_only_c']} | "
                f"{r['elem_pairs_c_more']} | {r['max_pos_mismatch_m']:.1e} m |"
            )
        if args.json:
            args.json.write_text(json.dumps(out, indent=1))
        return
    for s in wanted:
        g = by_index[s]
        snap = fx.piles[g.pile_index]
        with Episode(snap, cfg) as ep:
            if args.iterations is not None:
                ep.scene.model.opt.iterations = args.iterations
            gclass = geom_classes(ep.scene.model)
            plan = ep.plan(g.action, keep_images=False)
            steps = probe_steps(plan, args.every)
            c_rows, c_res = ([], {"lifted_mass_g": float("nan")}) if args.no_c else run_c(ep, g.action, steps, gclass)
        with WarpEpisodes(snap, cfg, device=args.device, flex_dedup_m=args.flex_dedup_m) as batch:
            if args.iterations is not None:
                batch.model.opt.iterations = args.iterations
            w_rows, w_res = run_warp(batch, g.action, steps, gclass)
        c_res["stored_lifted_mass_g"] = g.lifted_mass_g
        out["samples"][s] = {"c": c_rows, "warp": w_rows, "c_result": c_res, "warp_result": w_res}
        if c_rows:
            print_side_by_side(s, c_rows, w_rows, c_res, w_res)
        else:
            print(f"\n## sample {s}: Warp lifted {w_res['lifted_mass_g']:.2f} g (stored C {g.lifted_mass_g:.2f} g)")
            for b in w_rows:
                print(b)
        if args.json:
            args.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
