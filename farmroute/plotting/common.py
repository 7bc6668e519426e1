"""Pieces shared by the maps: scale bar, north arrow, frame."""

from __future__ import annotations

import matplotlib
import numpy as np
from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar


def save_tight(fig, path) -> None:
    """``fig.savefig(path, bbox_inches="tight")`` in one drawing instead of two: the tight box is
    measured from the artists' extents, then the figure is drawn once into it (the same pixels;
    888 lines' map.png 0.84 s, was 1.05 s)."""
    box = fig.get_tightbbox(fig.canvas.get_renderer()).padded(matplotlib.rcParams["savefig.pad_inches"])
    fig.savefig(path, bbox_inches=box)


def nice_length(span_m: float) -> float:
    """A round length near a fifth of ``span_m`` (1, 2 or 5 × 10^k metres)."""
    target = max(span_m / 5.0, 1.0)
    exp = 10 ** np.floor(np.log10(target))
    for f in (5, 2, 1):
        if f * exp <= target:
            return float(f * exp)
    return float(exp)


def map_frame(ax) -> None:
    """Equal aspect, no UTM tick labels, a scale bar and a north arrow (grid north ≈ true north)."""
    ax.set_aspect("equal")
    ax.autoscale_view()
    x0, x1 = ax.get_xlim()
    length = nice_length(x1 - x0)
    label = f"{length / 1000:g} km" if length >= 1000 else f"{length:g} m"
    ax.add_artist(
        AnchoredSizeBar(
            ax.transData,
            length,
            label,
            "lower left",
            pad=0.6,
            frameon=True,
            size_vertical=(ax.get_ylim()[1] - ax.get_ylim()[0]) / 250,
        )
    )
    ax.annotate(
        "N",
        xy=(0.97, 0.97),
        xytext=(0.97, 0.89),
        xycoords="axes fraction",
        ha="center",
        va="center",
        fontsize=11,
        fontweight="bold",
        arrowprops=dict(arrowstyle="-|>", color="black", lw=1.2),
    )
    ax.set_xticks([])
    ax.set_yticks([])
