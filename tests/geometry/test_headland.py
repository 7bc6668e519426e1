"""Headland rounds against exact geometry: rectangles, a hole, a neck, small and narrow plots."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Point, Polygon, box

from farmroute.geometry.headland import NARROW, headland_rounds
from farmroute.problem.build import build_problem
from tests.conftest import to_local, write_field, write_fleet


def _length(xy) -> float:
    return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())


def test_rounds_of_a_rectangle_are_its_offsets_entered_nearest_the_depot():
    r = headland_rounds(box(0, 0, 400, 300), 24.0, 12.0, True, (200.0, -40.0))
    assert r.number == (1, 2) and r.left_out is None and r.cores == ()
    assert [_length(x) for x in r.rings] == pytest.approx([2 * (388 + 288), 2 * (364 + 264)])  # at 6 m and 18 m
    for ring, off in zip(r.rings, (6.0, 18.0)):
        assert np.allclose(ring[0], ring[-1]) and np.allclose(ring[0], (200.0, off))  # nearest the depot
        assert shapely.LinearRing(ring).is_ccw  # entrance 0: anticlockwise
        assert box(0, 0, 400, 300).exterior.distance(LineString(ring)) == pytest.approx(off)


def test_a_headland_of_one_and_a_half_widths_takes_two_rounds():
    assert headland_rounds(box(0, 0, 400, 300), 18.0, 12.0, True, (0.0, 0.0)).number == (1, 2)


def test_rounds_go_round_holes_and_split_at_a_neck():
    hole = box(150, 100, 250, 200)
    plot = box(0, 0, 400, 300).difference(hole)
    r = headland_rounds(plot, 24.0, 12.0, True, (200.0, -40.0))
    assert r.number == (1, 1, 2, 2)
    for ring, n in zip(r.rings, r.number):
        line = LineString(ring)
        assert plot.buffer(1e-6).covers(line)
        assert hole.distance(line) >= (n - 0.5) * 12.0 - 0.05  # round n: (n - 1/2) w off the hole (chords)
    # two squares joined by a 30 m neck: the first round (6 m in) goes through, the second splits
    neck = shapely.union_all([box(0, 0, 100, 100), box(100, 35, 160, 65), box(160, 0, 260, 100)])
    r = headland_rounds(neck, 24.0, 12.0, True, (0.0, 0.0))
    assert r.number == (1, 2, 2)


def test_small_plots_are_worked_in_concentric_rounds_down_to_a_core_line():
    r = headland_rounds(box(0, 0, 60, 40), 24.0, 12.0, False, (0.0, 0.0))
    assert r.number == (1,) and _length(r.rings[0]) == pytest.approx(2 * (48 + 28))
    assert len(r.cores) == 1  # 36 x 16 m left: narrower than two rounds, one line along it
    assert np.allclose(sorted(r.cores[0][:, 0]), [18.0, 42.0]) and np.allclose(r.cores[0][:, 1], 20.0)
    assert headland_rounds(box(0, 0, 100, 10), 24.0, 12.0, False, (0.0, 0.0)).left_out == NARROW
    strip = headland_rounds(box(0, 0, 100, 20), 24.0, 12.0, False, (0.0, 0.0))
    assert strip.rings == () and len(strip.cores) == 1


def test_the_task_graph_holds_rounds_and_small_plots(tmp_path):
    plots = {"A": box(0, 0, 400, 300), "S": box(500, 0, 560, 40), "N": box(700, 0, 800, 8)}
    field = write_field(tmp_path / "f.geojson", plots, depot=(200, -40))
    g = build_problem(field, write_fleet(tmp_path / "t.yaml", width=12.0, radius=6.0, mode=None)).graph
    assert g.headland == "last"  # the default
    kinds = dict(zip(g.line_ids, g.task_kind))
    assert kinds["A-H1"] == kinds["A-H2"] == "headland" and kinds["S-H1"] == "headland" and kinds["S-C1"] == "line"
    assert not any(lid.startswith("N-") for lid in g.line_ids)  # 8 m wide: left out, and named
    meta = {p["id"]: p for p in g.plots}
    assert meta["N"]["skipped"] == NARROW and meta["S"]["skipped"] is None and meta["A"]["rounds"] == 2
    i = g.line_index("A-H1")
    assert g.length_m[i] == pytest.approx(2 * (388 + 288), abs=0.01)
    ring = to_local(g.work_path_lonlat[i])
    assert np.allclose(ring[0], ring[-1], atol=0.01)
    assert np.allclose(to_local(g.entrances_lonlat[i]), ring[0], atol=0.01)  # both entrances: its entry
    assert np.allclose(g.D[:, i, :, 0], g.D[:, i, :, 1]) and np.allclose(g.O[:, i, 0], g.O[:, i, 1])
    # rounds are reached from the depot: along the network, no further than needed
    depot = Point(200, -40)
    assert g.O[0, i, 0] >= depot.distance(Point(ring[0])) - 1e-6


def test_skip_plans_the_inner_lines_only(tmp_path):
    field = write_field(tmp_path / "f.geojson", {"A": box(0, 0, 400, 300), "S": box(500, 0, 560, 40)}, depot=(200, -40))
    fleet = write_fleet(tmp_path / "t.yaml", width=12.0, mode="skip")
    g = build_problem(field, fleet).graph
    assert set(g.task_kind) == {"line"} and g.headland == "skip" and not g.has_precedence
    assert {p["id"]: p["skipped"] for p in g.plots}["S"].startswith("too small")


def test_a_plot_ring_inside_its_polygon_with_a_hole(tmp_path):
    hole = Polygon(box(150, 100, 250, 200).exterior.coords)
    plot = Polygon(box(0, 0, 400, 300).exterior.coords, [hole.exterior.coords])
    field = write_field(tmp_path / "f.geojson", {"A": plot}, depot=(200, -40))
    g = build_problem(field, write_fleet(tmp_path / "t.yaml", width=12.0, mode="last")).graph
    rounds = [to_local(q) for q, k in zip(g.work_path_lonlat, g.task_kind) if k == "headland"]
    assert len(rounds) == 4
    for ring in rounds:
        line = LineString(ring)
        assert plot.buffer(0.05).covers(line) and line.distance(hole) >= 6.0 - 0.05
