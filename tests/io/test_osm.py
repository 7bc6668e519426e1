"""OpenStreetMap roads (issue 18): reading OSM XML and PBF, fetching from Overpass (a server on
the loopback address), the classes and access tags a tractor may use, ``farmroute roads``, and
plans on those roads checked against the OSM ways themselves."""

from __future__ import annotations

import json
import threading
import xml.etree.ElementTree as ET
from http.server import BaseHTTPRequestHandler, HTTPServer
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, box
from typer.testing import CliRunner

from farmroute.cli import app
from farmroute.io.osm import access_verdict, farm_area, parse_maxspeed_kmh, read_osm_file, road_class, select_roads
from tests.conftest import ORIGIN, to_local, to_lonlat, write_field, write_fleet

DATA = Path(__file__).resolve().parents[1] / "data" / "osm"
PLOTS = {"A": box(0, 0, 400, 300), "B": box(700, 0, 1100, 300), "C": box(0, 700, 400, 1000)}
DEPOT = (-100, -5)
KEPT = {"1000": "tertiary", "1001": "track", "1002": "residential"}  # the ways a tractor may use


def osm_ways(path: Path) -> dict:
    """The fixture's ways straight from its XML (independent of GDAL): id -> (tags, local line)."""
    root = ET.parse(path).getroot()
    nodes = {n.get("id"): (float(n.get("lon")), float(n.get("lat"))) for n in root.iter("node")}
    out = {}
    for w in root.iter("way"):
        tags = {t.get("k"): t.get("v") for t in w.iter("tag")}
        out[w.get("id")] = (tags, LineString(to_local([nodes[nd.get("ref")] for nd in w.iter("nd")])))
    return out


@pytest.fixture
def farm(tmp_path):
    return write_field(tmp_path / "fields.geojson", PLOTS, depot=DEPOT), write_fleet(tmp_path / "fleet.yaml", width=12)


def test_maxspeed_values():
    assert parse_maxspeed_kmh("50") == 50.0
    assert parse_maxspeed_kmh("30 mph") == pytest.approx(48.28, abs=0.01)
    assert parse_maxspeed_kmh("50;30") == 30.0
    assert parse_maxspeed_kmh("80 km/h") == 80.0
    for v in ("DK:rural", "none", "walk", "", None, float("nan"), "0"):
        assert parse_maxspeed_kmh(v) is None


def test_access_the_most_specific_key_decides():
    assert access_verdict({}) == (True, None)
    assert access_verdict({"access": "no"}) == (False, "no")
    assert access_verdict({"access": "no", "agricultural": "yes"}) == (True, "yes")
    assert access_verdict({"motor_vehicle": "no", "vehicle": "yes"}) == (False, "no")
    assert access_verdict({"access": "private"}) == (False, "private")
    assert access_verdict({"access": "private"}, keep_private=True) == (True, "private")
    assert access_verdict({"access": "destination"}) == (True, "destination")
    assert access_verdict({"motor_vehicle": "forestry"}) == (False, "forestry")
    assert [road_class(h) for h in ("track", "tertiary_link", "motorway", "trunk", "footway", None)] == [
        "track",
        "tertiary",
        None,
        None,
        None,
        None,
    ]


@pytest.mark.parametrize("name", ["farm.osm", "farm.osm.pbf"])
def test_osm_xml_and_pbf_give_the_drivable_ways(name):
    area = farm_area([shapely.Polygon(np.array(to_lonlat_box(p))) for p in PLOTS.values()], 1500.0)
    roads, dropped = select_roads(read_osm_file(DATA / name, area), area, keep_private=False)
    assert {r.osm_id: r.highway for r in roads} == KEPT
    assert dropped == {"highway=motorway": 1, "highway=footway": 1, "access private": 1, "access no": 1}
    by_id = {r.osm_id: r for r in roads}
    assert by_id["1000"].name == "Skovvej" and by_id["1000"].maxspeed_kmh == 60.0
    assert by_id["1002"].maxspeed_kmh == pytest.approx(48.28, abs=0.01)
    assert by_id["1001"].maxspeed_kmh is None
    truth = osm_ways(DATA / "farm.osm")
    for r in roads:  # the geometry is the way's own
        assert to_local_line(r.line).hausdorff_distance(truth[r.osm_id][1]) < 0.01
    roads, _ = select_roads(read_osm_file(DATA / name, area), area, keep_private=True)
    assert {r.osm_id for r in roads} == set(KEPT) | {"1003"}


def to_lonlat_box(p):
    return to_lonlat(np.asarray(p.exterior.coords))


def to_local_line(line):
    return LineString(to_local(np.asarray(line.coords)))


class _Overpass(BaseHTTPRequestHandler):
    answer = b""
    posts: list = []

    def do_POST(self):  # noqa: N802 - http.server's name
        body = self.rfile.read(int(self.headers.get("Content-Length", 0)))
        type(self).posts.append((self.path, body))
        self.send_response(200)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(self.answer)))
        self.end_headers()
        self.wfile.write(self.answer)

    def log_message(self, *args):
        pass


@pytest.fixture
def overpass(monkeypatch, tmp_path):
    _Overpass.answer = (DATA / "overpass.json").read_bytes()
    _Overpass.posts = []
    server = HTTPServer(("127.0.0.1", 0), _Overpass)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    monkeypatch.setenv("FARMROUTE_OVERPASS_URL", f"http://127.0.0.1:{server.server_port}/api")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    yield _Overpass
    server.shutdown()


def test_roads_from_overpass_are_fetched_once_and_cached(farm, overpass, tmp_path):
    field, _ = farm
    out = tmp_path / "roads.geojson"
    r = CliRunner().invoke(app, ["roads", str(field), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert len(overpass.posts) == 1 and overpass.posts[0][0] == "/api/interpreter"
    assert b"highway" in overpass.posts[0][1] and b"poly" in overpass.posts[0][1]
    doc = json.loads(out.read_text())
    assert "OpenStreetMap contributors" in doc["attribution"] and doc["license"].startswith("ODbL")
    assert {f["properties"]["osm_id"]: f["properties"]["highway"] for f in doc["features"]} == KEPT
    assert all(f["properties"]["role"] == "road" for f in doc["features"])
    assert list((tmp_path / "cache" / "farmroute" / "overpass").iterdir())  # the answer is cached
    r = CliRunner().invoke(app, ["roads", str(field), "--out", str(out), "--force"])
    assert r.exit_code == 0, r.output
    assert len(overpass.posts) == 1  # the second run read the cache


def test_roads_command_refuses_bad_input_and_writes_nothing(farm, tmp_path):
    field, _ = farm
    out = tmp_path / "roads.geojson"
    bad = tmp_path / "roads.txt"
    bad.write_text("not osm")
    r = CliRunner().invoke(app, ["roads", str(field), "--from", str(bad), "--out", str(out)])
    assert r.exit_code == 2 and "--from" in r.output and not out.exists()
    broken = tmp_path / "broken.osm"
    broken.write_text("<osm><way")
    r = CliRunner().invoke(app, ["roads", str(field), "--from", str(broken), "--out", str(out)])
    assert r.exit_code == 2 and "broken.osm" in r.output and not out.exists()
    far = write_field(tmp_path / "far.geojson", {"F": box(50_000, 50_000, 50_400, 50_300)})
    r = CliRunner().invoke(app, ["roads", str(far), "--from", str(DATA / "farm.osm"), "--out", str(out)])
    assert r.exit_code == 2 and "no road a tractor may use" in r.output and not out.exists()
    r = CliRunner().invoke(app, ["roads", str(field), "--from", str(DATA / "farm.osm"), "--out", str(out)])
    assert r.exit_code == 0, r.output
    before = out.read_bytes()
    r = CliRunner().invoke(app, ["roads", str(field), "--from", str(DATA / "farm.osm"), "--out", str(out)])
    assert r.exit_code == 2 and "--force" in r.output and out.read_bytes() == before


def transfer_legs(routes: dict) -> list[LineString]:
    return [
        LineString(to_local(f["geometry"]["coordinates"]))
        for f in routes["features"]
        if f["properties"].get("kind") == "transfer" and len(f["geometry"]["coordinates"]) >= 2
    ]


@pytest.mark.parametrize("roads", ["farm.osm", "farm.osm.pbf", "geojson"])
def test_a_plan_on_osm_roads_drives_on_them_or_inside_plots(farm, tmp_path, roads):
    field, fleet = farm
    given = DATA / roads
    if roads == "geojson":
        given = tmp_path / "roads.geojson"
        r = CliRunner().invoke(app, ["roads", str(field), "--from", str(DATA / "farm.osm"), "--out", str(given)])
        assert r.exit_code == 0, r.output
    out = tmp_path / "plan"
    r = CliRunner().invoke(
        app, ["plan", str(field), str(fleet), "-o", str(out), "--roads", str(given), "-s", "ls", "--time-limit", "1"]
    )
    assert r.exit_code == 0, r.output
    truth = osm_ways(DATA / "farm.osm")
    drivable = [line for wid, (_, line) in truth.items() if wid in KEPT]
    cover = shapely.union_all([p for p in PLOTS.values()] + [w.buffer(2.0) for w in drivable])
    legs = transfer_legs(json.loads((out / "routes.geojson").read_text()))
    total = sum(g.length for g in legs)
    on = sum(g.intersection(cover).length for g in legs)
    assert total > 1000 and on / total >= 0.99, (on, total)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["cross_country"]["beyond_limit_m"] == 0
    assert summary["inputs"]["roads"] and summary["inputs"]["roads_sha256"]
    # the plan's own measure agrees with the check above
    assert summary["cross_country"]["cross_country_m"] == pytest.approx(total - on, abs=0.02 * total)


def test_without_roads_the_plan_warns_and_no_free_travel_refuses(farm, tmp_path):
    field, fleet = farm
    out = tmp_path / "plan"
    r = CliRunner().invoke(app, ["plan", str(field), str(fleet), "-o", str(out), "-s", "greedy"])
    assert r.exit_code == 0, r.output
    text = " ".join(r.stderr.split())
    assert "drives cross-country" in text and "--no-free-travel" in text and "C" in text
    cc = json.loads((out / "summary.json").read_text())["cross_country"]
    # C lies 400 m from A (and farther from B): every route to C drives at least 400 m cross-country
    assert cc["beyond_limit_m"] >= 2 * 400 - 1 and any("C" in s["between"] for s in cc["beyond_limit"])
    # independently, from routes.geojson: the legs outside every plot
    legs = transfer_legs(json.loads((out / "routes.geojson").read_text()))
    outside = sum(g.difference(shapely.union_all(list(PLOTS.values()))).length for g in legs)
    assert cc["cross_country_m"] == pytest.approx(outside, rel=1e-3, abs=1.0)
    out2 = tmp_path / "refused"
    r = CliRunner().invoke(app, ["plan", str(field), str(fleet), "-o", str(out2), "--no-free-travel"])
    text = " ".join(r.stderr.split())
    assert r.exit_code == 2 and "cannot be reached" in text and "C" in text and "farmroute roads" in text
    assert not out2.exists()
    # with the roads, the same refusal plans: every plot is on a road
    r = CliRunner().invoke(
        app,
        ["plan", str(field), str(fleet), "-o", str(out2), "--no-free-travel", "--roads", str(DATA / "farm.osm")],
    )
    assert r.exit_code == 0, r.output


def test_roads_reach_every_plot_so_no_cross_country_link_is_made(farm, tmp_path):
    from farmroute.geometry.network import EDGE_FREE
    from farmroute.problem.build import build_problem

    field, fleet = farm
    net = build_problem(field, fleet, roads=DATA / "farm.osm").model.network
    assert not (net.edge_kind == EDGE_FREE).any()
    assert sorted({h for h in net.chain_highway if h is not None}) == ["residential", "tertiary", "track"]


def test_field_file_road_classes(tmp_path):
    from farmroute.errors import InputError
    from farmroute.io.fields import read_field_file

    feats = json.loads(
        write_field(tmp_path / "f.geojson", {"A": PLOTS["A"]}, roads=[LineString([(0, -15), (400, -15)])]).read_text()
    )
    feats["features"][1]["properties"].update({"highway": "Tertiary", "maxspeed": "50"})
    p = tmp_path / "g.geojson"
    p.write_text(json.dumps(feats))
    (road,) = read_field_file(p).roads
    assert road.highway == "tertiary" and road.maxspeed_kmh == 50.0
    feats["features"][1]["properties"].update({"highway": "motorway"})
    p.write_text(json.dumps(feats))
    with pytest.raises(InputError, match="motorway"):
        read_field_file(p)


def with_gates(field: Path, gates_xy: list) -> Path:
    doc = json.loads(field.read_text())
    for xy in gates_xy:
        geom = {"type": "Point", "coordinates": to_lonlat([xy])[0]}
        doc["features"].append({"type": "Feature", "properties": {"role": "gate"}, "geometry": geom})
    field.write_text(json.dumps(doc))
    return field


def crossings(legs: list[LineString], plot) -> np.ndarray:
    """Where the legs cross the plot's boundary (local metres)."""
    pts = [shapely.get_coordinates(g.intersection(plot.boundary)) for g in legs]
    return np.vstack([p for p in pts if len(p)] or [np.zeros((0, 2))])


@pytest.mark.parametrize("rounds", ["skip", "last"])
@pytest.mark.parametrize("roads", [True, False])
def test_a_plot_with_a_gate_is_entered_and_left_only_there(farm, tmp_path, roads, rounds):
    # with headland rounds too: their entry points join the plot inside it, never a road
    field, _ = farm
    fleet = write_fleet(tmp_path / "fleet-rounds.yaml", width=12, mode=rounds)
    gate = (400.0, 850.0)  # on C's east edge, beside the track
    with_gates(field, [gate])
    out = tmp_path / "plan"
    args = ["plan", str(field), str(fleet), "-o", str(out), "-s", "greedy"]
    r = CliRunner().invoke(app, args + (["--roads", str(DATA / "farm.osm")] if roads else []))
    assert r.exit_code == 0, r.stderr
    legs = transfer_legs(json.loads((out / "routes.geojson").read_text()))
    at = crossings(legs, PLOTS["C"])
    assert len(at) >= 2  # C is worked: driven in and out
    assert np.abs(at - np.array(gate)).max() < 1.0, at  # only at the gate
    if roads:
        truth = osm_ways(DATA / "farm.osm")
        cover = shapely.union_all(list(PLOTS.values()) + [truth[w][1].buffer(2.0) for w in KEPT])
        total = sum(g.length for g in legs)
        assert sum(g.intersection(cover).length for g in legs) / total >= 0.99
    # the other plots have no gate: crossed where the network meets them
    assert len(crossings(legs, PLOTS["A"])) >= 2
    # plots.geojson (and so map.html) carries the gate, and with roads the roads by class
    kinds = [f["properties"] for f in json.loads((out / "plots.geojson").read_text())["features"]]
    assert [k["plot"] for k in kinds if k["kind"] == "gate"] == ["C"]
    html = (out / "map.html").read_text()
    assert "fr-gate" in html
    if roads:
        assert {k["highway"] for k in kinds if k["kind"] == "road"} == {"tertiary", "track", "residential"}
        assert "fr-road" in html


def test_a_gate_far_from_every_plot_is_refused(farm, tmp_path):
    field, fleet = farm
    with_gates(field, [(550.0, 500.0)])
    out = tmp_path / "plan"
    r = CliRunner().invoke(app, ["plan", str(field), str(fleet), "-o", str(out)])
    text = " ".join(r.stderr.split())
    assert r.exit_code == 2 and "gate at" in text and "boundary" in text and not out.exists()


def test_replan_keeps_the_plans_roads(farm, tmp_path):
    field, fleet = farm
    roads = tmp_path / "roads.osm"
    roads.write_bytes((DATA / "farm.osm").read_bytes())
    plan = tmp_path / "plan"
    r = CliRunner().invoke(
        app, ["plan", str(field), str(fleet), "-o", str(plan), "-s", "greedy", "--roads", str(roads)]
    )
    assert r.exit_code == 0, r.stderr
    out = tmp_path / "replan"
    r = CliRunner().invoke(app, ["replan", str(plan), "--at", "50%", "--remove-vehicle", "T1", "-o", str(out)])
    assert r.exit_code == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert (out / summary["inputs"]["roads"]).resolve() == roads.resolve()
    assert summary["cross_country"]["beyond_limit_m"] == 0
    report = json.loads((out / "replan.json").read_text())
    assert (out / report["inputs"]["roads"]).resolve() == roads.resolve()
    truth = osm_ways(DATA / "farm.osm")
    cover = shapely.union_all(list(PLOTS.values()) + [truth[w][1].buffer(2.0) for w in KEPT])
    legs = transfer_legs(json.loads((out / "routes.geojson").read_text()))
    assert sum(g.intersection(cover).length for g in legs) / sum(g.length for g in legs) >= 0.99
    # without the roads file the replan is refused with the file named
    roads.unlink()
    r = CliRunner().invoke(app, ["replan", str(plan), "--at", "50%", "-o", str(tmp_path / "r2")])
    assert r.exit_code == 2 and "roads file" in " ".join(r.stderr.split()) and not (tmp_path / "r2").exists()


def test_overpass_offline_is_one_clear_message(farm, tmp_path, monkeypatch):
    field, _ = farm
    monkeypatch.setenv("FARMROUTE_OVERPASS_URL", "http://overpass.invalid/api")  # .invalid never resolves
    out = tmp_path / "roads.geojson"
    r = CliRunner().invoke(app, ["roads", str(field), "--out", str(out)])
    text = " ".join(r.stderr.split())
    assert r.exit_code == 2 and "does not resolve" in text and "--from FILE" in text and not out.exists()
    assert "Traceback" not in r.output + r.stderr


def test_no_free_travel_names_only_the_plots_out_of_reach(farm, tmp_path):
    # A and B are 300 m apart (a 324 m drive between their rings), C 400 m from A: with a 350 m
    # limit only C is out of reach
    field, _ = farm
    import yaml

    fleet = write_fleet(tmp_path / "fleet350.yaml", width=12)
    doc = yaml.safe_load(fleet.read_text())
    doc["operation"]["free_travel_max_m"] = 350
    fleet.write_text(yaml.safe_dump(doc))
    r = CliRunner().invoke(app, ["lines", str(field), str(fleet), "-o", str(tmp_path / "l"), "--no-free-travel"])
    text = " ".join(r.stderr.split())
    assert r.exit_code == 2 and "plot(s) C cannot be reached" in text and "350 m" in text


def test_compare_reports_each_solvers_cross_country(farm, tmp_path):
    field, fleet = farm
    out = tmp_path / "cmp"
    args = ["compare", str(field), str(fleet), "--solvers", "greedy,ls", "--time-limit", "1", "-o", str(out)]
    r = CliRunner().invoke(app, args + ["--roads", str(DATA / "farm.osm")])
    assert r.exit_code == 0, r.stderr
    doc = json.loads((out / "compare.json").read_text())
    assert [s["cross_country"]["beyond_limit_m"] for s in doc["solvers"]] == [0, 0]
    r = CliRunner().invoke(app, args + ["--force"])
    doc = json.loads((out / "compare.json").read_text())
    assert all(s["cross_country"]["beyond_limit_m"] >= 800 for s in doc["solvers"])  # C is 400 m away


def test_a_road_piece_that_leads_nowhere_needed_is_not_joined(tmp_path):
    from farmroute.geometry.network import EDGE_FREE
    from farmroute.problem.build import build_problem

    stray = LineString([(2000, 2000), (2300, 2000)])  # 1.6 km from every plot, no plot on it
    field = write_field(tmp_path / "f.geojson", PLOTS, roads=[stray], depot=DEPOT)
    net = build_problem(field, write_fleet(tmp_path / "fl.yaml", width=12), roads=DATA / "farm.osm").model.network
    assert not (net.edge_kind == EDGE_FREE).any()


def _net(tmp_path, plots, roads, depot, gates=(), mode="skip"):
    from farmroute.problem.build import build_problem

    field = write_field(tmp_path / "f.geojson", plots, roads=roads, depot=depot)
    if gates:
        with_gates(field, list(gates))
    p = build_problem(field, write_fleet(tmp_path / "fl.yaml", width=12, mode=mode))
    return p, p.model.network


def test_a_junction_of_two_road_classes_is_a_node_of_both(tmp_path):
    # a tertiary road with a track leaving it at x = 500: the plot by the track's far end is
    # reached along the road and the track, no cross-country link
    from farmroute.geometry.network import EDGE_FREE

    field = write_field(tmp_path / "f.geojson", {"P": box(520, 600, 900, 900)}, depot=(0, -5))
    doc = json.loads(field.read_text())
    for line, cls in (([(0, -5), (1000, -5)], "tertiary"), ([(500, -5), (500, 800)], "track")):
        geom = {"type": "LineString", "coordinates": to_lonlat(line)}
        doc["features"].append({"type": "Feature", "properties": {"role": "road", "highway": cls}, "geometry": geom})
    field.write_text(json.dumps(doc))
    from farmroute.problem.build import build_problem

    p = build_problem(field, write_fleet(tmp_path / "fl.yaml", width=12))
    net = p.model.network
    assert not (net.edge_kind == EDGE_FREE).any()
    # depot -> junction -> up the track: no transfer is longer than the road to the plot's far corner
    assert float(np.asarray(p.graph.O).max()) < 500 + 805 + 400 + 300 + 50


def test_a_plot_off_a_long_straight_road_is_joined_by_a_short_link(tmp_path):
    from farmroute.geometry.network import EDGE_FREE

    p, net = _net(tmp_path, {"P": box(900, 60, 1100, 260)}, [LineString([(0, -5), (2000, -5)])], (0, -5))
    links = np.flatnonzero(net.edge_kind == EDGE_FREE)
    assert len(links) == 1 and net.edge_length_m[links[0]] < 60 + 25  # the ring is 6 m in, anchors 25 m apart
    assert (
        float(np.asarray(p.graph.O).min()) < 1300
    )  # along the road to x = 900 and up (a link to the road's end: > 2,000)


def test_a_gated_plot_worked_in_rounds_only_is_entered_at_its_gate(tmp_path):
    small = box(100, 10, 140, 50)  # smaller than its headland: rounds and a core line only
    plots = {"S": small, "A": box(300, 10, 700, 310)}
    gate = (100.0, 35.0)  # on S's west side, away from the road along its south side
    p, net = _net(tmp_path, plots, [LineString([(0, 5), (800, 5)])], (0, 5), gates=[gate], mode="last")
    assert not p.model.active_plots[0].has_lines
    from farmroute.plan.timeline import build_timeline
    from farmroute.solvers import solve
    from farmroute.solvers.stop import MaxRuntime

    tl = build_timeline(p.graph, solve(p.graph, "distance", MaxRuntime(0.5), seed=0, solver="greedy").plan)
    legs = [
        LineString(s.xy - np.asarray(ORIGIN))
        for segs in tl.segments
        for s in segs
        if s.kind != "work" and s.length_m > 0
    ]
    at = crossings(legs, small)
    assert len(at) >= 2 and np.abs(at - np.array(gate)).max() < 1.0, at


def test_a_cross_country_link_does_not_cut_through_a_gated_plot(tmp_path):
    # F (no road) lies north of gated G (on the road), half beyond G's west fence: the shortest
    # straight link (from F's south-east corner straight down through G) is refused, the one
    # west of G is made
    plots = {"G": box(0, 10, 400, 300), "F": box(-100, 340, 100, 500)}
    p, net = _net(tmp_path, plots, [LineString([(-300, 5), (450, 5)])], (-300, 5), gates=[(0.0, 150.0)])
    from farmroute.geometry.network import EDGE_FREE

    assert np.isfinite(np.asarray(p.graph.O)).all()
    assert (net.edge_kind == EDGE_FREE).any()

    fence = shapely.LinearRing(np.asarray(plots["G"].exterior.coords) + np.asarray(ORIGIN))
    gate = shapely.Point(np.asarray((0.0, 150.0)) + np.asarray(ORIGIN))
    for e in np.flatnonzero(net.edge_kind == EDGE_FREE):
        seg = LineString(net.node_xy[[net.edge_u[e], net.edge_v[e]]])
        hits = shapely.get_coordinates(seg.intersection(fence))
        assert all(shapely.Point(h).distance(gate) < 1.0 for h in hits), hits


def test_a_plot_that_only_a_link_over_a_gated_plot_would_join_is_refused_by_name(tmp_path):
    from farmroute.errors import InputError

    plots = {"G": box(0, 10, 400, 300), "F": box(100, 340, 300, 500)}  # F right behind G
    with pytest.raises(InputError, match=r"plot\(s\) F cannot be reached.*gates"):
        _net(tmp_path, plots, [LineString([(-50, 5), (450, 5)])], (-50, 5), gates=[(0.0, 150.0)])
