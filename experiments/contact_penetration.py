"""The deepest contact penetration during a grasp, per phase: is the strip resolved by the contacts?

    python experiments/contact_penetration.py --scene thin-band --strips 200
    python experiments/contact_penetration.py --scene drape-curl --strips 80

Builds one pile (seed 3) of the preset with ``--strips`` strips, runs two wide grasps (70 mm / 35 mm
at the bin centre, 80 mm / 45 mm at (10, -10) mm) and prints, per episode phase, the most negative
``mjData.contact.dist`` over all contacts (mm), next to the strip thickness. A penetration of several
thicknesses means strips can pass through each other or the fingers when squeezed.
"""

from __future__ import annotations

import argparse
import dataclasses

import noodlesim  # noqa: F401  (headless GL before mujoco)
from noodlesim import snapshot
from noodlesim.action import Action
from noodlesim.config import SCENE_PRESETS, PileConfig, scene_preset
from noodlesim.episode import Episode
from noodlesim.pile import make_pile


def main() -> None:
    """CLI entry point (see the module docstring): prints each grasp's deepest contact per phase."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", choices=sorted(SCENE_PRESETS), default="0.3")
    ap.add_argument("--strips", type=int, default=None, help="default: the preset's")
    args = ap.parse_args()
    config = scene_preset(args.scene)
    if args.strips is not None:
        config = dataclasses.replace(config, strips=args.strips)
    pile = make_pile(config, PileConfig(seed=3), progress=False)
    deepest: dict[str, float] = {}

    def recorder(phase, scene, data):
        if data.ncon:
            deepest[phase] = min(deepest.get(phase, 0.0), float(data.contact.dist[: data.ncon].min()))

    with Episode(snapshot.capture(pile.scene, pile.data, pile.pile_config)) as ep:
        for action in (Action(0.0, 0.0, 70.0, 0.035), Action(0.01, -0.01, 80.0, 0.045)):
            deepest.clear()
            r = ep.run(action, keep_images=False, recorder=recorder)
            phases = ", ".join(f"{k} {1e3 * v:.2f}" for k, v in deepest.items())
            print(
                f"{args.scene} ({config.strips} strips, {1e3 * config.strip.thickness_m:.1f} mm thick) "
                f"{action.width_mm:.0f} mm / {1e3 * action.depth_m:.0f} mm: lifted {r.lifted_mass_g:.1f} g "
                f"({r.n_clear} strips); deepest contact per phase (mm): {phases}"
            )


if __name__ == "__main__":
    main()
