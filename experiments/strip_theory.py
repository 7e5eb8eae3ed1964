"""One strip against beam theory: its droop clamped at one edge against the heavy elastica, and how
far its inextensibility constraints let it stretch hanging from one end.

    python experiments/strip_theory.py                    # presets 0.3, 0.2, thin-band; 6 and 12 segments
    python experiments/strip_theory.py --presets 0.3 --segments 6,8,12
    python experiments/strip_theory.py --presets 0.3,0.2 --segments 6 --figure assets/rubber_bands/strip_theory.png

Tiny inline models of one strip (the scene's own MJCF, `noodlesim.scene.strip_mjcf`, and its time
step), the solver converged far below the scenes' tolerance (1e-8, 200 iterations) so that the rod
model, not the solver, is what is measured; any rest curl is left out. Printed per preset, segment
count and edge-constraint time constant (the preset's, scene 0.3's 0.008 s and MuJoCo's default
0.02 s): the tip droop of the free part (the strip less its clamped first segment) after 15 s,
the large-deflection elastica of the same bending length (`heavy_elastica_droop`), their relative
error, and the stretch (summed edge length over the strip's length, less 1) after 10 s hanging from
its first edge. ``tests/test_strips.py`` uses the same functions.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path

import noodlesim  # noqa: F401  (headless GL before mujoco)
from noodlesim.config import SCENE_PRESETS, SceneConfig, StripConfig, scene_preset
from noodlesim.pile import mujoco_warnings
from noodlesim.plotting import pyplot, save_figure
from noodlesim.scene import strip_mjcf, strip_rest_shape

import mujoco
import numpy as np

SCENE_03_EDGE_S = scene_preset("0.3").strip.edge_solref_timeconst_s  # 2 time steps (0.008 s)


def heavy_elastica_shape(length_m: float, bending_length_m: float, steps: int = 2000) -> np.ndarray:
    """(steps + 1, 2) points (x, z) in m, from the clamp along +x, z up, of a horizontal cantilever
    bent by its own weight, large deflection.

    theta(s) is the slope below horizontal at arclength s from the clamp; the moment of the weight
    beyond s gives EI theta'' = -w (L - s) cos(theta), theta(0) = 0, theta'(L) = 0. With
    lb^3 = EI / w this is theta'' = -(L - s) cos(theta) / lb^3, solved by shooting on theta'(0)
    (RK4 for theta, the trapezoid rule for the position).
    """

    def shoot(c0: float) -> tuple[float, np.ndarray]:
        h = length_m / steps
        th, om = 0.0, c0
        xz = np.zeros((steps + 1, 2))

        def f(s, th, om):
            return om, -(length_m - s) * math.cos(th) / bending_length_m**3

        for i in range(steps):
            s = i * h
            k1 = f(s, th, om)
            k2 = f(s + h / 2, th + h / 2 * k1[0], om + h / 2 * k1[1])
            k3 = f(s + h / 2, th + h / 2 * k2[0], om + h / 2 * k2[1])
            k4 = f(s + h, th + h * k3[0], om + h * k3[1])
            th_new = th + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            xz[i + 1, 0] = xz[i, 0] + h * 0.5 * (math.cos(th) + math.cos(th_new))
            xz[i + 1, 1] = xz[i, 1] - h * 0.5 * (math.sin(th) + math.sin(th_new))
            om += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            th = th_new
        return om, xz

    lo, hi = 0.0, 0.5 * length_m**2 / bending_length_m**3  # the small-deflection root bracket's top
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if shoot(mid)[0] > 0:
            hi = mid
        else:
            lo = mid
    return shoot(0.5 * (lo + hi))[1]


def heavy_elastica_droop(length_m: float, bending_length_m: float, steps: int = 2000) -> float:
    """Tip droop (m, positive down) of :func:`heavy_elastica_shape`."""
    return float(-heavy_elastica_shape(length_m, bending_length_m, steps)[-1, 1])


def strip_model(
    strip: StripConfig, curl_radius_m: float | None, pin_first_edge: bool, floor: bool, gravity: bool = True
) -> mujoco.MjModel:
    """A tiny inline model: one strip (the scene's own MJCF and options), optionally clamped at its
    first edge (straight, 0.2 m up, along world +x) or lying above a floor plane."""
    config = dataclasses.replace(SceneConfig(), strip=strip)
    xml = strip_mjcf(strip, config.physics.contact_solref_timeconst_s, (1, 0, 0, 1))
    if pin_first_edge:  # a straight strip 0.2 m up, its first two vertices welded to the world
        xml = xml.replace("<edge ", '<pin id="0 1"/><edge ', 1).replace('pos="0 0 0"', 'pos="0 0 0.2"', 1)
    spec = mujoco.MjSpec.from_string(xml)
    if not pin_first_edge:
        for k, vertex in enumerate(strip_rest_shape(strip, curl_radius_m)):
            spec.body(f"band_{k}").pos = vertex + [0, 0, strip.thickness_m / 2 + 0.0005]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_DISCRETE
    spec.option.solver = mujoco.mjtSolver.mjSOL_CG
    spec.option.timestep = config.physics.timestep_s
    spec.option.tolerance = 1e-8
    spec.option.iterations = 200
    if not gravity:
        spec.option.gravity = [0, 0, 0]
    if floor:
        spec.worldbody.add_geom(
            type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1], friction=[strip.friction, 0.005, 0.0001]
        )
    return spec.compile()


def rest(model: mujoco.MjModel, seconds: float, max_speed: float = 1e-3) -> mujoco.MjData:
    """Steps ``model`` for ``seconds``; raises if MuJoCo warned or a velocity is still above
    ``max_speed`` (m/s or rad/s) at the end."""
    data = mujoco.MjData(model)
    for _ in range(int(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
    if mujoco_warnings(data):
        raise RuntimeError(f"MuJoCo warned: {mujoco_warnings(data)}")
    if not np.abs(data.qvel).max() < max_speed:
        raise RuntimeError(f"not at rest after {seconds} s: |qvel| {np.abs(data.qvel).max():.2e}")
    return data


def clamped_shape(strip: StripConfig) -> np.ndarray:
    """(segments + 1, 2) vertex positions (x, z) in m of ``strip`` (straight) clamped at its first edge
    after 15 s, relative to its second vertex (where the free part starts), x along the strip."""
    strip = dataclasses.replace(strip, curl_radius_m=None)
    xyz = rest(strip_model(strip, None, pin_first_edge=True, floor=False), 15.0).flexvert_xpos
    return np.asarray(xyz[:, [0, 2]] - xyz[1, [0, 2]])


def clamped_droop(strip: StripConfig) -> tuple[float, float]:
    """(droop, elastica) in m: the tip droop of ``strip`` (straight) clamped at its first edge, after
    15 s, and the heavy elastica's of its free part (a strip length less one segment)."""
    free_m = strip.length_m * (strip.segments - 1) / strip.segments
    return float(-clamped_shape(strip)[-1, 1]), heavy_elastica_droop(free_m, strip.bending_length_m)


def hanging_stretch(strip: StripConfig) -> float:
    """Summed edge length over the strip's length, less 1, after 10 s hanging from its first edge
    (gravity along the strip)."""
    strip = dataclasses.replace(strip, curl_radius_m=None)
    model = strip_model(strip, None, pin_first_edge=True, floor=False)
    model.opt.gravity[:] = [9.81, 0.0, 0.0]  # the pinned strip lies along +x: it hangs "down" x
    x = rest(model, 10.0).flexvert_xpos
    return float(np.linalg.norm(np.diff(x, axis=0), axis=1).sum() / strip.length_m - 1.0)


def figure(path: Path, presets: list[str]) -> Path:
    """The clamped strips of ``presets`` (each at its own segments and edges) over their heavy elastica."""
    plt = pyplot()

    fig, ax = plt.subplots(figsize=(5.2, 4.6))
    for k, name in enumerate(presets):
        strip = scene_preset(name).strip
        free_m = strip.length_m * (strip.segments - 1) / strip.segments
        xz, ref = 1e3 * clamped_shape(strip), 1e3 * heavy_elastica_shape(free_m, strip.bending_length_m)
        colour = f"C{k}"
        ax.plot(ref[:, 0], ref[:, 1], "--", color=colour, lw=1, label=f"{name}: heavy elastica")
        ax.plot(xz[1:, 0], xz[1:, 1], "o-", color=colour, ms=4, label=f"{name}: {strip.segments}-segment rod")
    ax.set_xlabel("along the strip from the clamp (mm)")
    ax.set_ylabel("height (mm)")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title("One strip clamped at one edge, under its own weight", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    return path


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring): prints the table (and, with ``--figure``, draws it); returns 0."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--presets", default="0.3,0.2,thin-band", help="comma-separated scene presets")
    ap.add_argument("--segments", default="6,12", help="comma-separated segment counts")
    ap.add_argument("--figure", type=Path, default=None, help="PNG: each preset's clamped strip over its elastica")
    a = ap.parse_args(argv)
    presets = a.presets.split(",")
    for name in presets:
        if name not in SCENE_PRESETS:
            ap.error(f"--presets: {name!r} is not one of {', '.join(sorted(SCENE_PRESETS))}")
    try:
        segments = [int(s) for s in a.segments.split(",")]
    except ValueError:
        ap.error(f"--segments: whole numbers separated by commas, got {a.segments!r}")
    if any(not 2 <= s <= 40 for s in segments):
        ap.error(f"--segments: each in 2-40, got {a.segments!r}")
    print("| preset | segments | edge time constant | droop mm | elastica mm | error | hanging stretch |")
    print("|---|---|---|---|---|---|---|")
    for name in presets:
        base = scene_preset(name).strip
        for n in segments:
            for tc in dict.fromkeys([base.edge_solref_timeconst_s, SCENE_03_EDGE_S, None]):
                strip = dataclasses.replace(base, segments=n, edge_solref_timeconst_s=tc)
                droop, elastica = clamped_droop(strip)
                stretch = hanging_stretch(strip)
                print(
                    f"| {name} | {n} | {'0.02 s (default)' if tc is None else f'{tc:g} s'} | {1e3 * droop:.1f} | "
                    f"{1e3 * elastica:.1f} | {100 * (droop / elastica - 1):+.0f}% | {100 * stretch:.2f}% |",
                    flush=True,
                )
    if a.figure is not None:
        print(f"figure -> {figure(a.figure, presets)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
