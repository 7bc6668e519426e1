"""Rebuild the bundled samples (run from the repository root: python samples/build_samples.py DATA_DIR).

- dk_farm/: the northern cluster of the Danish 20-field farm (real boundaries, CC0) with a depot,
  and a neighbouring field of the same farm (added_fields.geojson) to add while replanning.
- synthetic/: a small farm with farm roads along the plot borders, a concave plot and a pond.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from pyproj import Transformer

HERE = Path(__file__).parent
CLUSTER = ["F02", "F03", "F04", "F05", "F06", "F07", "F15"]
ADDED = ["F19"]  # the nearest field of the same farm outside the cluster (23 ha, ~1.5 km south-west)
DK_DEPOT = [9.934, 56.9962]  # a farm yard south of F02, outside every plot


def dk_farm(data_dir: Path) -> None:
    src = json.loads((data_dir / "dk_farm_b_20_fields.geojson").read_text())
    feats = [f for f in src["features"] if f["properties"]["field_id"] in CLUSTER]
    feats.append({"type": "Feature", "properties": {"role": "depot", "name": "yard"},
                  "geometry": {"type": "Point", "coordinates": DK_DEPOT}})
    doc = {"type": "FeatureCollection", "attribution": src.get("attribution"), "features": feats}
    (HERE / "dk_farm" / "fields.geojson").write_text(json.dumps(doc, indent=1, ensure_ascii=False) + "\n")
    added = {"type": "FeatureCollection", "attribution": src.get("attribution"),
             "features": [f for f in src["features"] if f["properties"]["field_id"] in ADDED]}
    (HERE / "dk_farm" / "added_fields.geojson").write_text(json.dumps(added, indent=1, ensure_ascii=False) + "\n")


def synthetic() -> None:
    to_ll = Transformer.from_crs(32632, 4326, always_xy=True)
    x0, y0 = 560000.0, 6310000.0

    def ll(points):
        a = np.asarray(points, dtype=float)
        lon, lat = to_ll.transform(a[:, 0] + x0, a[:, 1] + y0)
        return [[round(float(x), 7), round(float(y), 7)] for x, y in zip(lon, lat)]

    t = np.linspace(0, 2 * np.pi, 25)[:-1]
    pond = np.column_stack([200 + 35 * np.cos(t), 150 + 25 * np.sin(t)])[::-1]  # clockwise hole
    plots = {
        "A": [ll([(0, 0), (400, 0), (400, 300), (0, 300), (0, 0)]), ll(np.vstack([pond, pond[:1]]))],
        "B": [ll([(420, 0), (820, 0), (820, 150), (620, 150), (620, 300), (420, 300), (420, 0)])],
        "C": [ll([(0, 320), (400, 320), (380, 560), (20, 540), (0, 320)])],
    }
    feats = [{"type": "Feature", "properties": {"field_id": k}, "geometry": {"type": "Polygon", "coordinates": v}}
             for k, v in plots.items()]
    roads = [[(-60, 310), (830, 310)], [(410, -10), (410, 570)]]
    for r in roads:
        feats.append({"type": "Feature", "properties": {"role": "road"},
                      "geometry": {"type": "LineString", "coordinates": ll(r)}})
    feats.append({"type": "Feature", "properties": {"role": "depot", "name": "yard"},
                  "geometry": {"type": "Point", "coordinates": ll([(-60, 310)])[0]}})
    doc = {"type": "FeatureCollection", "features": feats}
    (HERE / "synthetic" / "fields.geojson").write_text(json.dumps(doc, indent=1) + "\n")


# Roads for the dk_farm sample, drawn for farmroute (NOT OpenStreetMap data; not surveyed): a
# tertiary road between the fields past the yard, two tracks to the fields, and two ways a
# tractor may not use (a motorway, a private track) so that `farmroute roads` has something to
# leave out. UTM 32N metres; written as OSM XML like an extract from an OSM server.
DK_WAYS = [
    ({"highway": "tertiary", "name": "Markvej", "maxspeed": "60"}, [(555700, 6317362), (556743, 6317362),
                                                                     (557350, 6317420), (558100, 6317470)]),
    ({"highway": "track", "tracktype": "grade2"}, [(557350, 6317420), (557360, 6317700), (557380, 6317960)]),
    ({"highway": "track"}, [(556250, 6317362), (556240, 6317560), (556250, 6317720)]),
    ({"highway": "service"}, [(556743, 6317351), (556743, 6317362)]),
    ({"highway": "motorway", "ref": "E45"}, [(555700, 6316950), (558100, 6316990)]),
    ({"highway": "track", "access": "private"}, [(557800, 6317470), (557900, 6317560)]),
]


def dk_roads() -> None:
    to_ll = Transformer.from_crs(32632, 4326, always_xy=True)
    nodes: dict = {}
    ways = []
    for k, (tags, pts) in enumerate(DK_WAYS):
        refs = []
        for x, y in pts:
            if (x, y) not in nodes:
                nodes[(x, y)] = len(nodes) + 1
            refs.append(nodes[(x, y)])
        ways.append((100 + k, tags, refs))
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           '<osm version="0.6" generator="farmroute samples/build_samples.py (drawn, not OpenStreetMap data)">']
    for (x, y), nid in nodes.items():
        lon, lat = to_ll.transform(x, y)
        out.append(f' <node id="{nid}" version="1" lat="{lat:.7f}" lon="{lon:.7f}"/>')
    for wid, tags, refs in ways:
        out.append(f' <way id="{wid}" version="1">')
        out += [f'  <nd ref="{r}"/>' for r in refs]
        out += [f'  <tag k="{k}" v="{v}"/>' for k, v in tags.items()]
        out.append(" </way>")
    out.append("</osm>")
    (HERE / "dk_farm" / "roads.osm").write_text("\n".join(out) + "\n")


if __name__ == "__main__":
    data = Path(sys.argv[1]) if len(sys.argv) > 1 else HERE.parent.parent / "shared" / "data"
    if not (data / "dk_farm_b_20_fields.geojson").exists():
        sys.exit(f"usage: python samples/build_samples.py DATA_DIR (no dk_farm_b_20_fields.geojson in {data})")
    dk_farm(data)
    dk_roads()
    synthetic()
