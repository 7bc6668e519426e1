"""``farmroute roads``: the OpenStreetMap roads around a farm written as farmroute road features."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from farmroute.errors import InputError
from farmroute.io.osm import (
    OsmRoad,
    farm_area,
    fetch_overpass,
    is_osm_file,
    read_osm_file,
    roads_collection,
    select_roads,
)

OVERPASS = "overpass"


def write_roads(
    field: str | Path,
    out: str | Path,
    source: str = OVERPASS,
    margin_m: float = 1500.0,
    keep_private: bool = False,
    force: bool = False,
    source_crs: str | None = None,
) -> tuple[list[OsmRoad], dict]:
    """Read the farm's plots, take the drivable OSM ways within ``margin_m`` of them from
    ``source`` (``overpass`` or an OSM file) and write them to ``out`` (GeoJSON, atomically).
    Returns the roads and the number of ways left out by reason."""
    from farmroute.io.fields import read_field_file

    out = Path(out)
    _check_out(out, force, (field, source))
    if margin_m < 0:
        raise InputError(f"{margin_m:g} m is negative", param="margin_m", fix="give a margin ≥ 0 in metres")
    plots = read_field_file(field, source_crs).plots
    area = farm_area([p.polygon for p in plots], margin_m)
    if source == OVERPASS:
        records, label = fetch_overpass(area), "Overpass API"
    else:
        if not is_osm_file(source):
            raise InputError(
                f"{Path(source).name} is not an OSM file",
                param="roads_from",
                fix="give 'overpass' or an OSM XML (.osm) or PBF (.osm.pbf) file",
            )
        records, label = read_osm_file(source, area), f"OSM file {Path(source).name}"
    roads, dropped = select_roads(records, area, keep_private)
    if not roads:
        raise InputError(
            f"no road a tractor may use within {margin_m:,.0f} m of the plots in {label}",
            path=field,
            fix="check that the OSM data covers the farm, or widen {opt:margin_m}",
        )
    doc = roads_collection(roads, f"{label}, ways within {margin_m:,.0f} m of the plots of {Path(field).name}")
    _write_atomic(out, json.dumps(doc, ensure_ascii=False) + "\n")
    return roads, dropped


def _check_out(out: Path, force: bool, inputs: tuple) -> None:
    if out.is_dir():
        raise InputError("is a folder", path=out, fix="give {opt:out} a file name, e.g. roads.geojson")
    for f in inputs:
        if f is not None and Path(f).exists() and out.exists() and out.resolve() == Path(f).resolve():
            raise InputError("is an input file", path=out, fix="give {opt:out} a new file name")
    if out.exists() and not force:
        raise InputError("already exists", path=out, fix="choose another {opt:out} or add {opt:force} to replace it")


def _write_atomic(out: Path, text: str) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
