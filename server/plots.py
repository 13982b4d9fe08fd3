"""Draws a run's plots as PNG with matplotlib's Agg backend: fitness per generation and an ancestry."""

from __future__ import annotations

import io
from collections.abc import Sequence
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

SIZE_IN = (6.4, 4.0)
DPI = 100


def _png(fig: Figure) -> bytes:
    """Renders a figure to PNG bytes."""
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()


def fitness_png(generations: Sequence[dict[str, Any]], title: str = "", unit: str = "") -> bytes:
    """Plots the best and median fitness of each generation.

    Args:
        generations: one dict per generation with `generation`, `best` and `median` (None when the
            generation has no evaluated individual), as GET /runs/{id}/generations serves them.
        title: the plot's title.
        unit: what fitness is measured in (the run's task unit), named on the axis.

    Returns:
        The PNG file's bytes.
    """
    fig = Figure(figsize=SIZE_IN)
    ax = fig.add_subplot()
    for key, style in (("best", "o-"), ("median", "s--")):
        points = [(g["generation"], g[key]) for g in generations if g.get(key) is not None]
        if points:
            xs, ys = zip(*points, strict=True)
            ax.plot(xs, ys, style, label=key, markersize=4)
    ax.set_xlabel("generation")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel(f"fitness ({unit})" if unit else "fitness")
    ax.set_title(title or "fitness per generation")
    ax.grid(alpha=0.3)
    if ax.lines:
        ax.legend()
    else:
        ax.text(0.5, 0.5, "no evaluated individual yet", ha="center", va="center", transform=ax.transAxes)
    fig.tight_layout()
    return _png(fig)


def ancestry_png(lineage: Sequence[dict[str, Any]], title: str = "", unit: str = "") -> bytes:
    """Plots the fitness along an individual's lineage against each ancestor's generation of birth.

    Args:
        lineage: nodes of GET /individuals/{id}/lineage (`id`, `born`, `fitness`, `depth`). Each point
            is labelled with its `id`, the one numbering the API, the dashboard and the title use
            (`local_id`, the run-local number, only when a node has no `id`).
        title: the plot's title.
        unit: what fitness is measured in (the run's task unit), named on the axis.

    Returns:
        The PNG file's bytes.
    """
    fig = Figure(figsize=SIZE_IN)
    ax = fig.add_subplot()
    nodes = sorted(
        (n for n in lineage if n.get("fitness") is not None), key=lambda n: (n["born"], -n["depth"])
    )
    if nodes:
        ax.plot([n["born"] for n in nodes], [n["fitness"] for n in nodes], "o-", markersize=4)
        for n in nodes:
            ax.annotate(
                str(n.get("id", n.get("local_id"))),
                (n["born"], n["fitness"]),
                fontsize=7,
                xytext=(3, 3),
                textcoords="offset points",
            )
    else:
        ax.text(0.5, 0.5, "no evaluated ancestor", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("generation born")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel(f"fitness ({unit})" if unit else "fitness")
    ax.set_title(title or "fitness along the lineage")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _png(fig)
