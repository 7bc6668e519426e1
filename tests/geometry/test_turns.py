"""Turn shapes against their formulas, and which turn a field's headland holds (exact rectangles)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import box

from farmroute.geometry.turns import OMEGA, PI, THREE_POINT, base_length_m, turn_xy
from farmroute.problem.build import build_problem
from tests.conftest import to_local, write_field, write_fleet


def circumradii(xy: np.ndarray) -> np.ndarray:
    """Radius of the circle through every three consecutive points (inf where they are collinear,
    at a three-point turn's cusps, where the vehicle stops and reverses, and where a chord is
    under 1 cm: on UTM coordinates (6e6 m, rounded at 1e-9 m) the sagitta of such a chord, under
    1e-5 m, cannot be resolved; hypothesis found an Ω at spacing 2R − 2e-5 m measured 0.25% tight)."""
    a, b, c = xy[:-2], xy[1:-1], xy[2:]
    cusp = np.einsum("ij,ij->i", b - a, c - b) < 0
    ab, bc, ca = (np.linalg.norm(p - q, axis=1) for p, q in ((b, a), (c, b), (a, c)))
    cross = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(cross > 1e-9 * np.maximum(ab * bc, 1e-12), ab * bc * ca / (2 * cross), np.inf)
    return np.where(cusp | (np.minimum(ab, bc) < 0.01), np.inf, r)


def unit(v):
    return np.asarray(v, float) / np.linalg.norm(v)


@settings(max_examples=150, deadline=None)
@given(
    radius=st.floats(1.0, 15.0),
    spacing=st.floats(0.5, 80.0),
    stagger=st.floats(-30.0, 30.0),
    heading=st.floats(0.0, 2 * np.pi),
    side=st.sampled_from([-1, 1]),
)
def test_turn_shapes_are_drawn_as_long_as_their_formula_with_arcs_of_the_radius(
    radius, spacing, stagger, heading, side
):
    u = np.array([np.sin(heading), np.cos(heading)])
    across = side * np.array([u[1], -u[0]])
    p = np.array([560_000.0, 6_310_000.0])
    q = p + spacing * across + stagger * u
    kinds = [PI] if spacing >= 2 * radius else [OMEGA, THREE_POINT]
    for kind in kinds:
        xy = turn_xy(p, u, q, radius, kind)
        drawn = np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()
        expected = float(base_length_m(kind, spacing, radius)) + abs(stagger)
        assert drawn == pytest.approx(expected, rel=2e-3)  # chords of 7.5° arcs
        assert np.allclose(xy[0], p, atol=1e-6) and np.allclose(xy[-1], q, atol=1e-6)
        # leaves along u and arrives along -u (within the half-chord angle)
        assert unit(xy[1] - xy[0]) @ u > np.cos(np.radians(4.0))
        assert unit(xy[-1] - xy[-2]) @ -u > np.cos(np.radians(4.0))
        assert circumradii(xy).min() >= radius * (1 - 1e-4)  # never tighter (UTM rounding aside)


def test_turn_formulas_meet_where_the_shapes_change():
    r = 6.0
    assert base_length_m(PI, 2 * r, r) == pytest.approx(np.pi * r)
    assert base_length_m(OMEGA, 2 * r, r) == pytest.approx(np.pi * r)  # Π and bulb meet at d = 2R
    assert base_length_m(THREE_POINT, 2 * r, r) == pytest.approx(np.pi * r)
    assert base_length_m(OMEGA, 0.0, r) == pytest.approx(r * (np.pi + 4 * np.pi / 3))  # bulb on the spot


def _turn_between_neighbours(tmp_path, width, radius, headland):
    field = write_field(tmp_path / "f.geojson", {"A": box(0, 0, 400, 300)}, depot=(200, -40))
    g = build_problem(field, write_fleet(tmp_path / "t.yaml", width=width, radius=radius, headland=headland)).graph
    ends = to_local(g.entrances_lonlat.reshape(-1, 2)).reshape(-1, 2, 2)
    order = np.argsort(ends[:, :, 1].mean(axis=1))
    i, j = order[5], order[6]  # two neighbouring inner lines
    a = int(np.argmin(ends[i, :, 0]))  # their west ends (the lines run east-west)
    return g, i, j, a


def test_a_bulb_turn_where_the_headland_holds_it(tmp_path):
    g, i, j, a = _turn_between_neighbours(tmp_path, width=8.0, radius=6.0, headland=16.0)
    assert g.turn_kind[i, j, a, a] == OMEGA  # 8 m < 2R; the bulb reaches 12.6 m into a 16 m headland
    assert g.D[i, j, a, a] == pytest.approx(6.0 * (np.pi + 4 * np.arccos(20 / 24)), abs=2e-3)


def test_a_three_point_turn_where_the_headland_cannot_hold_the_bulb(tmp_path):
    g, i, j, a = _turn_between_neighbours(tmp_path, width=8.0, radius=6.0, headland=10.0)
    assert g.turn_kind[i, j, a, a] == THREE_POINT  # the bulb would reach 12.6 m, the headland is 10 m
    assert g.D[i, j, a, a] == pytest.approx(6.0 * np.pi + (12.0 - 8.0), abs=2e-3)
    assert g.D[j, i, a, a] == pytest.approx(g.D[i, j, a, a], abs=1e-9)  # the same turn backwards
