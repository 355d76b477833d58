"""Figures as PNG bytes: matplotlib's Agg backend at fixed pixel sizes (no tight bounding box),
so the size of every written figure is known; no ``Software`` metadata, so the bytes repeat."""

from __future__ import annotations

import io

DPI = 100


def figure(size_px: tuple[int, int]):
    """An empty matplotlib ``Figure`` of ``size_px`` (width, height) pixels at ``DPI``."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    return Figure(figsize=(size_px[0] / DPI, size_px[1] / DPI), dpi=DPI)


def png_bytes(fig) -> bytes:
    """The PNG bytes of ``fig`` at ``DPI``."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    return buf.getvalue()
