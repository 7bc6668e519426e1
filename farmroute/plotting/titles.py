"""How maps and charts name their inputs (no matplotlib here: the plan folder's writer uses it
while the maps are drawn in another process)."""

from __future__ import annotations


def file_label(path) -> str:
    """How a map's title names an input file: its folder and name (``dk_farm/fields.geojson``),
    or the name alone for a file in the current folder."""
    from pathlib import Path

    p = Path(path)
    return f"{p.parent.name}/{p.name}" if p.parent.name else p.name
