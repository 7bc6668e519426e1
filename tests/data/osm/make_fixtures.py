"""Rebuild the OSM test fixtures (run from the repository root: python tests/data/osm/make_fixtures.py).

A small made-up road network around the test farm of tests/io/test_osm.py (local metres in
UTM 32N, as tests/conftest.py): ``farm.osm`` (OSM XML), ``farm.osm.pbf`` (the same as PBF,
written with pyosmium, which only this script needs: pip install osmium) and
``overpass.json`` (the same ways as an Overpass API answer in JSON). Not OpenStreetMap data.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE.parents[2]))

from tests.conftest import to_lonlat  # noqa: E402

# (tags, local metres): roads 5 m from the plots' edges (a verge); the first three a tractor may
# use, the last four not
WAYS = [
    ({"highway": "tertiary", "name": "Skovvej", "maxspeed": "60"}, [(-100, -5), (400, -5), (700, -5), (1200, -5)]),
    ({"highway": "track", "tracktype": "grade2"}, [(405, -5), (405, 350), (405, 1000)]),
    ({"highway": "residential", "maxspeed": "30 mph"}, [(1200, -5), (1200, 400)]),
    ({"highway": "service", "access": "private"}, [(1100, 320), (1200, 320)]),
    ({"highway": "motorway", "ref": "E45"}, [(-100, -300), (1200, -300)]),
    ({"highway": "track", "motor_vehicle": "no"}, [(550, -5), (550, 600)]),
    ({"highway": "footway"}, [(0, 350), (400, 350)]),
]


def main() -> None:
    nodes: dict = {}
    ways = []
    for k, (tags, pts) in enumerate(WAYS):
        refs = []
        for p in pts:
            nodes.setdefault(p, len(nodes) + 1)
            refs.append(nodes[p])
        ways.append((1000 + k, tags, refs))
    ll = dict(zip(nodes, to_lonlat(list(nodes))))
    xml = ['<?xml version="1.0" encoding="UTF-8"?>', '<osm version="0.6" generator="farmroute tests (made up)">']
    for p, nid in nodes.items():
        xml.append(f' <node id="{nid}" version="1" lat="{ll[p][1]:.7f}" lon="{ll[p][0]:.7f}"/>')
    for wid, tags, refs in ways:
        xml.append(f' <way id="{wid}" version="1">')
        xml += [f'  <nd ref="{r}"/>' for r in refs] + [f'  <tag k="{k}" v="{v}"/>' for k, v in tags.items()]
        xml.append(" </way>")
    xml.append("</osm>")
    (HERE / "farm.osm").write_text("\n".join(xml) + "\n")
    answer = {
        "version": 0.6,
        "generator": "Overpass API 0.7.62.1",
        "osm3s": {"timestamp_osm_base": "2026-12-01T00:00:00Z", "copyright": "made-up test data"},
        "elements": [{"type": "node", "id": nid, "lat": ll[p][1], "lon": ll[p][0]} for p, nid in nodes.items()]
        + [{"type": "way", "id": wid, "nodes": refs, "tags": tags} for wid, tags, refs in ways],
    }
    (HERE / "overpass.json").write_text(json.dumps(answer, indent=1) + "\n")
    import osmium

    pbf = HERE / "farm.osm.pbf"
    pbf.unlink(missing_ok=True)
    writer = osmium.SimpleWriter(str(pbf))

    class Copy(osmium.SimpleHandler):
        def node(self, n):
            writer.add_node(n)

        def way(self, w):
            writer.add_way(w)

    Copy().apply_file(str(HERE / "farm.osm"))
    writer.close()


if __name__ == "__main__":
    main()
