"""Field files: plots (polygons with holes), farm roads and the depot, in WGS84 lon/lat.

GeoJSON is read directly (so that every message can name the feature); KML/KMZ, zipped
shapefiles and GeoPackages go through geopandas/pyogrio, ISOXML TaskData (``TASKDATA.XML``, its
folder or zip) through the ``isoxml`` package, and then all through the same validation.
"""

from __future__ import annotations

import json
import logging
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from pyproj import CRS, Transformer
from shapely.geometry import LineString, MultiLineString, MultiPolygon, Point, Polygon, shape

from farmroute.errors import InputError

log = logging.getLogger("farmroute")

OGR_SUFFIXES = {".kml", ".kmz", ".zip", ".gpkg", ".shp", ".fgb"}
ID_KEYS = ("field_id", "id", "name", "Name")


@dataclass(frozen=True)
class PlotInput:
    """One plot as read: polygon in lon/lat (may be MultiPolygon), and its overrides."""

    id: str
    polygon: Polygon | MultiPolygon
    feature: str  # how to name the feature in messages, e.g. "feature 3 (F07)"
    swath_angle_deg: float | None = None
    headland_width_m: float | None = None


@dataclass(frozen=True)
class Road:
    """One road as read, in lon/lat (or, in the field model, in metres): its line and, where the
    file gives them, its class (an OpenStreetMap ``highway`` value) and speed limit."""

    line: LineString
    highway: str | None = None
    maxspeed_kmh: float | None = None
    name: str | None = None


@dataclass(frozen=True)
class FieldInput:
    path: str
    plots: tuple[PlotInput, ...]
    roads: tuple[Road, ...]
    depot_lonlat: tuple[float, float] | None
    service_lonlat: tuple[tuple[float, float], ...] = ()  # Points with role "service" (refill/unload)
    gates_lonlat: tuple[tuple[float, float], ...] = ()  # Points with role "gate": where vehicles enter plots


def _looks_projected(geom) -> bool:
    xmin, ymin, xmax, ymax = geom.bounds
    return max(abs(xmin), abs(xmax)) > 180.0 or max(abs(ymin), abs(ymax)) > 90.0


def _legacy_crs(doc: dict, path: Path) -> CRS | None:
    crs = doc.get("crs")
    if not crs:
        return None
    try:
        name = crs["properties"]["name"]
        return CRS.from_user_input(name)
    except Exception:
        raise InputError(
            f"the 'crs' member {crs!r} is not understood",
            path=path,
            item="crs",
            fix="remove it (RFC 7946 GeoJSON is WGS84 lon/lat) or name an EPSG code",
        ) from None


def _number(props: dict, key: str, where: str, path: Path, positive: bool) -> float | None:
    if key not in props or props[key] is None:
        return None
    try:
        val = float(props[key])
    except (TypeError, ValueError):
        raise InputError(
            f"property {key}={props[key]!r} is not a number",
            path=path,
            item=where,
            fix=f"give {key} in {'metres' if key.endswith('_m') else 'km/h' if key.endswith('_kmh') else 'degrees'}",
        ) from None
    if not math.isfinite(val):
        raise InputError(
            f"property {key}={props[key]!r} is not a finite number",
            path=path,
            item=where,
            fix=f"give a number or remove {key}",
        )
    if positive and val <= 0:
        raise InputError(
            f"property {key}={val} must be > 0", path=path, item=where, fix=f"give a positive {key} or remove it"
        )
    return val


def _read_geojson(path: Path) -> tuple[list[tuple[Any, dict]], CRS | None]:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read the field file ({exc.strerror})", path=path, fix="check the path") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(
            f"not JSON ({exc.msg} at line {exc.lineno})",
            path=path,
            fix="give a GeoJSON FeatureCollection (or KML/KMZ, zipped shapefile, GeoPackage)",
        ) from None
    if not isinstance(doc, dict) or doc.get("type") not in ("FeatureCollection", "Feature"):
        raise InputError(
            "JSON but not GeoJSON: expected a FeatureCollection",
            path=path,
            fix='the top level must be {"type": "FeatureCollection", "features": [...]}',
        )
    feats = doc.get("features") if doc["type"] == "FeatureCollection" else [doc]
    if not isinstance(feats, list):
        raise InputError("'features' is missing or not a list", path=path, fix="give a list of GeoJSON features")
    out = []
    for i, f in enumerate(feats):
        if not isinstance(f, dict) or not isinstance(f.get("properties") or {}, dict):
            raise InputError(
                "is not a GeoJSON Feature (an object with 'geometry' and 'properties')",
                path=path,
                item=f"feature {i}",
                fix="correct or remove it",
            )
        props = f.get("properties") or {}
        geom = f.get("geometry")
        if geom is None:
            out.append((None, props))
            continue
        try:
            g = shape(geom)
        except Exception as exc:
            raise InputError(
                f"geometry is malformed ({exc})", path=path, item=f"feature {i}", fix="correct its coordinates"
            ) from None
        out.append((g, props))
    return out, _legacy_crs(doc, path)


def _read_ogr(path: Path) -> tuple[list[tuple[Any, dict]], CRS | None]:
    import geopandas as gpd
    import pandas as pd

    target = str(path)
    if path.suffix.lower() == ".kmz":  # a zip holding doc.kml (or another .kml)
        import zipfile

        try:
            with zipfile.ZipFile(path) as z:
                kml = next((n for n in z.namelist() if n.lower().endswith(".kml")), None)
        except zipfile.BadZipFile:
            kml = None
        if kml is None:
            raise InputError(
                "not a KMZ file (a zip with a .kml inside)", path=path, fix="export the boundaries again as KMZ or KML"
            )
        target = f"/vsizip/{path}/{kml}"
    try:
        if path.suffix.lower() in (".kml", ".kmz"):
            import pyogrio

            layers = [name for name, _ in pyogrio.list_layers(target)]
            frames = [gpd.read_file(target, layer=name) for name in layers]
            if not frames:
                raise ValueError("no layers")
            gdf = gpd.GeoDataFrame(pd.concat(frames, ignore_index=True), crs=frames[0].crs)
        else:
            gdf = gpd.read_file(target)
    except Exception as exc:
        raise InputError(
            f"cannot read as a vector file ({exc})",
            path=path,
            fix="give GeoJSON, KML/KMZ, a zipped shapefile or a GeoPackage",
        ) from None
    crs = gdf.crs
    records = []
    cols = [c for c in gdf.columns if c != "geometry"]
    for _, row in gdf.iterrows():
        props = {c: (None if _isna(row[c]) else row[c]) for c in cols}
        props = {k: v for k, v in props.items() if v not in (None, "")}
        records.append((row.geometry, props))
    return records, (CRS.from_user_input(crs) if crs is not None else None)


def _road(line: LineString, props: dict, where: str, path: Path) -> Road:
    """A road feature's line with its ``highway`` class and ``maxspeed_kmh`` (or ``maxspeed``,
    an OpenStreetMap value such as ``50`` or ``30 mph``)."""
    from farmroute.io.osm import parse_maxspeed_kmh, road_class

    raw = props.get("highway")
    highway = None if raw is None or _isna(raw) else str(raw).strip().lower()
    if highway is not None and road_class(highway) is None and highway not in ("", "road"):
        raise InputError(
            f"road class highway={highway!r} is not one a tractor may use",
            path=path,
            item=where,
            fix="give one of track, service, unclassified, residential, tertiary, secondary, primary, "
            "or remove the feature (farmroute roads leaves motorways and trunk roads out)",
        )
    highway = road_class(highway) if highway else None
    speed = _number(props, "maxspeed_kmh", where, path, positive=True)
    raw_speed = props.get("maxspeed")
    if speed is None and raw_speed not in (None, "") and not _isna(raw_speed):
        speed = parse_maxspeed_kmh(raw_speed)
        if speed is None and not re.fullmatch(r"[A-Za-z]{2}:\w+|none|walk|signals|variable", str(raw_speed).strip()):
            log.warning(
                "%s: %s: maxspeed %r is not a speed (such as 50 or 30 mph); the road class's limit applies",
                path,
                where,
                raw_speed,
            )
    name = props.get("name")
    return Road(line, highway, speed, None if name is None or _isna(name) else str(name))


def _isna(v) -> bool:
    try:
        return bool(v != v)  # NaN
    except Exception:
        return False


def read_field_file(path: str | Path, source_crs: str | None = None) -> FieldInput:
    """Read a field file into plots, roads and an optional depot, all in WGS84 lon/lat.

    ``source_crs`` names the CRS of the coordinates when the file does not declare one.
    """
    path = Path(path)
    if not path.exists():
        raise InputError("no such file", path=path, fix="check the path")
    records, to_wgs84 = _records_to_wgs84(path, source_crs)
    found = _Found()
    for i, (geom, props) in enumerate(records):
        if geom is None or geom.is_empty:
            found.ignore("without geometry", f"feature {i}")
            continue
        found.add(_in_wgs84(geom, to_wgs84, path, i), props, i, path)
    for why, items in found.ignored.items():
        log.warning(
            "%s: %d feature(s) %s ignored (%s%s)",
            path,
            len(items),
            why,
            ", ".join(items[:3]),
            ", …" if len(items) > 3 else "",
        )
    if not found.plots:
        raise InputError(
            "no plot polygons found",
            path=path,
            fix="the file needs at least one Polygon or MultiPolygon feature (a plot)",
        )
    if len(found.depots) > 1:
        raise InputError(
            f"{len(found.depots)} depot points found",
            path=path,
            fix="keep one Point with role 'depot' (or give per-vehicle start/end in the fleet file)",
        )
    return FieldInput(
        path=str(path),
        plots=tuple(found.plots),
        roads=tuple(found.roads),
        depot_lonlat=found.depots[0] if found.depots else None,
        service_lonlat=tuple(found.services),
        gates_lonlat=tuple(found.gates),
    )


ROADS_MARGIN_M = 1500.0  # an OSM file given with --roads: its ways within this of the plots


def read_roads_file(path: str | Path, plots: tuple[PlotInput, ...], source_crs: str | None = None) -> tuple[Road, ...]:
    """The roads of a roads file (``--roads``): farmroute road features in GeoJSON (what
    ``farmroute roads`` writes; other formats as for field files) or an OpenStreetMap file
    (``.osm``, ``.osm.pbf``: its drivable ways within :data:`ROADS_MARGIN_M` of ``plots``)."""
    from farmroute.io.osm import farm_area, is_osm_file, read_osm_file, select_roads

    path = Path(path)
    if not path.exists():
        raise InputError("no such file", path=path, item="roads file", fix="check the path given to {opt:roads}")
    if is_osm_file(path):
        area = farm_area([p.polygon for p in plots], ROADS_MARGIN_M)
        found, _ = select_roads(read_osm_file(path, area), area, keep_private=False)
        roads = tuple(Road(r.line, r.highway, r.maxspeed_kmh, r.name) for r in found)
    else:
        try:
            records, to_wgs84 = _records_to_wgs84(path, source_crs)
        except InputError as exc:
            raise InputError(
                f"the roads file: {exc.reason}",
                path=path,
                fix="give the GeoJSON that 'farmroute roads' writes (LineStrings with role 'road'), or an "
                "OpenStreetMap file (.osm, .osm.pbf)",
            ) from None
        got = _Found()
        for i, (geom, props) in enumerate(records):
            if geom is not None and not geom.is_empty and geom.geom_type in ("LineString", "MultiLineString"):
                got.add(_in_wgs84(geom, to_wgs84, path, i), props, i, path)
        roads = tuple(got.roads)
    if roads:
        classes = sorted({r.highway or "farm road" for r in roads})
        log.info("%s: %d road piece(s) (%s)", path, len(roads), ", ".join(classes))
    if not roads:
        raise InputError(
            "no roads in the file",
            path=path,
            item="roads file",
            fix="give LineString features with role 'road' (farmroute roads writes them) or an OSM file that "
            "covers the farm",
        )
    return roads


def _records_to_wgs84(path: Path, source_crs: str | None) -> tuple[list[tuple[Any, dict]], Transformer | None]:
    """The file's records and the transform of their coordinates to WGS84 (None: already)."""
    records, crs = _read_records(path)
    if source_crs:
        crs = _given_crs(records, crs, source_crs, path)
    if crs is not None and not crs.equals(CRS.from_epsg(4326)) and not crs.equals(CRS("OGC:CRS84")):
        return records, Transformer.from_crs(crs, 4326, always_xy=True)
    return records, None


def _read_records(path: Path) -> tuple[list[tuple[Any, dict]], CRS | None]:
    """(geometry, properties) of every feature and the CRS the file declares, by file type."""
    from farmroute.io.isoxml_fields import is_isoxml_zip, read_isoxml

    suffix = path.suffix.lower()
    if suffix == ".xml" or path.is_dir() or (suffix == ".zip" and is_isoxml_zip(path)):
        return read_isoxml(path), None
    if suffix in OGR_SUFFIXES:
        return _read_ogr(path)
    return _read_geojson(path)


def _given_crs(records: list, crs: CRS | None, source_crs: str, path: Path) -> CRS:
    """The CRS named by ``--crs``, checked against the file's own and against its coordinates."""
    try:
        given = CRS.from_user_input(source_crs)
    except Exception:
        raise InputError(
            f"{{opt:crs}} {source_crs!r} is not a CRS", path=path, fix="name an EPSG code such as EPSG:25832"
        ) from None
    if crs is not None and not crs.equals(given):
        raise InputError(
            f"the file declares its CRS ({crs.to_string()}); {{opt:crs}} {source_crs} disagrees",
            path=path,
            fix="leave {opt:crs} out",
        )
    geoms = [g for g, _ in records if g is not None and not g.is_empty]
    if given.is_projected and geoms and not any(_looks_projected(g) for g in geoms):
        raise InputError(
            f"the coordinates look like WGS84 lon/lat, not {source_crs} metres",
            path=path,
            param="crs",
            fix="leave {opt:crs} out; it is for files with projected coordinates",
        )
    return given


def _in_wgs84(geom, to_wgs84: Transformer | None, path: Path, i: int):
    """Feature ``i``'s geometry, 2D, in lon/lat."""
    geom = shapely.force_2d(geom)
    if to_wgs84 is not None:
        return shapely.transform(geom, lambda xy: np.column_stack(to_wgs84.transform(xy[:, 0], xy[:, 1])))
    if _looks_projected(geom):
        raise InputError(
            "coordinates look projected (|x| > 180 or |y| > 90) but the file declares no CRS",
            path=path,
            item=f"feature {i}",
            fix="export the file as WGS84 lon/lat, or name the source CRS with {opt:crs} EPSG:xxxx",
        )
    return geom


@dataclass
class _Found:
    """Plots, roads and depots found so far, and the features ignored (by reason)."""

    plots: list[PlotInput] = field(default_factory=list)
    roads: list[Road] = field(default_factory=list)
    depots: list[tuple[float, float]] = field(default_factory=list)
    services: list[tuple[float, float]] = field(default_factory=list)
    gates: list[tuple[float, float]] = field(default_factory=list)
    used_ids: set[str] = field(default_factory=set)
    ignored: dict[str, list[str]] = field(default_factory=dict)  # why -> features (one warning per reason)

    def ignore(self, why: str, where: str) -> None:
        self.ignored.setdefault(why, []).append(where)

    def add(self, geom, props: dict, i: int, path: Path) -> None:
        """Feature ``i`` (geometry in lon/lat) as a plot, road or depot, or ignored."""
        role = props.get("role")
        role = "" if role is None or _isna(role) else str(role).strip().lower()
        fid = next((str(props[k]) for k in ID_KEYS if props.get(k) not in (None, "")), None)
        where = props.pop("__item__", None) or (f"feature {i}" + (f" ({fid})" if fid else ""))
        if isinstance(geom, (Polygon, MultiPolygon)):
            if role and role not in ("plot", "field"):
                self.ignore(f"polygons with role {role!r}", where)
                return
            self._add_plot(geom, props, fid, where, path)
        elif isinstance(geom, (LineString, MultiLineString)):
            if role != "road":
                self.ignore("lines without role 'road'", where)
                return
            self.roads.extend(_road(line, props, where, path) for line in shapely.get_parts(geom).tolist())
        elif isinstance(geom, Point):
            # a Point named 'depot' (e.g. a Google Earth placemark) needs no role
            if role == "depot" or (not role and (fid or "").strip().lower() == "depot"):
                self.depots.append((geom.x, geom.y))
            elif role == "service":  # a water point, a fertiliser store, a trailer for the grain
                self.services.append((geom.x, geom.y))
            elif role == "gate":  # a field entrance: with gates a plot is entered only there
                self.gates.append((geom.x, geom.y))
            else:
                self.ignore("points without role 'depot', 'service' or 'gate'", where)
        else:
            self.ignore(f"{geom.geom_type} geometries", where)

    def _add_plot(self, geom, props: dict, fid: str | None, where: str, path: Path) -> None:
        pid = fid or f"P{len(self.plots) + 1:02d}"
        if pid in self.used_ids:
            raise InputError(
                f"plot id {pid!r} is used twice", path=path, item=where, fix="give every plot a unique field_id"
            )
        self.used_ids.add(pid)
        swath = _number(props, "swath_angle_deg", where, path, positive=False)
        if swath is not None and not 0.0 <= swath <= 360.0:
            raise InputError(
                f"swath_angle_deg={swath:g} is not a bearing",
                path=path,
                item=where,
                fix="give the working direction as a true-north bearing from 0 to 360 degrees",
            )
        self.plots.append(
            PlotInput(
                id=pid,
                polygon=geom,
                feature=where,
                swath_angle_deg=swath,
                headland_width_m=_number(props, "headland_width_m", where, path, positive=True),
            )
        )
