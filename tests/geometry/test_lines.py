"""Working directions and lines against exact geometry (metric coordinates)."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from shapely import affinity
from shapely.geometry import LineString, Polygon, box

from farmroute.geometry.lines import axes, best_direction, crossing_estimate, polygon_pieces, sweep


def working_area(poly, h):
    return polygon_pieces(poly.buffer(-h, join_style="mitre"))


def test_rectangle_exact_lines_lengths_entrances():
    # 400 x 300 plot, w = 12, headland 24 -> working area 352 x 252 = exactly 21 passes of 352 m
    pieces = working_area(box(0, 0, 400, 300), 24)
    lines = best_direction(pieces, 12.0, 12.0)
    assert lines.count == 21
    assert lines.bearing_deg == pytest.approx(90.0)  # along the long side (east)
    np.testing.assert_allclose(lines.length_m, 352.0, atol=1e-9)
    np.testing.assert_allclose(np.sort(lines.ends_xy[:, 0, 1]), 24 + 6 + 12 * np.arange(21), atol=1e-9)
    np.testing.assert_allclose(lines.ends_xy[:, 0, 0], 24.0, atol=1e-9)  # entrance 0: west end
    np.testing.assert_allclose(lines.ends_xy[:, 1, 0], 376.0, atol=1e-9)
    assert lines.dropped_count == 0


def test_rectangle_not_a_multiple_of_the_width_gets_a_final_overlapping_pass():
    pieces = [box(0, 0, 500, 250)]  # 250 / 12 = 20.83 -> 20 spaced passes + 1 at 6 m from the far edge
    lines = sweep(pieces, 90.0, 12.0, 12.0)
    y = lines.ends_xy[:, 0, 1]
    assert lines.count == 21
    # measured from the edge the sweep starts at (n points south for bearing 90: the north edge)
    _, n = axes(90.0)
    start = max(y) if n[1] < 0 else min(y)
    dist = np.sort(np.abs(y - (250.0 if n[1] < 0 else 0.0)))
    np.testing.assert_allclose(dist[:20], 6 + 12 * np.arange(20), atol=1e-9)
    assert dist[-1] == pytest.approx(244.0)
    assert abs(start - (250.0 if n[1] < 0 else 0.0)) == pytest.approx(6.0)


def test_narrow_piece_gets_one_central_pass():
    lines = sweep([box(0, 0, 300, 8)], 90.0, 12.0, 12.0)
    assert lines.count == 1
    assert lines.ends_xy[0, 0, 1] == pytest.approx(4.0)


def test_direction_estimate_matches_extent_for_convex():
    rect = box(0, 0, 400, 100)
    est = crossing_estimate([rect], np.array([0.0, 90.0]))
    # Σ|edge·n| = twice the extent across: lines along north -> across = 400 m
    np.testing.assert_allclose(est, [800.0, 200.0])


def test_swath_bearing_is_respected():
    lines = sweep([box(0, 0, 300, 300)], 30.0, 10.0, 10.0)
    d = lines.ends_xy[:, 1] - lines.ends_xy[:, 0]
    bearing = np.degrees(np.arctan2(d[:, 0], d[:, 1]))
    np.testing.assert_allclose(bearing, 30.0, atol=1e-9)


def test_l_shape_splits_sweeps_and_every_piece_has_two_entrances():
    # L: 300 x 300 minus the top-right 150 x 150; lines forced north-south
    plot = Polygon([(0, 0), (300, 0), (300, 150), (150, 150), (150, 300), (0, 300)])
    lines = sweep([plot], 0.0, 10.0, 10.0)
    assert lines.count == 30  # 30 sweeps across 300 m, none split (each is a single run)
    lines = sweep([plot], 90.0, 10.0, 10.0)
    assert lines.count == 30
    lengths = np.sort(lines.length_m)
    np.testing.assert_allclose(lengths[:15], 150.0)
    np.testing.assert_allclose(lengths[15:], 300.0)
    # a U-shape does split sweeps into two lines
    u = Polygon([(0, 0), (300, 0), (300, 300), (200, 300), (200, 100), (100, 100), (100, 300), (0, 300)])
    lines = sweep([u], 90.0, 10.0, 10.0)
    assert lines.count == 10 + 2 * 20
    for ends in lines.ends_xy:
        seg = LineString(ends)
        assert u.buffer(1e-6).contains(seg)
        assert u.exterior.distance(shapely.Point(ends[0])) < 1e-6
        assert u.exterior.distance(shapely.Point(ends[1])) < 1e-6


def test_hole_splits_lines_and_no_line_enters_it():
    plot = Polygon(box(0, 0, 400, 300).exterior.coords, [box(150, 100, 250, 200).exterior.coords[::-1]])
    pieces = working_area(plot, 24)
    assert len(pieces) == 1 and len(pieces[0].interiors) == 1
    lines = sweep(pieces, 90.0, 12.0, 12.0)
    grown_hole = box(150 - 24, 100 - 24, 250 + 24, 200 + 24)
    for ends in lines.ends_xy:
        seg = LineString(ends)
        assert not seg.intersects(grown_hole.buffer(-1e-6))
    # sweeps at y in (76, 224) are cut in two by the grown hole
    ys = lines.ends_xy[:, 0, 1]
    split = (ys > 76) & (ys < 224)
    assert split.sum() == 2 * len(np.unique(np.round(ys[split], 6)))
    np.testing.assert_allclose(lines.length_m[split], 102.0, atol=1e-9)  # 24..126 and 274..376


def test_narrow_neck_gives_two_pieces():
    dumbbell = shapely.union_all([box(0, 0, 200, 200), box(200, 90, 300, 110), box(300, 0, 500, 200)])
    pieces = working_area(dumbbell, 24)
    assert len(pieces) == 2
    lines = best_direction(pieces, 12.0, 12.0)
    assert set(lines.piece.tolist()) == {0, 1}


def test_short_pieces_are_dropped_and_reported():
    # a triangle: the sweeps near the apex are shorter than the minimum
    tri = Polygon([(0, 0), (200, 0), (100, 150)])
    lines = sweep([tri], 90.0, 10.0, 30.0)
    assert lines.dropped_count >= 1
    assert lines.dropped_length_m > 0
    assert (lines.length_m >= 30.0).all()


def assert_no_worse(chosen, other) -> None:
    """best_direction's cost is the number of lines, among directions that do not drop more of
    the area as too-short pieces: no direction that drops no more (1 µm tolerance) has fewer
    lines; one that drops more may have fewer lines only by the stubs it drops (not fewer
    passes in all, lines + dropped stubs)."""
    why = (
        chosen.bearing_deg,
        chosen.count,
        chosen.dropped_length_m,
        other.bearing_deg,
        other.count,
        other.dropped_count,
        other.dropped_length_m,
    )
    if other.dropped_length_m <= chosen.dropped_length_m + 1e-6:
        assert chosen.count <= other.count, why
    else:
        assert chosen.count <= other.count + other.dropped_count, why


def _quad(seed: int) -> tuple[Polygon, float]:
    """A convex quadrilateral as convex_quads draws them, from a seed."""
    rng = np.random.default_rng(seed)
    w = float(rng.choice([6.0, 12.0, 24.0]))
    side = rng.uniform(30 * w, 60 * w)
    f = rng.uniform(0.2, 0.8, 4)
    return Polygon([(f[0] * side, 0), (side, f[1] * side), ((1 - f[2]) * side, side), (0, (1 - f[3]) * side)]), w


@pytest.mark.parametrize("shape", ["quad", "triangle", "L", "hole", "rotated"])
def test_chosen_direction_is_no_worse_than_any_whole_degree_direction(shape):
    """All 180 whole-degree bearings (0..179), each swept exactly, against best_direction's
    choice: a convex quadrilateral, a triangle (its apex sweeps are dropped as too short), an
    L-shaped plot and a plot with a hole (concave: the crossing estimate, not the extent,
    decides) and a rectangle at 33.3° (its best direction is no whole degree)."""
    if shape == "quad":
        plot, w = _quad(3)
        pieces = working_area(plot, 2 * w)
    elif shape == "triangle":
        pieces, w = [Polygon([(0, 0), (400, 0), (130, 260)])], 12.0
    elif shape == "L":
        pieces, w = working_area(Polygon([(0, 0), (300, 0), (300, 150), (150, 150), (150, 300), (0, 300)]), 12), 12.0
    elif shape == "hole":
        plot = Polygon(box(0, 0, 400, 300).exterior.coords, [box(150, 100, 250, 200).exterior.coords[::-1]])
        pieces, w = working_area(plot, 24), 12.0
    else:
        pieces, w = [affinity.rotate(box(0, 0, 500, 180), 33.3)], 12.0
    chosen = best_direction(pieces, w, w)
    for b in range(180):
        assert_no_worse(chosen, sweep(pieces, float(b), w, w))
    if shape == "triangle":
        assert chosen.dropped_count > 0  # the case where dropped stubs count


@st.composite
def convex_quads(draw):
    w = draw(st.sampled_from([6.0, 12.0, 24.0]))
    side = draw(st.floats(30 * w, 60 * w))
    f = [draw(st.floats(0.2, 0.8)) for _ in range(4)]
    quad = Polygon([(f[0] * side, 0), (side, f[1] * side), ((1 - f[2]) * side, side), (0, (1 - f[3]) * side)])
    return quad, w


@settings(max_examples=int(__import__("os").environ.get("HYPOTHESIS_EXAMPLES", 80)), deadline=None)
@given(convex_quads())
def test_random_convex_quadrilaterals(case):
    quad, w = case
    pieces = working_area(quad, 2 * w)
    assert len(pieces) == 1
    wa = pieces[0]
    # plots at least 10 passes wide (slivers lose more at their pointed ends: reported, not asserted)
    rect = np.asarray(wa.minimum_rotated_rectangle.exterior.coords)
    assume(min(np.linalg.norm(rect[1] - rect[0]), np.linalg.norm(rect[2] - rect[1])) >= 10 * w)
    lines = best_direction(pieces, w, w)
    segs = shapely.linestrings(lines.ends_xy)
    # every line lies inside the working area, ends on its boundary
    assert shapely.contains(wa.buffer(1e-6), segs).all()
    # spacing is exactly w (the last pass may overlap its neighbour, never exceed w)
    # (sweeps that only clip a corner may be dropped as too short: then a multiple of w)
    offs = np.unique(np.round(lines.offset_m, 9))
    u, n = axes(lines.bearing_deg)
    across = np.asarray(wa.exterior.coords) @ n
    k = (offs[:-1] - (across.min() + w / 2)) / w
    np.testing.assert_allclose(k, np.round(k), atol=1e-6)
    np.testing.assert_allclose(np.diff(offs)[:-1], w, atol=1e-6)
    assert 0.02 * w <= offs[-1] - offs[-2] <= w + 1e-6  # never a near-copy of its neighbour
    assert offs[-1] <= across.max() - w / 2 + 1e-6
    # coverage: passes w wide (flat ends) cover ≥ 98% of the working area
    cover = shapely.union_all(shapely.buffer(segs, w / 2, cap_style="flat"), grid_size=1e-3)
    assert cover.intersection(wa).area >= 0.98 * wa.area
    # the chosen direction is no worse than the whole-degree directions next to the edges, where
    # a convex piece's extent across (and so its pass count) has its minima; every whole degree
    # is tried in test_chosen_direction_is_no_worse_than_any_whole_degree_direction (180 sweeps
    # per example would take minutes here)
    e = np.diff(np.asarray(wa.exterior.coords), axis=0)
    edge_b = np.degrees(np.arctan2(e[:, 0], e[:, 1])) % 180.0
    for b in sorted({float(np.floor(x)) % 180 for x in edge_b} | {float(np.ceil(x)) % 180 for x in edge_b}):
        assert_no_worse(lines, sweep(pieces, b, w, w))


def test_no_near_copy_final_pass():
    # 36.01 m across at w = 12: three passes cover all but 1 cm; no fourth pass 1 cm from the third
    lines = sweep([box(0, 0, 300, 36.01)], 90.0, 12.0, 12.0)
    assert lines.count == 3
    lines = sweep([box(0, 0, 300, 37.0)], 90.0, 12.0, 12.0)  # a 1 m strip is worth a pass
    assert lines.count == 4


def test_direction_that_drops_everything_is_not_chosen():
    # working area 152 x 8 (a 200 x 56 plot, headland 24): one long pass, not 13 stubs of 8 m
    pieces = working_area(box(0, 0, 200, 56), 24)
    lines = best_direction(pieces, 12.0, 12.0)
    assert lines.count == 1 and lines.length_m[0] == pytest.approx(152.0)
    # a minimum length the short way cannot meet
    lines = best_direction([box(0, 0, 400, 100)], 12.0, 150.0)
    assert lines.count == 9 and (lines.length_m == pytest.approx(400.0))
