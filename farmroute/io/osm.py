"""OpenStreetMap roads around a farm (``farmroute roads``; ``--roads FILE.osm|.pbf``).

The ways a tractor may drive (:data:`TRACTOR_CLASSES`, their ``_link`` ramps, access tags
respected: :func:`access_verdict`) are read from an OSM file, XML (``.osm``) or PBF
(``.osm.pbf``), through GDAL's OSM driver (pyogrio, configured by ``farmroute/data/osmconf.ini``),
or fetched from an Overpass API by osmnx (its cache in the user's cache folder). They become
farmroute road features (``role: road`` with ``highway``, ``name``, ``maxspeed_kmh``,
``osm_id``), clipped to the farm's surroundings, in a file that carries OSM's attribution and
licence (ODbL).
"""

from __future__ import annotations

import logging
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import shapely
from shapely.geometry import LineString, Polygon

from farmroute.errors import InputError, summarise_error

log = logging.getLogger("farmroute")

# Highway classes a tractor may use, largest first; motorways and trunk roads are closed to
# vehicles slower than 40-50 km/h in most of Europe and never used.
TRACTOR_CLASSES = ("primary", "secondary", "tertiary", "unclassified", "residential", "service", "track")
LINKS = {f"{c}_link": c for c in ("primary", "secondary", "tertiary")}
# access keys from the most specific for a tractor to the most general: the first one set decides
ACCESS_KEYS = ("agricultural", "motor_vehicle", "vehicle", "access")
DENIED = frozenset({"no", "forestry", "military", "use_sidepath", "delivery"})
ATTRIBUTION = "© OpenStreetMap contributors"
LICENCE = "ODbL-1.0: Open Data Commons Open Database License, https://www.openstreetmap.org/copyright"
OVERPASS_URL = "https://overpass-api.de/api"  # FARMROUTE_OVERPASS_URL overrides it
OSM_SUFFIXES = (".osm", ".pbf")  # .osm.pbf ends in .pbf
COLUMNS = ("osm_id", "name", "highway", "maxspeed", "area", *ACCESS_KEYS)
MPH_KMH = 1.609344


@dataclass(frozen=True)
class OsmRoad:
    """One drivable way, in lon/lat."""

    line: LineString
    highway: str  # the class (a ``_link`` counts as its road)
    name: str | None
    maxspeed_kmh: float | None
    osm_id: str
    access: str | None  # the deciding access value, when one is set


def is_osm_file(path: str | Path) -> bool:
    return Path(path).name.lower().endswith(OSM_SUFFIXES)


def parse_maxspeed_kmh(value) -> float | None:
    """A ``maxspeed`` tag in km/h: ``50``, ``30 mph``, ``50;30`` (the lowest); zone codes
    (``DK:rural``), ``none``, ``walk`` and the like give None (the class's own limit applies)."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return None
    found = []
    for part in str(value).split(";"):
        m = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*(mph|km/h|kmh|kph)?\s*", part, flags=re.IGNORECASE)
        if m:
            v = float(m.group(1)) * (MPH_KMH if (m.group(2) or "").lower() == "mph" else 1.0)
            if v > 0:
                found.append(v)
    return min(found) if found else None


def access_verdict(tags: dict, keep_private: bool = False) -> tuple[bool, str | None]:
    """(may a tractor use the way, the deciding value): the most specific access key set
    decides (``agricultural`` before ``motor_vehicle``, ``vehicle``, ``access``); ``no``,
    ``forestry`` and the like deny; ``private`` denies unless ``keep_private``."""
    for key in ACCESS_KEYS:
        v = tags.get(key)
        if v is None or (isinstance(v, float) and math.isnan(v)) or str(v).strip() == "":
            continue
        v = str(v).strip().lower().split(";")[0]
        if v in DENIED or (v == "private" and not keep_private):
            return False, v
        return True, v
    return True, None


def road_class(highway) -> str | None:
    """The tractor class of a ``highway`` value, or None when a tractor may not use it."""
    h = str(highway).strip().lower() if highway is not None else ""
    h = LINKS.get(h, h)
    return h if h in TRACTOR_CLASSES else None


def select_roads(records: list[tuple[object, dict]], area: Polygon, keep_private: bool) -> tuple[list[OsmRoad], dict]:
    """The drivable ways of ``records`` ((lon/lat geometry, tags) pairs) clipped to ``area``,
    and the number left out by reason."""
    kept: list[OsmRoad] = []
    dropped: dict[str, int] = {}
    shapely.prepare(area)
    for geom, tags in records:
        cls = road_class(tags.get("highway"))
        reason = None
        if cls is None:
            reason = f"highway={tags.get('highway')}"
        elif str(tags.get("area") or "").lower() == "yes":
            reason = "area=yes"
        ok, value = access_verdict(tags, keep_private)
        if reason is None and not ok:
            reason = f"access {value}"
        if reason is None and (geom is None or not area.intersects(geom)):
            reason = "outside the area"
        if reason is not None:
            dropped[reason] = dropped.get(reason, 0) + 1
            continue
        lines = [g for g in shapely.get_parts(_lines_of(area.intersection(_as_lines(geom)))) if g.length > 0]
        for line in lines:
            kept.append(
                OsmRoad(
                    line=line,
                    highway=cls,
                    name=_text(tags.get("name")),
                    maxspeed_kmh=parse_maxspeed_kmh(tags.get("maxspeed")),
                    osm_id=str(tags.get("osm_id") or ""),
                    access=value,
                )
            )
    return kept, dropped


def _text(v) -> str | None:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return None
    s = str(v).strip()
    return s or None


def _as_lines(geom):
    """A way's geometry as lines (a closed way read as a polygon becomes its ring)."""
    if geom.geom_type in ("Polygon", "MultiPolygon"):
        return geom.boundary
    return geom


def _lines_of(geom):
    """The line parts of a clipped geometry (points where a way only touches the area dropped)."""
    parts = [g for g in shapely.get_parts(geom) if g.geom_type in ("LineString", "MultiLineString")]
    return shapely.line_merge(shapely.union_all(parts)) if parts else shapely.geometry.GeometryCollection()


def read_osm_file(path: str | Path, area: Polygon) -> list[tuple[object, dict]]:
    """(geometry, tags) of the ways in an OSM XML or PBF file that may cross ``area``'s bounds."""
    import pyogrio

    path = Path(path)
    if not path.is_file():
        raise InputError("no such file", path=path, fix="check the path")
    conf = Path(__file__).resolve().parent.parent / "data" / "osmconf.ini"
    pyogrio.set_gdal_config_options({"OSM_CONFIG_FILE": str(conf), "OSM_USE_CUSTOM_INDEXING": "NO"})
    try:
        df = pyogrio.read_dataframe(path, layer="lines", bbox=tuple(area.bounds))
    except Exception as exc:  # GDAL names what it could not read
        raise InputError(
            f"not a readable OpenStreetMap file ({str(exc).splitlines()[0][:160]})",
            path=path,
            fix="give an OSM XML (.osm) or PBF (.osm.pbf) file, e.g. an extract from download.geofabrik.de",
        ) from None
    return _records(df)


def _records(df) -> list[tuple[object, dict]]:
    cols = [c for c in COLUMNS if c in df.columns]
    return [(g, {c: row[c] for c in cols}) for g, (_, row) in zip(df.geometry, df[cols].iterrows())]


def cache_dir() -> Path:
    """The user's cache folder for Overpass answers (``$XDG_CACHE_HOME/farmroute/overpass``)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "farmroute" / "overpass"


def fetch_overpass(area: Polygon) -> list[tuple[object, dict]]:
    """(geometry, tags) of the highway ways inside ``area`` from the Overpass API (osmnx; its
    answers cached in :func:`cache_dir`; ``FARMROUTE_OVERPASS_URL`` names another server)."""
    try:
        import osmnx as ox
    except ImportError:
        raise InputError(
            "fetching roads from Overpass needs osmnx",
            param="roads_from",
            fix="install the extra (pip install 'farmroute[osm]'), or give an OSM file with {opt:roads_from} FILE.osm",
        ) from None
    ox.settings.overpass_url = os.environ.get("FARMROUTE_OVERPASS_URL", OVERPASS_URL).rstrip("/")
    _check_resolves(ox.settings.overpass_url)
    ox.settings.cache_folder = str(cache_dir())
    ox.settings.use_cache = True
    ox.settings.log_console = False
    ox.settings.overpass_rate_limit = "overpass-api.de" in ox.settings.overpass_url
    ox.settings.requests_timeout = 60
    tags = {"highway": list(TRACTOR_CLASSES) + list(LINKS)}
    try:
        gdf = ox.features.features_from_polygon(area, tags)
    except ox._errors.InsufficientResponseError:
        return []
    except Exception as exc:  # network errors, an answer that is not Overpass's
        raise InputError(
            f"the Overpass API at {ox.settings.overpass_url} did not answer ({summarise_error(exc)})",
            param="roads_from",
            fix="check the internet connection, try again later, or download an extract (.osm.pbf) and "
            "give it with {opt:roads_from} FILE",
        ) from None
    gdf = gdf[gdf.geometry.geom_type.isin(["LineString", "MultiLineString", "Polygon", "MultiPolygon"])]
    gdf = gdf.reset_index()
    gdf["osm_id"] = gdf["id"].astype(str) if "id" in gdf.columns else ""
    return _records(gdf)


def _check_resolves(url: str) -> None:
    """Fail at once, with one clear message, when the server's name does not resolve (offline)."""
    import socket
    from urllib.parse import urlparse

    host = urlparse(url).hostname or ""
    try:
        socket.getaddrinfo(host, None)
    except OSError:
        raise InputError(
            f"cannot reach the Overpass API: the name {host!r} does not resolve (no internet connection?)",
            param="roads_from",
            fix="connect to the internet, or download an extract (.osm.pbf, e.g. from download.geofabrik.de) "
            "and give it with {opt:roads_from} FILE",
        ) from None


def farm_area(plots_lonlat: list, margin_m: float) -> Polygon:
    """The farm's surroundings in lon/lat: the convex hull of its plots widened by ``margin_m``."""
    from farmroute.io.projection import FarmFrame

    every = shapely.union_all(plots_lonlat)
    c = every.centroid
    frame = FarmFrame.for_lonlat(c.x, c.y)
    hull = frame.project(every).convex_hull.buffer(margin_m, quad_segs=4)
    return frame.unproject(hull)


def roads_collection(roads: list[OsmRoad], source: str) -> dict:
    """farmroute's road features (``role: road``) with OSM's attribution and licence."""
    feats = []
    for r in roads:
        props = {"role": "road", "highway": r.highway, "name": r.name, "maxspeed_kmh": r.maxspeed_kmh}
        props["osm_id"] = r.osm_id
        if r.access:
            props["access"] = r.access
        coords = [[round(x, 7), round(y, 7)] for x, y in r.line.coords]
        geometry = {"type": "LineString", "coordinates": coords}
        feats.append({"type": "Feature", "properties": props, "geometry": geometry})
    return {
        "type": "FeatureCollection",
        "attribution": ATTRIBUTION,
        "license": LICENCE,
        "source": source,
        "features": feats,
    }
