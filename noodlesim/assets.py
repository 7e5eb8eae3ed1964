"""Paths of the MJCF assets shipped with noodlesim (the repository's ``assets/`` folder)."""

from __future__ import annotations

import os
from pathlib import Path

ASSETS_DIR = Path(os.environ.get("NOODLESIM_ASSETS", Path(__file__).resolve().parent.parent / "assets"))
GRIPPER_XML = ASSETS_DIR / "gripper6" / "gripper6.xml"
RUBBER_BAND_XML = ASSETS_DIR / "rubber_bands" / "rubber_band.xml"
BIN_XML = ASSETS_DIR / "bin" / "bin.xml"


def require(path: Path) -> Path:
    """Returns ``path`` or raises FileNotFoundError saying where assets are looked for."""
    if not path.is_file():
        raise FileNotFoundError(
            f"asset {path} not found; set NOODLESIM_ASSETS to the folder holding gripper6/, rubber_bands/ and bin/"
        )
    return path
