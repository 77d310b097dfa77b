"""One plotting style and one way to write figures and tables into ``figures/``."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt

from iiir.config import figures_dir
from iiir.io import atomic_path, atomic_write

STYLE = {
    "figure.figsize": (6.4, 4.0),
    "figure.dpi": 110,
    "savefig.dpi": 150,
    "savefig.bbox": "tight",
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "font.size": 10,
    "legend.frameon": False,
}

#: Colours of the paper's method, the improved method and the truth in every figure.
COLORS = {"paper": "tab:blue", "improved": "tab:orange", "truth": "tab:green", "bound": "0.3"}


def setup_style() -> None:
    """Apply the shared plotting style (the first call of every notebook)."""
    matplotlib.rcParams.update(STYLE)


def savefig(fig: plt.Figure, name: str) -> Path:
    """Write ``fig`` as ``figures/<name>.png`` (atomically) and return the path."""
    path = figures_dir() / f"{name}.png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A GitHub-flavoured Markdown table; floats printed with 4 decimals."""

    def cell(v: object) -> str:
        if v is None:
            return "-"
        if isinstance(v, float):
            return f"{v:.4f}"
        return str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def save_table(name: str, header: Sequence[str], rows: Sequence[Sequence[object]]) -> Path:
    """Write a table as ``figures/<name>.md`` and return the path."""
    return atomic_write(figures_dir() / f"{name}.md", markdown_table(header, rows))


def plot_mesh(ax, vertices, triangles, color="0.75", alpha=0.6, edgecolor="0.4") -> None:
    """Draw a triangle mesh on a 3D axis (equal aspect)."""
    import numpy as np
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    V = np.asarray(vertices)
    poly = Poly3DCollection(V[np.asarray(triangles)], facecolor=color, alpha=alpha)
    poly.set_edgecolor(edgecolor)
    poly.set_linewidth(0.2)
    ax.add_collection3d(poly)
    set_equal_3d(ax, V)


def set_equal_3d(ax, points) -> None:
    """Equal scaling on a 3D axis around the given points."""
    import numpy as np

    P = np.asarray(points)
    centre = (P.max(axis=0) + P.min(axis=0)) / 2
    half = (P.max(axis=0) - P.min(axis=0)).max() / 2
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
