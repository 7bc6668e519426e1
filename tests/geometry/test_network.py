"""The drivable network and the distance tables D, O, E against hand-computed distances."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
import shapely.affinity
from shapely.geometry import LineString, box

from farmroute.geometry.network import EDGE_CORRIDOR
from farmroute.geometry.turns import OMEGA, PI
from farmroute.problem.build import build_problem
from tests.conftest import to_local, write_field, write_fleet

TOL = 0.05  # metres: the lon/lat round trip at 7 decimals


def _lines_local(graph):
    return to_local(graph.entrances_lonlat.reshape(-1, 2)).reshape(-1, 2, 2)


def _by_y(ends, x_end, y):
    """Index of the line whose entrance at x≈x_end lies at height y."""
    for i, e in enumerate(ends):
        for k in (0, 1):
            if abs(e[k, 0] - x_end) < 0.1 and abs(e[k, 1] - y) < 0.1:
                return i, k
    raise AssertionError(f"no line end at ({x_end}, {y})")


@pytest.fixture(scope="module")
def two_plots_free(tmp_path_factory):
    d = tmp_path_factory.mktemp("free")
    field = write_field(d / "f.geojson", {"P1": box(0, 0, 200, 100), "P2": box(300, 0, 500, 100)}, depot=(250, -50))
    fleet = write_fleet(d / "fleet.yaml", width=12, headland=24)
    return build_problem(field, fleet)


def test_free_travel_two_plots_hand_computed(two_plots_free):
    g = two_plots_free.graph
    ends = _lines_local(g)
    # working areas: 24..176 x 24..76 and 324..476 x 24..76, lines along x; the sweep starts
    # 6 m inside the north edge (y = 70, 58, 46, 34) and the last pass lies 6 m inside the south edge
    assert g.n_lines == 2 * 5
    ys = sorted({round(float(y), 1) for y in ends[:, 0, 1]})
    assert ys == [30.0, 34.0, 46.0, 58.0, 70.0]
    i, a = _by_y(ends, 176, 30)  # P1 east end, bottom line
    j, b = _by_y(ends, 324, 34)  # P2 west end, second line from the bottom
    assert g.D[i, j, a, b] == pytest.approx(np.hypot(148, 4), abs=TOL)  # straight across the gap
    k, c = _by_y(ends, 176, 70)
    assert g.D[i, k, a, c] == pytest.approx(40.0, abs=TOL)  # along the working-area edge
    # west end of the bottom line to east end of the top line of P1: round the working area
    m, e = _by_y(ends, 24, 30)
    top, t = _by_y(ends, 176, 70)
    expected = min((30 - 24) + 152 + (70 - 24), (76 - 30) + 152 + (76 - 70))
    assert g.D[m, top, e, t] == pytest.approx(expected, abs=TOL)
    # depot (250, -50) to P1's east end at y=30: straight (nothing in between)
    assert g.O[0, i, a] == pytest.approx(np.hypot(250 - 176, 80), abs=TOL)  # passes east of (176, 24)
    # to the west end of P1's bottom line: straight to the corner (24, 24), then 6 m up the edge
    assert g.O[0, m, e] == pytest.approx(np.hypot(250 - 24, 74) + 6, abs=TOL)
    assert g.E[0, m, e] == pytest.approx(g.O[0, m, e], abs=1e-9)


def test_entrance_index_is_explicit_on_every_table(two_plots_free):
    # O[k, i, e] / E[k, i, e] are to entrance e, not entrance 0 (the papers' code bug): the two
    # ends of one line are at different, hand-computed distances from the depot (250, -50)
    g = two_plots_free.graph
    ends = _lines_local(g)
    i, east = _by_y(ends, 176, 30)
    j, west = _by_y(ends, 24, 30)
    assert i == j and east == 1 - west
    assert g.O[0, i, east] == pytest.approx(np.hypot(74, 80), abs=TOL)
    assert g.O[0, i, west] == pytest.approx(np.hypot(226, 74) + 6, abs=TOL)
    assert g.E[0, i, east] == pytest.approx(np.hypot(74, 80), abs=TOL)
    assert g.E[0, i, west] == pytest.approx(np.hypot(226, 74) + 6, abs=TOL)


@pytest.fixture(scope="module")
def road_plot(tmp_path_factory):
    d = tmp_path_factory.mktemp("road")
    field = write_field(
        d / "f.geojson", {"A": box(0, 0, 400, 300)}, roads=[LineString([(-20, -10), (420, -10)])], depot=(200, -10)
    )
    fleet = write_fleet(d / "fleet.yaml", width=12, headland=24)
    return build_problem(field, fleet)


def test_roads_headland_distances_hand_computed(road_plot):
    g = road_plot.graph
    assert road_plot.model.network.mode == "roads"
    ends = _lines_local(g)
    assert g.n_lines == 21
    i, a = _by_y(ends, 24, 30)
    # yard (200,-10) -> along the road to (12,-10) -> connector up to the ring corner (12,12)
    # -> along the ring (12 m inside the boundary) to (12,30) -> across to the entrance (24,30)
    assert g.O[0, i, a] == pytest.approx(188 + 22 + 18 + 12, abs=TOL)
    # neighbouring line ends on one side: along the working-area edge, 12 m
    j, b = _by_y(ends, 24, 42)
    assert g.D[i, j, a, b] == pytest.approx(12.0, abs=TOL)
    assert g.D[i, j, a, b] == pytest.approx(g.D[j, i, b, a], abs=1e-9)


def _check_metric(problem):
    g, paths = problem.graph, problem.model.paths
    n = g.n_lines
    D = g.D
    # symmetric: D[i][j][a][b] == D[j][i][b][a]
    np.testing.assert_allclose(D, D.transpose(1, 0, 3, 2), atol=1e-6)
    # never shorter than the straight line
    xy = _lines_local(g)
    straight = np.linalg.norm(xy[:, None, :, None, :] - xy[None, :, None, :, :], axis=-1)
    assert (D >= straight - TOL).all()
    # triangle inequality through any entrance (turning radius 0 here), among the entrances
    # reachable without corridors: legs to an island use a working line and are exempt
    main = paths.comp[problem.model.network.entrance_node.reshape(-1)] == paths.main
    flat = D.transpose(0, 2, 1, 3).reshape(2 * n, 2 * n)[np.ix_(main, main)]
    via = (flat[:, :, None] + flat[None, :, :]).min(axis=1)
    assert (flat <= via + 2e-3).all()  # tables are kept at the millimetre
    assert np.isfinite(D).all() and np.isfinite(g.O).all() and np.isfinite(g.E).all()


@pytest.mark.parametrize("sample", ["dk_problem", "synthetic_problem"])
def test_samples_metric_properties(sample, request, tmp_path):
    problem = request.getfixturevalue(sample)
    if problem.graph.turning_radius_m > 0 or problem.graph.headland != "skip":  # the lines alone, no turning
        import dataclasses

        from farmroute.problem.build import problem_from

        fleet = dataclasses.replace(problem.fleet, turning_radius_m=0.0, headland="skip")
        problem = problem_from(problem.field, fleet)
    _check_metric(problem)


@pytest.mark.parametrize("sample", ["dk_problem", "synthetic_problem"])
def test_no_transfer_path_cuts_through_a_working_area(sample, request):
    problem = request.getfixturevalue(sample)
    model, g = problem.model, problem.graph
    pieces = [p for plot in model.active_plots for p in plot.pieces]
    inner = shapely.union_all([p.buffer(-0.6) for p in pieces])
    shapely.prepare(inner)
    paths = model.paths
    ent = model.network.entrance_node.reshape(-1)
    rng = np.random.default_rng(1)
    pairs = rng.choice(len(ent), size=(300, 2))
    main = paths.comp[ent] == paths.main
    checked = 0
    for a, b in pairs:
        if not (main[a] and main[b]) or a == b:
            continue  # island pairs may use a corridor along a working line
        xy = paths.path_xy(int(ent[a]), int(ent[b]))
        line = LineString(xy)
        assert not line.intersects(inner), (a, b)
        assert line.length == pytest.approx(paths.distances([ent[a]], [ent[b]])[0, 0], rel=1e-6, abs=1e-6)
        checked += 1
    assert checked > 100
    # paths from the depot too
    for k in range(g.n_vehicles):
        for i in rng.choice(g.n_lines, 20):
            a = int(g.start_node[k])
            b = int(model.network.entrance_node[i, 0])
            if paths.comp[b] != paths.main:
                continue
            assert not LineString(paths.path_xy(a, b)).intersects(inner)


def test_island_around_a_hole_is_reached_along_a_working_line(synthetic_problem):
    # plot A of the synthetic farm has a pond: entrances on its ring can only be reached by
    # driving along a working line (a corridor); every distance is still finite
    model, g = synthetic_problem.model, synthetic_problem.graph
    ent = model.network.entrance_node
    island = model.paths.comp[ent] != model.paths.main
    assert island.any()
    assert np.isfinite(g.O).all() and np.isfinite(g.D).all()
    i, e = np.argwhere(island)[0]
    xy = model.paths.path_xy(int(g.start_node[0]), int(ent[i, e]))
    path = LineString(xy)
    # the path reaches the island through the working area only along working lines
    lines = shapely.union_all(
        [LineString(p) for p in model.frame.xy(g.entrances_lonlat.reshape(-1, 2)).reshape(-1, 2, 2)]
    )
    pieces = shapely.union_all([p for plot in model.active_plots for p in plot.pieces])
    inside = path.intersection(pieces.buffer(-0.6))
    assert inside.length > 0
    assert inside.difference(lines.buffer(0.05)).length < 1e-6
    sweep_lines = sum(p.lines.count for p in model.active_plots if p.has_lines)
    assert (model.network.edge_kind == EDGE_CORRIDOR).sum() == sweep_lines


def test_turning_radius_corrects_head_on_transfers_in_a_plot(tmp_path):
    field = write_field(tmp_path / "f.geojson", {"A": box(0, 0, 400, 300)}, depot=(200, -40))
    flat = build_problem(field, write_fleet(tmp_path / "a.yaml", width=12, radius=0.0)).graph
    turned = build_problem(field, write_fleet(tmp_path / "b.yaml", width=12, radius=8.0)).graph
    ends = _lines_local(flat)
    i, a = _by_y(ends, 24, 30)
    j, b = _by_y(ends, 24, 42)
    assert flat.D[i, j, a, b] == pytest.approx(12.0, abs=TOL)
    assert turned.D[i, j, a, b] == pytest.approx(8.0 * (np.pi + 4 * np.arccos(28 / 32)), abs=TOL)  # bulb
    assert turned.turn_kind[i, j, a, b] == OMEGA
    wide, c = _by_y(ends, 24, 90)  # 60 m apart: a Π turn, 60 - 16 m straight between the arcs
    assert turned.D[i, wide, a, c] == pytest.approx(8.0 * np.pi + 60.0 - 16.0, abs=TOL)
    assert turned.turn_kind[i, wide, a, c] == PI
    far, c = _by_y(ends, 24, 270)  # beyond 2R + 10 w: along the headland network
    assert turned.D[i, far, a, c] == pytest.approx(flat.D[i, far, a, c], abs=TOL)
    assert turned.turn_kind[i, far, a, c] == 0 and flat.turn_kind.max() == 0
    # entering the other line at the other side (no head-on turn): unchanged
    assert turned.D[i, far, a, 1 - c] == pytest.approx(flat.D[i, far, a, 1 - c], abs=1e-9)
    np.testing.assert_allclose(turned.O, flat.O)
    np.testing.assert_allclose(turned.D, turned.D.transpose(1, 0, 3, 2), atol=1e-9)


@pytest.mark.parametrize("roads", [False, True])
def test_no_transfer_crosses_a_hole(tmp_path, roads):
    plot = shapely.Polygon(box(0, 0, 400, 300).exterior.coords, [box(150, 100, 250, 200).exterior.coords[::-1]])
    road = [LineString([(-20, -10), (420, -10)])] if roads else []
    field = write_field(tmp_path / "f.geojson", {"A": plot}, roads=road, depot=(200, -10 if roads else -40))
    p = build_problem(field, write_fleet(tmp_path / "fl.yaml", width=12, headland=24))
    model, g = p.model, p.graph
    hole = box(150, 100, 250, 200)
    hole_utm = shapely.affinity.translate(hole, 560000.0, 6310000.0).buffer(-0.6)
    inner = shapely.union_all([pc.buffer(-0.6) for pc in model.active_plots[0].pieces])
    ent = model.network.entrance_node.reshape(-1)
    main = model.paths.comp[ent] == model.paths.main
    crossing = 0
    for a in range(len(ent)):
        for b in range(a + 1, len(ent), 7):
            if not (main[a] and main[b]):
                continue
            line = LineString(model.paths.path_xy(int(ent[a]), int(ent[b])))
            crossing += line.intersects(hole_utm) or line.intersects(inner)
    assert crossing == 0
    # an island around the hole: entrances on its ring reach the rest along working lines
    assert np.isfinite(g.D).all()


def test_road_across_a_field_is_not_a_shortcut(tmp_path):
    field = write_field(
        tmp_path / "f.geojson",
        {"A": box(0, 0, 400, 300)},
        roads=[LineString([(-20, -10), (420, -10)]), LineString([(200, -10), (200, 310)])],
        depot=(0, -10),
    )
    p = build_problem(field, write_fleet(tmp_path / "fl.yaml", width=12, headland=24))
    inner = shapely.union_all([pc.buffer(-0.6) for pc in p.model.active_plots[0].pieces])
    ent = p.model.network.entrance_node.reshape(-1)
    for a in range(0, len(ent), 3):
        for b in range(a + 1, len(ent), 5):
            assert not LineString(p.model.paths.path_xy(int(ent[a]), int(ent[b]))).intersects(inner)
