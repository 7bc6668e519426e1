"""``routes.kml``: a plan for Google Earth, AgOpenGPS, farmOS and other KML readers.

A folder "Fields" with the plot boundaries (holes as inner rings; ``field_id`` and
``headland_width_m`` as ExtendedData, so the file reads back as a field file), the depot (a Point
named "Depot", role ``depot``), and one folder per vehicle with its working lines and its
transfers in sub-folders, styled apart (working lines wide and opaque, transfers thin and
translucent, both in the vehicle's colour). Each placemark carries its times as ExtendedData.
Written with the standard library (KML 2.2 is plain XML).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from farmroute.plan.timeline import format_duration, format_hms
from farmroute.plotting.colours import vehicle_hex

KML_NS = "http://www.opengis.net/kml/2.2"


def _kml_colour(hex_rgb: str, alpha: int) -> str:
    """``#rrggbb`` → KML ``aabbggrr``."""
    r, g, b = hex_rgb[1:3], hex_rgb[3:5], hex_rgb[5:7]
    return f"{alpha:02x}{b}{g}{r}"


def _sub(parent, tag: str, text: str | None = None, **attrs):
    el = ET.SubElement(parent, tag, attrs)
    if text is not None:
        el.text = text
    return el


def _coords(points) -> str:
    return " ".join(f"{x:.9f},{y:.9f}" for x, y in points)


def _extended(parent, data: dict) -> None:
    ext = _sub(parent, "ExtendedData")
    for k, v in data.items():
        if v is not None:
            _sub(_sub(ext, "Data", name=k), "value", str(v))


def _polygon(parent, rings: list) -> None:
    poly = _sub(parent, "Polygon")
    _sub(poly, "tessellate", "1")
    for n, ring in enumerate(rings):
        b = _sub(poly, "outerBoundaryIs" if n == 0 else "innerBoundaryIs")
        _sub(_sub(b, "LinearRing"), "coordinates", _coords(ring))


# a route placemark's ExtendedData
_ROUTE_DATA = (
    "vehicle",
    "seq",
    "kind",
    "line",
    "plot",
    "entrance",
    "to_line",
    "start_s",
    "end_s",
    "length_m",
    "fuel_l",
    "day",
    "leg",
    "level",
)


def _styles(doc, n_vehicles: int) -> None:
    """The fields' style and each vehicle's working-line and transfer styles."""
    style = _sub(doc, "Style", id="field")
    _sub(_sub(style, "LineStyle"), "color", "ff3a6ba8")
    _sub(_sub(style, "PolyStyle"), "color", "4067b3c8")
    for k in range(n_vehicles):
        c = vehicle_hex(k)
        for kind, alpha, width in (("work", 255, "4"), ("transfer", 150, "1.5")):
            ls = _sub(_sub(doc, "Style", id=f"{kind}-{k}"), "LineStyle")
            _sub(ls, "color", _kml_colour(c, alpha))
            _sub(ls, "width", width)


def _fields_folder(doc, plots_fc: dict) -> None:
    """The "Fields" folder: a placemark per plot (its polygons) and the depot's point."""
    fields = _sub(doc, "Folder")
    _sub(fields, "name", "Fields")
    depot = None
    for f in plots_fc["features"]:
        p, g = f["properties"], f["geometry"]
        if p.get("kind") == "depot":
            depot = g["coordinates"]
        if p.get("kind") != "plot":
            continue
        pm = _sub(fields, "Placemark")
        _sub(pm, "name", p["plot"])
        _sub(pm, "styleUrl", "#field")
        _extended(
            pm, {"field_id": p["plot"], "headland_width_m": p.get("headland_width_m"), "area_ha": p.get("area_ha")}
        )
        polys = [g["coordinates"]] if g["type"] == "Polygon" else g["coordinates"]
        parent = _sub(pm, "MultiGeometry") if len(polys) > 1 else pm
        for rings in polys:
            _polygon(parent, rings)
    if depot is not None:
        pm = _sub(fields, "Placemark")
        _sub(pm, "name", "Depot")
        _extended(pm, {"role": "depot"})
        _sub(_sub(pm, "Point"), "coordinates", _coords([depot]))


def _route_text(v: dict, p: dict, n_line: int) -> tuple[str, str]:
    """(name, description) of a route placemark; ``n_line`` counts the vehicle's working lines."""
    if p["kind"] == "work":
        name = f"{n_line:02d} {p['line']}"
        desc = (
            f"{v['name']}, line {n_line}: {p['line']} (plot {p.get('plot')}), entered at entrance "
            f"{p.get('entrance')}; {format_hms(p['start_s'])} → {format_hms(p['end_s'])}, "
            f"{p['length_m']:.0f} m, {p['fuel_l']:.2f} L"
        )
    elif p.get("leg") == "serve":
        name = "service stop"
        desc = (
            f"{v['name']}, refill / unload at a service point; {format_hms(p['start_s'])} → "
            f"{format_hms(p['end_s'])}, {p['fuel_l']:.2f} L idling"
        )
    else:
        to = p.get("to_line")
        leg = {"service": " via a service point", "home": " home (end of the day)", "out": " (start of the day)"}
        name = f"→ {to}" if to else "→ end"
        desc = (
            f"{v['name']}, transfer{leg.get(p.get('leg') or '', '')} to {to or 'the end point'}; "
            f"{format_hms(p['start_s'])} → {format_hms(p['end_s'])}, {p['length_m']:.0f} m, {p['fuel_l']:.2f} L"
        )
    if p.get("day") is not None:
        desc = f"day {p['day']}: {desc}"
    return name, desc


def _vehicle_folder(doc, k: int, v: dict, feats: list) -> None:
    """Vehicle ``k``'s folder: its working lines and its transfers in sub-folders, in route order."""
    folder = _sub(doc, "Folder")
    feats = sorted(feats, key=lambda f: f["properties"]["seq"])
    _sub(
        folder,
        "name",
        f"{v['name']} — {v['lines']} lines, {format_duration(v['time_s'])} h, {v['fuel_l']:.1f} L"
        if v["lines"]
        else f"{v['name']} — unused",
    )
    sub = {}
    kinds = [("work", "Working lines"), ("transfer", "Transfers")]
    if any(f["properties"]["kind"] == "service" for f in feats):
        kinds.append(("service", "Service trips and stops"))
    for kind, label in kinds:
        sub[kind] = _sub(folder, "Folder")
        _sub(sub[kind], "name", label)
    n_line = 0
    for f in feats:
        p = f["properties"]
        pm = _sub(sub[p["kind"]], "Placemark")
        if p["kind"] == "work":
            n_line += 1
        name, desc = _route_text(v, p, n_line)
        _sub(pm, "name", name)
        _sub(pm, "description", desc)
        _sub(pm, "styleUrl", f"#{'work' if p['kind'] == 'work' else 'transfer'}-{k}")
        _extended(pm, {key: p.get(key) for key in _ROUTE_DATA})
        ls = _sub(pm, "LineString")
        _sub(ls, "tessellate", "1")
        _sub(ls, "coordinates", _coords(f["geometry"]["coordinates"]))


def routes_kml(plots_fc: dict, routes_fc: dict, summary: dict, title: str) -> ET.Element:
    """The KML document: the styles, the "Fields" folder and one folder per vehicle."""
    root = ET.Element("kml", xmlns=KML_NS)
    doc = _sub(root, "Document")
    _sub(doc, "name", title)
    _sub(
        doc,
        "description",
        "Working lines and transfers per vehicle, planned by farmroute. "
        "Times are from the start of the plan (h:mm:ss).",
    )
    names = [v["name"] for v in summary["vehicles"]]
    _styles(doc, len(names))
    _fields_folder(doc, plots_fc)
    by_vehicle: dict[str, list] = {n: [] for n in names}
    for f in routes_fc["features"]:
        by_vehicle[f["properties"]["vehicle"]].append(f)
    for k, v in enumerate(summary["vehicles"]):
        _vehicle_folder(doc, k, v, by_vehicle[v["name"]])
    return root


def write_routes_kml(path: Path, plots_fc: dict, routes_fc: dict, summary: dict, title: str) -> None:
    tree = ET.ElementTree(routes_kml(plots_fc, routes_fc, summary, title))
    ET.indent(tree, space=" ")
    tree.write(path, encoding="utf-8", xml_declaration=True)
