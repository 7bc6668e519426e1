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
