"""Fleet units, other field formats, true-north overrides and the immutable task graph."""

from __future__ import annotations

import zipfile

import geopandas as gpd
import numpy as np
import pytest
import yaml
from shapely.geometry import LineString, Polygon, box

from farmroute.io.fields import read_field_file
from farmroute.io.fleet import load_fleet
from farmroute.io.projection import FarmFrame
from farmroute.problem.build import build_problem
from tests.conftest import ORIGIN, SAMPLES, to_local, write_field, write_fleet


def test_fleet_units_are_converted_to_si(tmp_path):
    path = tmp_path / "fleet.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "operation": {"working_width_m": 12},
                "depot": [9.9, 57.0],
                "vehicles": [
                    {
                        "name": "A",
                        "work_speed_kmh": 9.0,
                        "transfer_speed_kmh": 36.0,
                        "work_fuel_lph": 36.0,
                        "transfer_fuel_lph": 18.0,
                    },
                    {
                        "name": "B",
                        "work_speed_mps": 2.0,
                        "transfer_speed_mps": 5.0,
                        "work_fuel_lps": 0.01,
                        "transfer_fuel_lps": 0.005,
                        "start": [9.91, 57.01],
                        "end": "depot",
                    },
                ],
            }
        )
    )
    fleet = load_fleet(path)
    a, b = fleet.vehicles
    assert a.work_speed_mps == pytest.approx(2.5) and a.transfer_speed_mps == pytest.approx(10.0)
    assert a.work_fuel_lps == pytest.approx(0.01) and a.transfer_fuel_lps == pytest.approx(0.005)
    assert (b.work_speed_mps, b.transfer_fuel_lps) == (2.0, 0.005)
    assert b.start_lonlat == (9.91, 57.01) and b.end_lonlat is None
    assert fleet.headland_width_m is None and fleet.turning_radius_m == 0.0


def test_default_headland_is_twice_the_width(tmp_path):
    field = write_field(tmp_path / "f.geojson", {"A": box(0, 0, 400, 300)}, depot=(-30, -30))
    p = build_problem(field, write_fleet(tmp_path / "fl.yaml", width=10))
    assert p.graph.plots[0]["headland_width_m"] == 20.0
    ends = to_local(p.graph.entrances_lonlat.reshape(-1, 2))
    assert ends[:, 0].min() == pytest.approx(20.0, abs=0.05)


def test_per_plot_overrides(tmp_path):
    field = write_field(
        tmp_path / "f.geojson",
        {"A": box(0, 0, 400, 300), "B": box(500, 0, 900, 300)},
        depot=(450, -30),
        props={"A": {"headland_width_m": 30}, "B": {"swath_angle_deg": 0}},
    )
    p = build_problem(field, write_fleet(tmp_path / "fl.yaml", width=12))
    plots = {x["id"]: x for x in p.graph.plots}
    assert plots["A"]["headland_width_m"] == 30.0
    assert min(plots["B"]["heading_deg"], 180 - plots["B"]["heading_deg"]) == pytest.approx(0.0, abs=1e-6)
    # in the grid the lines of B run at −γ (grid convergence) from grid north
    b_lines = [i for i, pl in enumerate(p.graph.line_plot) if pl == "B"]
    e = p.model.frame.xy(p.graph.entrances_lonlat[b_lines].reshape(-1, 2)).reshape(-1, 2, 2)
    d = e[:, 1] - e[:, 0]
    grid_bearing = np.degrees(np.arctan2(d[:, 0], d[:, 1]))
    lon, lat = p.graph.entrances_lonlat[b_lines[0], 0]
    gamma = p.model.frame.grid_convergence_deg(lon, lat)
    assert abs(gamma) > 0.3  # the sample place is off the central meridian
    np.testing.assert_allclose((grid_bearing - (-gamma) + 90) % 180 - 90, 0.0, atol=0.01)
    # heading_deg is the true bearing of entrance 0 -> 1 (north or south here)
    true_b = p.graph.heading_deg[b_lines]
    np.testing.assert_allclose((true_b - (grid_bearing + gamma) + 180) % 360 - 180, 0.0, atol=0.01)
    # and in lon/lat the lines point at true north: constant longitude
    ll = p.graph.entrances_lonlat[b_lines]
    np.testing.assert_allclose(ll[:, 0, 0], ll[:, 1, 0], atol=2e-7)


def test_grid_convergence_against_finite_difference():
    frame = FarmFrame.for_lonlat(9.93, 57.0)
    for lon, lat in [(9.93, 57.0), (7.5, 55.0), (11.9, 56.2)]:
        a, b = frame.xy([[lon, lat], [lon, lat + 1e-4]])
        grid_bearing_of_north = np.degrees(np.arctan2(*(b - a)))
        assert grid_bearing_of_north == pytest.approx(-frame.grid_convergence_deg(lon, lat), abs=1e-3)
        assert frame.true_to_grid_bearing(0.0, lon, lat) == pytest.approx(grid_bearing_of_north % 360, abs=1e-3)


def _reference_counts(path, fleet):
    p = build_problem(path, fleet)
    return p.graph.n_lines, round(float(p.graph.length_m.sum()), 0)


@pytest.fixture(scope="module")
def gdf_field():
    src = read_field_file(SAMPLES / "synthetic" / "fields.geojson")
    rows = [{"field_id": p.id, "role": "plot", "geometry": p.polygon} for p in src.plots]
    rows += [{"field_id": f"R{i}", "role": "road", "geometry": r.line} for i, r in enumerate(src.roads)]
    rows += [{"field_id": "yard", "role": "depot", "geometry": __import__("shapely").Point(src.depot_lonlat)}]
    return gpd.GeoDataFrame(rows, crs=4326)


@pytest.mark.parametrize("fmt", ["gpkg", "kml", "kmz", "shpzip"])
def test_other_formats_give_the_same_lines(tmp_path, gdf_field, fmt):
    fleet = SAMPLES / "synthetic" / "fleet.yaml"
    want = _reference_counts(SAMPLES / "synthetic" / "fields.geojson", fleet)
    if fmt == "gpkg":
        path = tmp_path / "farm.gpkg"
        gdf_field.to_file(path, driver="GPKG")
    elif fmt in ("kml", "kmz"):
        kml = tmp_path / "doc.kml"
        gdf_field.rename(columns={"field_id": "Name"}).to_file(kml, driver="KML")
        path = kml
        if fmt == "kmz":
            path = tmp_path / "farm.kmz"
            with zipfile.ZipFile(path, "w") as z:
                z.write(kml, "doc.kml")
    else:
        shp_dir = tmp_path / "shp"
        shp_dir.mkdir()
        # a shapefile holds one geometry type: plots only; roads and depot are dropped
        gdf_field[gdf_field.role == "plot"].to_file(shp_dir / "plots.shp")
        path = tmp_path / "plots.zip"
        with zipfile.ZipFile(path, "w") as z:
            for f in shp_dir.iterdir():
                z.write(f, f.name)
        fl = write_fleet(
            tmp_path / "fl.yaml",
            width=12,
            radius=5,
            depot=to_local([read_field_file(SAMPLES / "synthetic" / "fields.geojson").depot_lonlat])[0],
            mode=None,  # as the sample's fleet: the default headland setting
        )
        want = _reference_counts(SAMPLES / "synthetic" / "fields.geojson", fleet)
        got = build_problem(path, fl)
        assert got.graph.n_lines == want[0]
        assert got.model.network.mode == "free"
        return
    assert _reference_counts(path, fleet) == want


def test_task_graph_is_immutable(synthetic_problem):
    g = synthetic_problem.graph
    with pytest.raises(ValueError):
        g.D[0, 0, 0, 0] = 1.0
    with pytest.raises(AttributeError):
        g.crs = "EPSG:4326"  # frozen dataclass


def test_a_plot_off_the_roads_is_reached_cross_country_only_if_allowed(tmp_path):
    # a plot far from the only road: joined by the shortest straight link (the plan warns), and
    # with free travel refused, a clear error naming it and the fix
    field = write_field(
        tmp_path / "f.geojson",
        {"A": box(0, 0, 400, 300), "FAR": box(2000, 2000, 2400, 2300)},
        roads=[LineString([(-20, -10), (420, -10)])],
        depot=(0, -10),
    )
    from farmroute.errors import InputError

    fleet = write_fleet(tmp_path / "fl.yaml", width=12)
    p = build_problem(field, fleet)
    assert np.isfinite(p.graph.D).all() and np.isfinite(p.graph.O).all()
    net = p.model.network
    long = net.long_free_edges()
    # the bridge: from A's headland ring corner (388, 288; the 24 m headland's centre line) to
    # FAR's (2012, 2012), 2.37 km, all of it outside both plots but the diagonals to the corners
    assert len(long) == 1
    e = int(long[0])
    a, b = net.node_xy[net.edge_u[e]], net.node_xy[net.edge_v[e]]
    ends = sorted([tuple(a - ORIGIN), tuple(b - ORIGIN)])
    assert np.allclose(ends, [(388, 288), (2012, 2012)], atol=0.5)
    assert net.edge_free_m[e] == pytest.approx(np.hypot(*(b - a)) - 2 * np.hypot(12, 12), abs=2.0)
    with pytest.raises(InputError, match=r"FAR.*farmroute roads.*free_travel_max_m"):
        build_problem(field, fleet, free_travel=False)


def test_concave_real_field_lines_stay_inside(dk_problem):
    model = dk_problem.model
    import shapely

    for plot in model.active_plots:
        if not plot.has_lines:  # a small plot, worked in rounds
            continue
        # lengthened to their swath, lines reach at most w/2 (square to the edge) into the headland
        w = model.working_width_m
        area = shapely.union_all(plot.pieces).buffer(w / 2 + 1e-6)
        segs = shapely.linestrings(plot.lines.ends_xy)
        assert shapely.contains(area, segs).all(), plot.id
        assert shapely.contains(plot.polygon, segs).all(), plot.id
        holes = (
            [Polygon(r) for p in plot.polygon.geoms for r in p.interiors]
            if plot.polygon.geom_type == "MultiPolygon"
            else [Polygon(r) for r in plot.polygon.interiors]
        )
        for h in holes:
            assert not shapely.intersects(h.buffer(plot.headland_m - w / 2 - 0.01), segs).any(), plot.id
