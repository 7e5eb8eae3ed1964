"""The grasp action of the paper and the checks that keep it physically possible.

An action is (x_m, y_m, width_mm, depth_m): the grasp centre in the world frame (m), the gripper's
opening width (mm, the diameter through the six inner finger faces) and the insertion depth (m) of the
fingertips below the local pile surface under the gripper (measured from the depth image, see
:func:`noodlesim.episode.local_surface_z`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from noodlesim.config import BinConfig, ConfigError, check_range

# Radial thickness of a finger pad (m), assets/gripper6/gripper6.xml.
FINGER_THICKNESS_M = 0.006


class ActionError(ValueError):
    """An action is outside its allowed range; the message names the field and the range."""


@dataclass(frozen=True)
class ActionSpace:
    """Allowed ranges. Paper: width 30-80 mm. The paper's depth range is garbled (read as 2.5-20 mm, see
    noodlesim.policy); our default pile is ~68 mm deep (90th-percentile surface), so depth runs 2.5-55 mm
    here. With 45 mm (noodlesim 0.1) random grasps lifted at most 63 g in 550 samples and 1 in 550
    landed in 60-80 g; the same wide grasps 60 mm deep lifted 66-127 g, so 55 mm keeps the paper's
    80 g target well inside the reachable range (see README, Grasp episodes)."""

    width_min_mm: float = 30.0
    width_max_mm: float = 80.0
    depth_min_m: float = 0.0025
    depth_max_m: float = 0.055
    # The finger circle must stay this far inside the bin walls (m).
    wall_margin_m: float = 0.002

    def __post_init__(self) -> None:
        check_range("action_space.width_min_mm", self.width_min_mm, 8.0, 92.0)
        check_range("action_space.width_max_mm", self.width_max_mm, self.width_min_mm, 92.0)
        check_range("action_space.depth_min_m", self.depth_min_m, 0.0, 0.1)
        check_range("action_space.depth_max_m", self.depth_max_m, self.depth_min_m, 0.1)
        check_range("action_space.wall_margin_m", self.wall_margin_m, 0.0, 0.05)

    def xy_limits_m(self, bin_: BinConfig, width_mm: float) -> tuple[float, float]:
        """Largest |x| and |y| of a grasp centre at this width that keeps the fingers inside the walls."""
        reach = width_mm / 2000.0 + FINGER_THICKNESS_M + self.wall_margin_m
        return bin_.inner_length_m / 2 - reach, bin_.inner_width_m / 2 - reach

    def to_dict(self) -> dict:
        """The ranges as a flat dict of the field names above."""
        return asdict(self)


@dataclass(frozen=True)
class Action:
    """One grasp: centre (``x_m``, ``y_m``) in metres in the world frame (bin centred on the origin),
    opening ``width_mm`` in mm and insertion ``depth_m`` in metres below the local pile surface. Not
    checked on construction; :meth:`validate` checks it against an :class:`ActionSpace` and bin."""

    x_m: float
    y_m: float
    width_mm: float
    depth_m: float

    def validate(self, space: ActionSpace, bin_: BinConfig) -> Action:
        """Returns self, or raises ActionError naming the offending field and its allowed range."""
        for name in ("x_m", "y_m", "width_mm", "depth_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ActionError(f"{name}: must be a finite number, got {v!r}")
        try:
            check_range("width_mm", self.width_mm, space.width_min_mm, space.width_max_mm)
            check_range("depth_m", self.depth_m, space.depth_min_m, space.depth_max_m)
        except ConfigError as e:
            raise ActionError(str(e)) from None
        hx, hy = space.xy_limits_m(bin_, self.width_mm)
        for name, value, limit in (("x_m", self.x_m, hx), ("y_m", self.y_m, hy)):
            if abs(value) > limit:
                raise ActionError(
                    f"{name}: must be a number in [{-limit:.4f}, {limit:.4f}], got {value!r} "
                    f"(fingers inside the bin walls at width {self.width_mm} mm)"
                )
        return self

    def to_dict(self) -> dict:
        """``{"x_m", "y_m", "width_mm", "depth_m"}``; ``Action(**d)`` rebuilds it."""
        return asdict(self)
