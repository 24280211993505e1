"""Figure helpers: matplotlib offscreen (Agg), PNG bytes, and the non-blank check (pixel variance)."""

from __future__ import annotations

import base64
import io

import numpy as np

__all__ = ["new_figure", "png_bytes", "png_data_uri", "pixel_variance", "coloured_fraction", "class_colours"]


def new_figure(rows: int = 1, cols: int = 1, size: tuple[float, float] = (8.0, 4.5)):
    """A figure and its axes on the Agg canvas (no display needed)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=90, layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    flat = list(axes.ravel())
    return fig, flat[0] if len(flat) == 1 else flat


def png_bytes(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def png_data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def pixel_variance(png: bytes) -> float:
    """Variance of the grey levels (0-1) of a PNG: 0 for a blank image."""
    import matplotlib.image as mpimg

    img = mpimg.imread(io.BytesIO(png), format="png")
    grey = img[..., :3].mean(axis=-1) if img.ndim == 3 else img
    return float(np.var(grey))


def class_colours(n: int) -> list:
    import matplotlib

    cmap = matplotlib.colormaps["viridis"]
    return [cmap(0.9 * k / max(1, n - 1)) for k in range(n)]


def coloured_fraction(png: bytes, spread: float = 0.1) -> float:
    """Share of the pixels that are coloured (max - min of R, G, B above ``spread``): the data, not the black
    and grey of the axes, so an empty frame of axes gives 0."""
    import matplotlib.image as mpimg

    img = mpimg.imread(io.BytesIO(png), format="png")
    if img.ndim < 3:
        return 0.0
    rgb = img[..., :3]
    return float(np.mean(rgb.max(axis=-1) - rgb.min(axis=-1) > spread))
