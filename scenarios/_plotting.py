"""Shared figure and report helpers of the scenario scripts (matplotlib Agg, PNG; Markdown tables).

API (stable; other scenarios import it read-only):

``METHOD_COLORS``                 colour per estimator: raw C0, okf C1, swakf C2, best C3 (the demo's order)
``method_color(method)``          that colour (C7 grey for anything else)
``new_figure(nrows, ncols, figsize, **kw)``  ``(fig, axes)`` from ``plt.subplots`` on the Agg backend
``save(fig, path, dpi=120, tight=True)``  write the PNG (parents created; tight_layout unless
                                  ``tight=False``), close the figure, return the Path
``requirement_line(ax, value, label, axis="y")``  dashed black line at the heading requirement (or any limit)
``paper_points(ax, x, y, label)`` the paper's numbers as red stars (scalars or sequences)
``fmt(value, digits=2)``          number for a report cell: ``"—"`` for None/NaN, ``"∞"`` for inf
``markdown_table(header, rows)``  a Markdown table from a header list and rows of cells (str or numbers;
                                  ``|`` inside a cell is escaped)
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["METHOD_COLORS", "method_color", "new_figure", "save", "requirement_line", "paper_points", "fmt",
           "markdown_table"]

METHOD_COLORS = {"raw": "C0", "okf": "C1", "swakf": "C2", "best": "C3"}


def method_color(method: str) -> str:
    """Colour of an estimator (``raw``/``okf``/``swakf``/``best``; prefixes such as ``okf_...`` too)."""
    for name, color in METHOD_COLORS.items():
        if method == name or str(method).startswith(name + "_"):
            return color
    return "C7"


def new_figure(nrows: int = 1, ncols: int = 1, figsize=(8.5, 5.5), **kwargs):
    """``plt.subplots`` on the Agg backend; returns ``(fig, axes)``."""
    return plt.subplots(nrows, ncols, figsize=figsize, **kwargs)


def save(fig, path, dpi: int = 120, tight: bool = True) -> Path:
    """Write ``fig`` as PNG to ``path`` (``tight``: apply tight_layout first), close it, return the Path."""
    from fogcompass.atomic import atomic_path

    path = Path(path)
    try:
        if tight:
            fig.tight_layout()
        with atomic_path(path, suffix=path.suffix) as tmp:
            fig.savefig(tmp, dpi=dpi)
    finally:
        plt.close(fig)
    return path


def requirement_line(ax, value: float, label: str | None = None, axis: str = "y", **kwargs):
    """Dashed line at ``value`` (horizontal for ``axis="y"``, vertical for ``"x"``)."""
    style = dict(color="k", ls="--", lw=1.1)
    style.update(kwargs)
    line = ax.axhline if axis == "y" else ax.axvline
    return line(value, label=label, **style)


def paper_points(ax, x, y, label: str = "paper", **kwargs):
    """The paper's numbers as red stars at ``(x, y)``."""
    style = dict(marker="*", color="red", ms=13, ls="none", markeredgecolor="k", markeredgewidth=0.6, zorder=5)
    style.update(kwargs)
    return ax.plot(np.atleast_1d(x), np.atleast_1d(y), label=label, **style)


def fmt(value, digits: int = 2) -> str:
    """A report cell: ``"—"`` for None/NaN, ``"∞"`` for inf, else fixed-point with ``digits``."""
    if value is None:
        return "—"
    if isinstance(value, str):
        return value
    v = float(value)
    if math.isnan(v):
        return "—"
    if math.isinf(v):
        return "∞" if v > 0 else "-∞"
    return f"{v:.{digits}f}"


def markdown_table(header, rows) -> str:
    """Markdown table; cells that are not strings are formatted with :func:`fmt`."""
    def esc(text):
        return str(text).replace("\\|", "|").replace("|", "\\|")

    head = [esc(h) for h in header]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for row in rows:
        cells = [esc(c if isinstance(c, str) else fmt(c)) for c in row]
        if len(cells) != len(head):
            raise ValueError(f"row has {len(cells)} cells, the header {len(head)}: {row!r}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
