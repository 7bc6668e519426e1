"""Vehicle colours shared by every map (matplotlib's tab10, so map.png, map.html and routes.kml agree)."""

from __future__ import annotations

TAB10_HEX = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
)


def vehicle_hex(k: int) -> str:
    """``#rrggbb`` of vehicle ``k``."""
    return TAB10_HEX[k % len(TAB10_HEX)]


def vehicle_rgb(k: int) -> tuple[float, float, float]:
    """Vehicle ``k``'s colour as matplotlib's (r, g, b) floats (equal to ``tab10``'s own)."""
    h = vehicle_hex(k)
    return tuple(int(h[i : i + 2], 16) / 255 for i in (1, 3, 5))


# Roads by OpenStreetMap class (colour, line width in points), like a topographic map: the
# larger the road, the wider and warmer; "" is a farm road from the field file without a class.
ROAD_STYLE = {
    "primary": ("#c0392b", 3.4),
    "secondary": ("#d35400", 3.0),
    "tertiary": ("#b7950b", 2.7),
    "unclassified": ("#6e6e6e", 2.4),
    "residential": ("#8e8e8e", 2.2),
    "service": ("#7a7a7a", 1.8),
    "track": ("#8a6d3b", 1.8),
    "": ("#555555", 2.2),
}

# Field gates: a square on the plot's boundary, the same on every map.
GATE_STYLE = {"marker": "s", "s": 46, "facecolor": "#f1c40f", "edgecolor": "black", "linewidths": 0.8, "zorder": 11}


def gate_handle():
    """The legend entry of the gates."""
    from matplotlib.lines import Line2D

    return Line2D(
        [], [], marker="s", ls="", markerfacecolor="#f1c40f", markeredgecolor="black", markersize=7, label="field gate"
    )
