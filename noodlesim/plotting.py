"""Headless matplotlib for every figure noodlesim, learn/ and experiments/ write.

:func:`pyplot` selects the non-interactive Agg backend (no display is needed, and none is opened) and
returns ``matplotlib.pyplot``; :func:`save_figure` writes a figure atomically, so an interrupted run
never leaves half a PNG where a reader (a results page, the README) expects a whole one, and closes it.
matplotlib is imported only when a figure is made.
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from types import ModuleType
from typing import Any, Literal

from noodlesim.io import atomic_write_bytes


def pyplot() -> ModuleType:
    """``matplotlib.pyplot`` on the Agg backend (headless)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(
    fig: Any, path: str | os.PathLike, dpi: float | Literal["figure"] = "figure", **savefig_kwargs: Any
) -> Path:
    """Writes ``fig`` (a matplotlib Figure) to ``path`` atomically, creating its folder, and closes it.

    The format follows the suffix (one matplotlib writes: png, pdf, svg, jpg, ...); a path without one
    gets ``.png``, as ``savefig`` does. ``dpi`` is dots per inch (``"figure"``, matplotlib's default, is
    the figure's own); ``savefig_kwargs`` go to ``Figure.savefig``. Returns the path written. A wrong
    suffix is a ValueError that names it, raised before anything is written; the figure is closed
    either way."""
    path = Path(path)
    if not path.suffix:
        path = path.with_suffix(".png")
    fmt = path.suffix.lower().removeprefix(".")
    try:
        formats = sorted(fig.canvas.get_supported_filetypes())
        if fmt not in formats:
            raise ValueError(f"figure path {path}: the suffix must be one of {', '.join(formats)}")
        buf = io.BytesIO()
        fig.savefig(buf, format=fmt, dpi=dpi, **savefig_kwargs)
        return atomic_write_bytes(path, buf.getvalue())
    finally:
        pyplot().close(fig)
