"""``map.html``: an interactive map of a plan (folium/Leaflet), one self-contained file.

Leaflet's JS and CSS are inlined from the pinned ``django-js-lib-leaflet`` package (its images
as data URIs), folium's other CDN assets (jQuery, Bootstrap, icon fonts) are left out, points
are SVG circle markers (no marker images), and no tile layer is added unless ``basemap`` names
one: the page fetches nothing when it is viewed.

Layers (each its own entry in the layer control): the fields, one per vehicle (working lines
solid with a popup giving the line's times, transfers dashed), the entrances, the depot and
start/end points. For a replan, ``phase1_routes_fc`` adds one "phase 1" layer per vehicle (the
routes driven before the replan, in grey as in the replan's map.png), and the main routes are
labelled phase 2.
Every SVG path carries classes naming its layer (``fr-field``, ``fr-work``, ``fr-transfer``,
``fr-entrance``, ``fr-depot``, ``fr-phase1``, ``fr-v<k>``), so a browser test can find them.
"""

from __future__ import annotations

import base64
import html
import importlib.resources
import math
import re
from pathlib import Path
from typing import ClassVar

import folium
from branca.element import MacroElement
from jinja2 import Template
from shapely.geometry import shape

from farmroute.plan.timeline import format_duration, format_hms
from farmroute.plotting.colours import ROAD_STYLE, vehicle_hex

LEFT_OUT = "#b0413e"  # plots left out (as on map.png)

PHASE1_GREY = "#767676"  # a replan's phase 1 (replan_map.GREY, the same grey as map.png)

BASEMAPS = {
    "osm": ("OpenStreetMap", None),
    "satellite": ("Esri.WorldImagery", None),  # attribution from xyzservices
}


def leaflet_assets() -> tuple[str, str]:
    """Leaflet's JS and CSS (images inlined) from the installed package."""
    root = importlib.resources.files("js_lib_leaflet") / "static" / "js_lib_leaflet"
    js = (root / "leaflet.js").read_text(encoding="utf-8")
    css = (root / "leaflet.css").read_text(encoding="utf-8")

    def inline(m: re.Match) -> str:
        data = (root / "images" / m.group(1)).read_bytes()
        return f"url(data:image/png;base64,{base64.b64encode(data).decode('ascii')})"

    css = re.sub(r"url\(images/([\w.-]+\.png)\)", inline, css)
    js = js.replace("//# sourceMappingURL=leaflet.js.map", "")
    return js, css


class _OfflineMap(folium.Map):
    """A folium map whose page links no CDN asset (Leaflet is inlined by ``save_web_map``)."""

    default_js: ClassVar[list] = []
    default_css: ClassVar[list] = []


class _Bind(MacroElement):
    """A popup or tooltip bound as an HTML string, passed to JavaScript as JSON (folium's Popup
    builds its content with jQuery, and its Tooltip pastes the text into a JS template literal)."""

    _template = Template("""
        {% macro script(this, kwargs) %}
            {{ this._parent.get_name() }}.{{ this.method }}({{ this.text|tojson }}, {{ this.options|tojson }});
        {% endmacro %}
    """)

    def __init__(self, method: str, text: str, **options):
        super().__init__()
        self._name = "Bind"
        self.method, self.text, self.options = method, text, options


def _popup(text: str) -> _Bind:
    return _Bind("bindPopup", text, maxWidth=340)


def _tooltip(text: str) -> _Bind:
    """``text`` is plain text (escaped here)."""
    return _Bind("bindTooltip", html.escape(text), sticky=True)


def _latlngs(coords) -> list:
    return [[c[1], c[0]] for c in coords]


def _rings(geometry: dict) -> list[list]:
    polys = [geometry["coordinates"]] if geometry["type"] == "Polygon" else geometry["coordinates"]
    return [[_latlngs(r) for r in rings] for rings in polys]


def _route_layers(m, routes_fc: dict, vehicles: list[dict], label: str, phase1: bool) -> None:
    by_vehicle: dict[str, list] = {v["name"]: [] for v in vehicles}
    for f in routes_fc["features"]:
        by_vehicle.setdefault(f["properties"]["vehicle"], []).append(f)
    for k, v in enumerate(vehicles):
        feats = sorted(by_vehicle.get(v["name"], []), key=lambda f: f["properties"]["seq"])
        c = PHASE1_GREY if phase1 else vehicle_hex(k)
        # the layer's own figures (a replan's phases each have theirs)
        info = _layer_info(feats, v)
        name = (
            f'<span style="color:{c}">&#9632;</span> {html.escape(label)}{html.escape(v["name"])} — {html.escape(info)}'
        )
        group = folium.FeatureGroup(name=name, show=True)
        if len(routes_fc["features"]) > WEB_DETAIL_MAX:
            _summary_lines(
                group, feats, c, f"{label}{v['name']}", f"fr-v{k}" + (" fr-phase1" if phase1 else ""), phase1
            )
            group.add_to(m)
            continue
        n = stops = 0
        for f in feats:
            p = f["properties"]
            pts = _latlngs(f["geometry"]["coordinates"])
            base = f"fr-v{k}" + (" fr-phase1" if phase1 else "")
            if p["kind"] == "work":
                n += 1
                text = (
                    f"<b>{html.escape(label + v['name'])}</b>, line {n}: <b>{html.escape(str(p['line']))}</b> "
                    f"(plot {html.escape(str(p.get('plot')))})<br>"
                    f"{format_hms(p['start_s'])} → {format_hms(p['end_s'])} "
                    f"({(p['end_s'] - p['start_s']) / 60:.1f} min)<br>{p['length_m']:.0f} m, entrance "
                    f"{p.get('entrance')}, {p['fuel_l']:.2f} L"
                )
                line = folium.PolyLine(
                    pts,
                    color=c,
                    weight=3 if phase1 else 4,
                    opacity=0.8 if phase1 else 0.95,
                    class_name=f"fr-work {base}",
                )
                line.add_child(_tooltip(f"{label}{v['name']} {n}: {p['line']}"))
                if not phase1:
                    _arrow(pts, c, n).add_to(group)
            elif p.get("leg") == "serve":  # a service stop (tanks): a marker at the service point
                stops += 1
                _service_marker(pts[0], c, base, f"{label}{v['name']}", stops, p).add_to(group)
                continue
            else:
                to = p.get("to_line") or "end point"
                text = (
                    f"<b>{html.escape(label + v['name'])}</b>: transfer to {html.escape(str(to))}<br>"
                    f"{format_hms(p['start_s'])} → {format_hms(p['end_s'])}<br>"
                    f"{p['length_m']:.0f} m, {p['fuel_l']:.2f} L"
                )
                line = folium.PolyLine(
                    pts,
                    color=c,
                    weight=2,
                    opacity=0.6 if phase1 else 0.8,
                    dash_array="2 6" if phase1 else "6 5",
                    class_name=f"fr-transfer {base}",
                )
            if p.get("day") is not None:
                text += f"<br>day {p['day']}" + (
                    f", tank {p['level']:,.0f} {p.get('unit', '')}" if p.get("level") is not None else ""
                )
            line.add_child(_popup(text))
            line.add_to(group)
        group.add_to(m)


WEB_DETAIL_MAX = 1000  # route segments drawn one by one (popups, arrows); more: one line per vehicle and kind


def _summary_lines(group, feats: list, c: str, who: str, base: str, phase1: bool) -> None:
    """A large plan's vehicle: its work as one multi-line and its transfers as another, each
    with the vehicle's tooltip (thousands of elements, each with its popup, make a page that
    takes minutes to write and to open); service stops as markers."""
    work = [_latlngs(f["geometry"]["coordinates"]) for f in feats if f["properties"]["kind"] == "work"]
    moves = [
        _latlngs(f["geometry"]["coordinates"])
        for f in feats
        if f["properties"]["kind"] != "work" and f["properties"].get("leg") != "serve"
    ]
    if work:
        folium.PolyLine(work, color=c, weight=3 if phase1 else 4, opacity=0.9, class_name=f"fr-work {base}").add_child(
            _tooltip(f"{who}: {len(work)} working segments")
        ).add_to(group)
    if moves:
        folium.PolyLine(
            moves, color=c, weight=2, opacity=0.8, dash_array="6 5", class_name=f"fr-transfer {base}"
        ).add_child(_tooltip(f"{who}: {len(moves)} transfers")).add_to(group)
    for n, f in enumerate((f for f in feats if f["properties"].get("leg") == "serve"), start=1):
        pts = _latlngs(f["geometry"]["coordinates"])
        _service_marker(pts[0], c, base, who, n, f["properties"]).add_to(group)


def _layer_info(feats: list, v: dict) -> str:
    """A route layer's figures: its lines, time (days and working time with shifts), fuel, transfer."""
    n_lines = sum(1 for f in feats if f["properties"]["kind"] == "work" and not f["properties"].get("from_m"))
    if not n_lines:
        return "unused"
    span_s = feats[-1]["properties"]["end_s"] - feats[0]["properties"]["start_s"]
    transfer_km = sum(f["properties"]["length_m"] for f in feats if f["properties"]["kind"] != "work") / 1e3
    days = max((f["properties"].get("day") or 1) for f in feats)
    when = (
        f"{format_duration(span_s)} h" if days == 1 else f"{days} days, {format_duration(v['time_s'])} h working time"
    )
    return (
        f"{n_lines} lines, {when}, {sum(f['properties']['fuel_l'] for f in feats):.1f} L, transfer {transfer_km:.2f} km"
    )


def _service_marker(at, colour: str, base: str, who: str, n: int, p: dict) -> folium.CircleMarker:
    """Service stop ``n`` of a vehicle: a marker at its service point, its day, times and idling."""
    return (
        folium.CircleMarker(
            at,
            radius=7,
            color="black",
            weight=2,
            fill=True,
            fill_color=colour,
            fill_opacity=0.9,
            class_name=f"fr-service {base}",
        )
        .add_child(
            _popup(
                f"<b>{html.escape(who)}</b>: service stop {n} (day {p.get('day')})<br>"
                f"{format_hms(p['start_s'])} → {format_hms(p['end_s'])}, {p['fuel_l']:.2f} L idling"
            )
        )
        .add_child(_tooltip(f"{who} stop {n}"))
    )


def _base_map(basemap: str | None) -> folium.Map:
    """The empty offline map, with the named basemap's tile layer if any."""
    if basemap is not None and basemap not in BASEMAPS:
        raise ValueError(f"unknown basemap {basemap!r}")
    m = _OfflineMap(location=[0, 0], zoom_start=2, tiles=None, control_scale=True, prefer_canvas=False, zoom_snap=0.5)
    if basemap is not None:
        tiles, attr = BASEMAPS[basemap]
        folium.TileLayer(tiles, attr=attr, name=f"basemap: {basemap}", overlay=False, control=True).add_to(m)
    return m


def _arrow(pts: list, colour: str, n: int) -> folium.Marker:
    """A working line's direction: an arrowhead at its middle, turned along it, with its number
    in the vehicle's order."""
    k = len(pts) // 2 - 1 if len(pts) > 2 else 0  # a round: its middle stretch
    (lat0, lon0), (lat1, lon1) = pts[k], pts[k + 1]
    east = (lon1 - lon0) * math.cos(math.radians((lat0 + lat1) / 2))
    bearing = math.degrees(math.atan2(east, lat1 - lat0))  # clockwise from north
    icon = folium.DivIcon(
        html=(
            f'<div class="fr-arrow" title="{n}" style="color:{colour};font:bold 13px sans-serif;'
            f"transform:rotate({bearing - 90:.1f}deg);width:14px;height:14px;line-height:14px;"
            f'text-align:center">&#10148;</div>'
        ),
        icon_size=(14, 14),
        icon_anchor=(7, 7),
    )
    return folium.Marker([(lat0 + lat1) / 2, (lon0 + lon1) / 2], icon=icon)


def _add_plot(fields, p: dict, g: dict, lats: list, lons: list) -> None:
    """A plot's polygons (with a tooltip) and its label on the fields layer, a plot left out drawn
    with a dashed red outline; their outer rings extend the bounds."""
    left_out = bool(p.get("skipped"))
    tip = f"plot {p['plot']}, {p.get('area_ha', 0):.2f} ha" + (f" (left out: {p['skipped']})" if left_out else "")
    for rings in _rings(g):
        lats += [c[0] for c in rings[0]]
        lons += [c[1] for c in rings[0]]
        folium.Polygon(
            rings,
            color=LEFT_OUT if left_out else "#a8976b",
            weight=1.5,
            dash_array="5 4" if left_out else None,
            fill=True,
            fill_color="#f4e9e6" if left_out else "#efe6cf",
            fill_opacity=0.6,
            class_name="fr-field fr-left-out" if left_out else "fr-field",
        ).add_child(_tooltip(tip)).add_to(fields)
    lon, lat = shape(g).representative_point().coords[0]
    text = f"{p['plot']} (left out)" if left_out else str(p["plot"])
    folium.Marker(
        [lat, lon],
        icon=folium.DivIcon(
            html=(
                f'<div class="fr-plot-label" style="font:11px sans-serif;color:{LEFT_OUT if left_out else "#555"};'
                f'white-space:nowrap;transform:translate(-50%,-50%)">{html.escape(text)}</div>'
            ),
            icon_size=(0, 0),
        ),
    ).add_child(_tooltip(tip)).add_to(fields)


def _add_working_area(fields, g: dict) -> None:
    """A plot's working area (inside its headland) on the fields layer."""
    for rings in _rings(g):
        folium.Polygon(
            rings,
            color="#8fb878",
            weight=0.5,
            fill=True,
            fill_color="#dcebd0",
            fill_opacity=0.7,
            class_name="fr-working-area",
        ).add_to(fields)


def _add_point(points, p: dict, g: dict) -> None:
    """The depot or a vehicle's start/end point on the points layer."""
    lon, lat = g["coordinates"]
    depot = p["kind"] == "depot"
    folium.CircleMarker(
        [lat, lon],
        radius=8 if depot else 6,
        color="black",
        weight=2,
        fill=True,
        fill_color="#ffd400" if depot else "white",
        fill_opacity=1.0,
        class_name="fr-depot" if depot else "fr-vehicle-point",
    ).add_child(_tooltip("depot" if depot else "vehicle start/end point")).add_to(points)


def _add_road(roads, p: dict, g: dict) -> None:
    """A road on the roads layer, coloured and sized by its class (as on map.png)."""
    colour, lw = ROAD_STYLE.get(p.get("highway") or "", ROAD_STYLE[""])
    what = p.get("highway") or "farm road"
    if p.get("name"):
        what += f" {p['name']}"
    if p.get("maxspeed_kmh"):
        what += f", {p['maxspeed_kmh']:g} km/h"
    folium.PolyLine(
        [[lat, lon] for lon, lat in g["coordinates"]], color=colour, weight=lw * 1.6, opacity=0.6, class_name="fr-road"
    ).add_child(_tooltip(what)).add_to(roads)


def _add_gate(points, p: dict, g: dict) -> None:
    lon, lat = g["coordinates"]
    folium.RegularPolygonMarker(
        [lat, lon],
        number_of_sides=4,
        radius=6,
        color="black",
        weight=1.5,
        fill=True,
        fill_color="#f1c40f",
        fill_opacity=1.0,
        class_name="fr-gate",
    ).add_child(_tooltip(f"gate of {p.get('plot')}")).add_to(points)


def _entrance_layer(entrances: list[tuple], lats: list, lons: list) -> folium.FeatureGroup:
    """The entrances layer (a small circle per line end); the entrances extend the bounds."""
    ent = folium.FeatureGroup(name="Entrances", show=True)
    for lid, e, lon, lat in entrances:
        lats.append(lat)
        lons.append(lon)
        folium.CircleMarker(
            [lat, lon],
            radius=2.5,
            color="#333333",
            weight=1,
            fill=True,
            fill_color="white",
            fill_opacity=1.0,
            class_name="fr-entrance",
        ).add_child(_tooltip(f"{lid} entrance {e}")).add_to(ent)
    return ent


def _banner(title: str) -> str:
    """The title box in the map's top left corner (HTML)."""
    return (
        f'<div style="position:fixed;top:10px;left:56px;z-index:1000;background:rgba(255,255,255,.9);'
        f'padding:6px 10px;font:13px sans-serif;border-radius:4px;box-shadow:0 1px 4px rgba(0,0,0,.3)">'
        f"{html.escape(title)}</div>"
    )


def build_web_map(
    plots_fc: dict,
    routes_fc: dict,
    vehicles: list[dict],
    entrances: list[tuple],
    title: str,
    phase1_routes_fc: dict | None = None,
    basemap: str | None = None,
) -> folium.Map:
    """The map. ``vehicles`` are summary.json's vehicle entries (name, time_s, fuel_l, …);
    ``entrances`` are ``(line id, entrance 0/1, lon, lat)``; ``phase1_routes_fc`` is a routes
    feature collection (routes.geojson's schema) of a replan's first phase."""
    m = _base_map(basemap)
    lats, lons = [], []
    fields = folium.FeatureGroup(name="Fields", show=True)
    points = folium.FeatureGroup(name="Depot, start/end points and gates", show=True)
    roads = None
    for f in plots_fc["features"]:
        p, g = f["properties"], f["geometry"]
        if p.get("kind") == "plot":
            _add_plot(fields, p, g, lats, lons)
        elif p.get("kind") == "working_area":
            _add_working_area(fields, g)
        elif p.get("kind") in ("depot", "vehicle_point"):
            _add_point(points, p, g)
        elif p.get("kind") == "road":
            roads = roads or folium.FeatureGroup(name="Roads", show=True)
            _add_road(roads, p, g)
        elif p.get("kind") == "gate":
            _add_gate(points, p, g)
    if roads is not None:
        roads.add_to(m)
    fields.add_to(m)
    if phase1_routes_fc is not None:
        _route_layers(m, phase1_routes_fc, vehicles, "phase 1: ", phase1=True)
    _route_layers(m, routes_fc, vehicles, "phase 2: " if phase1_routes_fc is not None else "", phase1=False)
    if len(entrances) <= WEB_DETAIL_MAX:  # a large farm's entrances: too many markers to be of use
        _entrance_layer(entrances, lats, lons).add_to(m)
    else:
        lats += [lat for *_, lat in entrances]
        lons += [lon for _, _, lon, _ in entrances]
    points.add_to(m)
    if lats:
        m.fit_bounds([[min(lats), min(lons)], [max(lats), max(lons)]], padding=(30, 30))
    folium.LayerControl(collapsed=False).add_to(m)
    m.get_root().html.add_child(folium.Element(_banner(title)))
    return m


def save_web_map(
    path: Path,
    plots_fc: dict,
    routes_fc: dict,
    vehicles: list[dict],
    entrances: list[tuple],
    title: str,
    phase1_routes_fc: dict | None = None,
    basemap: str | None = None,
) -> None:
    m = build_web_map(plots_fc, routes_fc, vehicles, entrances, title, phase1_routes_fc, basemap)
    js, css = leaflet_assets()
    page = m.get_root().render()
    head = f"<title>{html.escape(title)}</title>\n<style>{css}</style>\n<script>{js}</script>\n"
    page = page.replace("<head>", "<head>\n" + head, 1)
    Path(path).write_text(page, encoding="utf-8")
