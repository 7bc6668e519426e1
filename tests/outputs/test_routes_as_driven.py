"""The written routes are the routes priced: every leg of routes.geojson, recomputed from the
written files alone (task_graph.json's tables, plots.geojson's outlines), is drawn as long as its
``length_m``, which is its table entry; turns run in the headland with arcs of the fleet's radius;
``simulate`` follows the drawn path."""

from __future__ import annotations

import json

import numpy as np
import pytest
import shapely
from pyproj import Transformer
from shapely.geometry import LineString, Point, shape

from farmroute.app.simulate import states_at
from farmroute.geometry.turns import KINDS
from tests.conftest import SAMPLES
from tests.geometry.test_turns import circumradii


def _plan(tmp_path_factory, sample: str, objective: str):
    from typer.testing import CliRunner

    from farmroute.cli import app

    out = tmp_path_factory.mktemp(sample) / "plan"
    args = ["plan", str(SAMPLES / sample / "fields.geojson"), str(SAMPLES / sample / "fleet.yaml")]
    r = CliRunner().invoke(
        app, [*args, "--objective", objective, "--solver", "ls", "--time-limit", "1", "-o", str(out)]
    )
    assert r.exit_code == 0, r.stderr
    return out


@pytest.fixture(scope="module", params=[("dk_farm", "distance"), ("synthetic", "time")])
def written(request, tmp_path_factory):
    out = _plan(tmp_path_factory, *request.param)
    return out, *(json.loads((out / n).read_text()) for n in ("task_graph.json", "routes.geojson", "plots.geojson"))


def test_every_leg_is_drawn_as_long_as_its_table_entry(written):
    _, tg, routes, _ = written
    tr = Transformer.from_crs(4326, tg["crs"], always_xy=True)
    line = {x["id"]: k for k, x in enumerate(tg["lines"])}
    veh = {v["name"]: k for k, v in enumerate(tg["vehicles"])}
    D, O, E = (np.asarray(tg[t]) for t in ("D", "O", "E"))
    per: dict = {}
    for f in routes["features"]:
        per.setdefault(f["properties"]["vehicle"], []).append(f)
    legs = 0
    for name, feats in per.items():
        feats.sort(key=lambda f: f["properties"]["seq"])
        k, prev = veh[name], None
        for n, f in enumerate(feats):
            p = f["properties"]
            ll = np.asarray(f["geometry"]["coordinates"], dtype=float)
            xy = np.column_stack(tr.transform(ll[:, 0], ll[:, 1]))
            drawn = float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())
            assert drawn == pytest.approx(p["length_m"], rel=0.01, abs=0.5), p
            if p["kind"] == "work":
                prev = (line[p["line"]], 1 - p["entrance"])
                assert p["length_m"] == pytest.approx(tg["lines"][prev[0]]["length_m"], abs=1e-3)
                continue
            nxt = feats[n + 1]["properties"] if n + 1 < len(feats) else None
            if prev is None:
                entry = O[k, line[nxt["line"]], nxt["entrance"]]
            elif nxt is None:
                entry = E[k, prev[0], prev[1]]
            else:
                entry = D[prev[0], line[nxt["line"]], prev[1], nxt["entrance"]]
            assert p["length_m"] == pytest.approx(entry, abs=1e-3), p
            legs += 1
    assert legs > 20


def test_turns_run_in_the_headland_with_arcs_of_the_turning_radius(written):
    _, tg, routes, plots = written
    tr = Transformer.from_crs(4326, tg["crs"], always_xy=True)
    radius = tg["turning_radius_m"]
    assert radius > 0

    def utm(geom):
        return shapely.transform(shape(geom), lambda c: np.column_stack(tr.transform(c[:, 0], c[:, 1])))

    outline = {
        f["properties"]["plot"]: utm(f["geometry"]) for f in plots["features"] if f["properties"]["kind"] == "plot"
    }
    working = {}
    for f in plots["features"]:
        if f["properties"]["kind"] == "working_area":
            working.setdefault(f["properties"]["plot"], []).append(utm(f["geometry"]).buffer(-0.6))
    plot_of = {x["id"]: x["plot"] for x in tg["lines"]}
    turns = [f for f in routes["features"] if f["properties"]["kind"] == "transfer" and f["properties"]["turn"]]
    assert len(turns) > 10
    for f in turns:
        p = f["properties"]
        assert p["turn"] in KINDS[1:]
        ll = np.asarray(f["geometry"]["coordinates"], dtype=float)
        xy = np.column_stack(tr.transform(ll[:, 0], ll[:, 1]))
        # the file's coordinates are rounded to ~1 cm: the curvature is sampled 1.5 m apart
        assert circumradii(_thinned(xy, 1.5)).min() >= radius * 0.95, p
        path, plot = LineString(xy), plot_of[p["to_line"]]
        assert outline[plot].buffer(0.6).covers(path), p
        assert not any(path.intersects(w) for w in working[plot]), p


def _thinned(xy: np.ndarray, step_m: float) -> np.ndarray:
    """The points of a path, from the first, each at least ``step_m`` from the one before."""
    keep = [0]
    for k in range(1, len(xy)):
        if np.linalg.norm(xy[k] - xy[keep[-1]]) >= step_m:
            keep.append(k)
    return xy[keep]


def test_simulate_follows_the_drawn_turn(written):
    out, tg, routes, _ = written
    tr = Transformer.from_crs(4326, tg["crs"], always_xy=True)
    f = next(f for f in routes["features"] if f["properties"]["kind"] == "transfer" and f["properties"]["turn"])
    p = f["properties"]
    snap = states_at(out, f"{(p['start_s'] + p['end_s']) / 2:.3f}s")
    row = next(r for r in snap.vehicles if r["vehicle"] == p["vehicle"])
    assert row["status"] == "transfer"
    ll = np.asarray(f["geometry"]["coordinates"], dtype=float)
    xy = np.column_stack(tr.transform(ll[:, 0], ll[:, 1]))
    at = Point(tr.transform(*row["lonlat"]))
    assert LineString(xy).distance(at) < 0.05  # on the drawn turn
    assert LineString(xy[[0, -1]]).distance(at) > 1.0  # not on a straight connector


def test_no_round_starts_before_the_last_line_of_its_plot_ends(written):
    """headland: last, from routes.geojson's times alone."""
    _, tg, routes, _ = written
    assert tg["headland"] == "last"
    ends: dict = {}
    starts: dict = {}
    for f in routes["features"]:
        p = f["properties"]
        if p["kind"] != "work":
            continue
        if p["task"] == "line":
            ends[p["plot"]] = max(ends.get(p["plot"], 0.0), p["end_s"])
        else:
            starts[p["plot"]] = min(starts.get(p["plot"], np.inf), p["start_s"])
    assert starts
    for plot, t in starts.items():
        assert t >= ends.get(plot, 0.0) - 1e-3, plot


MIN_COVERAGE = 0.97  # of a plot at least 4 working widths across
MAX_OVERLAP = (
    0.25  # share of the covered area worked twice: lines lengthened to their swath at a slanted edge overlap the rounds
)


def test_lines_and_rounds_cover_every_plot(written):
    """The union of every worked pass buffered by w/2 (flat ends) covers at least 97% of every plot
    at least 4 w across, overlaps itself by at most 25%, and stays inside its plot and outside holes."""
    _, tg, routes, plots = written
    tr = Transformer.from_crs(4326, tg["crs"], always_xy=True)
    w = tg["working_width_m"]

    def utm(geom):
        return shapely.transform(shape(geom), lambda c: np.column_stack(tr.transform(c[:, 0], c[:, 1])))

    outline = {
        f["properties"]["plot"]: utm(f["geometry"]) for f in plots["features"] if f["properties"]["kind"] == "plot"
    }
    swaths: dict = {}
    for f in routes["features"]:
        if f["properties"]["kind"] == "work":
            swaths.setdefault(f["properties"]["plot"], []).append(utm(f["geometry"]).buffer(w / 2, cap_style="flat"))
    checked = 0
    for plot, poly in outline.items():
        across = 2 * shapely.maximum_inscribed_circle(poly).length
        if plot not in swaths:
            assert across < w, plot  # only a plot narrower than one working width is left out
            continue
        union = shapely.union_all(swaths[plot])
        assert union.difference(poly.buffer(0.05)).area <= 1e-3 * poly.area, plot  # inside, not on holes
        overlap = sum(s.area for s in swaths[plot]) / union.area - 1
        assert overlap <= MAX_OVERLAP, (plot, overlap)
        if across >= 4 * w:
            assert union.intersection(poly).area >= MIN_COVERAGE * poly.area, (plot, union.area / poly.area)
            checked += 1
    assert checked >= 3
