"""`farmroute lines` end to end, and every bad input: one clear message, exit 2, no files."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from shapely.geometry import Polygon, box
from typer.testing import CliRunner

from farmroute import __version__
from farmroute.cli import app
from farmroute.problem.task_graph import SCHEMA, TaskGraph
from tests.conftest import SAMPLES, assert_refused, to_local, to_lonlat, tree, write_field, write_fleet

runner = CliRunner()


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_version_and_help():
    r = run("--version")
    assert r.exit_code == 0 and __version__ in r.stdout
    for cmd in ([], ["lines"]):
        r = run(*cmd, "--help")
        assert r.exit_code == 0 and "Usage" in r.stdout


@pytest.mark.parametrize("sample", ["dk_farm", "synthetic"])
def test_lines_end_to_end_on_samples(sample, tmp_path):
    out = tmp_path / "out"
    r = run("lines", SAMPLES / sample / "fields.geojson", SAMPLES / sample / "fleet.yaml", "--out", out)
    assert r.exit_code == 0, r.stderr
    assert {p.name for p in out.iterdir()} == {"lines.geojson", "task_graph.json", "lines.png"}
    assert "total" in r.stdout  # the per-plot table goes to stdout
    doc = json.loads((out / "task_graph.json").read_text())
    assert doc["schema"] == SCHEMA
    g = TaskGraph.from_json_dict(doc)
    n, m = g.n_lines, g.n_vehicles
    assert g.D.shape == (n, n, 2, 2) and g.O.shape == (m, n, 2) and g.E.shape == (m, n, 2)
    assert np.isfinite(g.D).all()
    lines = json.loads((out / "lines.geojson").read_text())
    kinds = [f["properties"]["kind"] for f in lines["features"]]
    n_rounds = g.task_kind.count("headland")
    assert n_rounds > 0 and kinds.count("working_line") == n - n_rounds
    assert kinds.count("headland_round") == n_rounds
    assert kinds.count("entrance") == 2 * n
    assert {"working_area", "network", "depot", "plot"} <= set(kinds)
    # every working line's length and ends agree with the task graph, every round's path too
    wl = [f for f in lines["features"] if f["properties"]["kind"] in ("working_line", "headland_round")]
    for f, lid, ent, path in zip(wl, g.line_ids, g.entrances_lonlat, g.work_path_lonlat):
        assert f["properties"]["id"] == lid
        np.testing.assert_allclose(f["geometry"]["coordinates"], ent if path is None else path, atol=2e-7)
    # outer rings counter-clockwise (RFC 7946)
    from shapely.geometry import shape

    for f in lines["features"]:
        if f["geometry"]["type"] == "Polygon":
            assert shape(f["geometry"]).exterior.is_ccw
    assert (out / "lines.png").stat().st_size > 20_000


def test_console_script_runs(tmp_path):
    out = tmp_path / "o"
    exe = [sys.executable, "-m", "farmroute.cli"]
    p = subprocess.run(
        [
            *exe,
            "lines",
            str(SAMPLES / "synthetic" / "fields.geojson"),
            str(SAMPLES / "synthetic" / "fleet.yaml"),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0, p.stderr
    assert "total" in p.stdout and "wrote" in p.stderr and "wrote" not in p.stdout


# ---------------------------------------------------------------- bad input


def assert_bad(result, *needles, out, before=None):
    """Exit 2, every needle in the one message on stderr, no traceback, nothing written to
    ``out`` (see tests.conftest.assert_refused)."""
    return assert_refused(result, out, *needles, before=before)


@pytest.fixture()
def fleet(tmp_path):
    return write_fleet(tmp_path / "fleet.yaml", width=12, depot=(-50, -50))


@pytest.fixture()
def field(tmp_path):
    return write_field(tmp_path / "field.geojson", {"A": box(0, 0, 400, 300)})


def test_not_json(tmp_path, fleet):
    f = tmp_path / "bad.geojson"
    f.write_text("this is not json")
    assert_bad(run("lines", f, fleet, "--out", tmp_path / "o"), "bad.geojson", "not JSON", out=tmp_path / "o")


def test_not_geojson(tmp_path, fleet):
    f = tmp_path / "bad.geojson"
    f.write_text('{"hello": 1}')
    assert_bad(
        run("lines", f, fleet, "--out", tmp_path / "o"),
        "bad.geojson",
        "not GeoJSON",
        "FeatureCollection",
        out=tmp_path / "o",
    )


def test_no_polygon(tmp_path, fleet):
    f = tmp_path / "pts.geojson"
    f.write_text(
        json.dumps(
            {
                "type": "FeatureCollection",
                "features": [
                    {
                        "type": "Feature",
                        "properties": {"role": "depot"},
                        "geometry": {"type": "Point", "coordinates": to_lonlat([(0, 0)])[0]},
                    }
                ],
            }
        )
    )
    assert_bad(run("lines", f, fleet, "--out", tmp_path / "o"), "pts.geojson", "no plot polygons", out=tmp_path / "o")


def test_projected_coordinates_without_crs(tmp_path, fleet):
    f = tmp_path / "utm.geojson"
    ring = [[560000, 6310000], [560400, 6310000], [560400, 6310300], [560000, 6310300], [560000, 6310000]]
    f.write_text(
        json.dumps(
            {
                "type": "FeatureCollection",
                "features": [
                    {
                        "type": "Feature",
                        "properties": {"field_id": "A"},
                        "geometry": {"type": "Polygon", "coordinates": [ring]},
                    }
                ],
            }
        )
    )
    out = tmp_path / "o"
    assert_bad(run("lines", f, fleet, "--out", out), "utm.geojson", "feature 0", "look projected", "--crs", out=out)
    r = run("lines", f, fleet, "--out", out, "--crs", "EPSG:32632")
    assert r.exit_code == 0, r.stderr
    assert json.loads((out / "task_graph.json").read_text())["plots"][0]["area_ha"] == pytest.approx(12.0, abs=0.01)


def test_self_intersection_repaired_with_warning(tmp_path, fleet):
    # a rectangle whose ring touches itself at (0, 10) through a tiny loop: repaired, warned
    ring = Polygon([(0, 0), (400, 0), (400, 300), (0, 300), (0, 10), (-2, 12), (-2, 8), (0, 10)])
    assert not ring.is_valid
    f = write_field(tmp_path / "loop.geojson", {"A": ring})
    r = run("lines", f, fleet, "--out", tmp_path / "o")
    assert r.exit_code == 0, r.stderr
    assert "repaired" in r.stderr


def test_bow_tie_is_refused(tmp_path, fleet):
    f = write_field(tmp_path / "bow.geojson", {"A": Polygon([(0, 0), (400, 300), (400, 0), (0, 300)])})
    assert_bad(
        run("lines", f, fleet, "--out", tmp_path / "o"),
        "bow.geojson",
        "(A)",
        "invalid polygon",
        "area",
        "redraw",
        out=tmp_path / "o",
    )


def test_small_plot_is_skipped_with_warning_and_error_if_nothing_left(tmp_path, fleet):
    f = write_field(tmp_path / "two.geojson", {"BIG": box(0, 0, 400, 300), "TINY": box(500, 0, 540, 40)})
    r = run("lines", f, fleet, "--out", tmp_path / "o")
    assert r.exit_code == 0, r.stderr
    assert "TINY" in r.stderr and "skipped" in " ".join(r.stderr.split())
    assert "TINY" in r.stdout  # listed in the table
    f = write_field(tmp_path / "tiny.geojson", {"TINY": box(500, 0, 540, 40)})
    assert_bad(
        run("lines", f, fleet, "--out", tmp_path / "o2"),
        "tiny.geojson",
        "no plot has any working line",
        out=tmp_path / "o2",
    )


def test_hole_touching_boundary(tmp_path, fleet):
    poly = Polygon(box(0, 0, 400, 300).exterior.coords, [[(0, 100), (100, 150), (100, 100), (0, 100)]])
    f = write_field(tmp_path / "hole.geojson", {"A": poly})
    assert_bad(
        run("lines", f, fleet, "--out", tmp_path / "o"), "hole.geojson", "(A)", "hole 1 touches", out=tmp_path / "o"
    )


@pytest.mark.parametrize(
    "change, needles",
    [
        (lambda d: d["operation"].update(swath_width_m=3), ["operation", "unknown key 'swath_width_m'"]),
        (lambda d: d["vehicles"][0].update(work_speed_kmh=0), ["vehicles[0].work_speed_kmh", "greater than 0"]),
        (
            lambda d: d["vehicles"][1].update(transfer_fuel_lph=-3),
            ["vehicles[1].transfer_fuel_lph", "greater than or equal"],
        ),
        (lambda d: d["vehicles"][0].update(transfer_speed_kmh=5), ["vehicles[0]", "below the working speed"]),
        (lambda d: d.update(vehicles=[]), ["vehicles", "no vehicles"]),
        (lambda d: d["vehicles"][1].update(name="T1"), ["'T1' appears twice"]),
        (lambda d: d.pop("depot"), ["no depot is given", "depot"]),
        (lambda d: d["vehicles"][0].pop("work_speed_kmh"), ["vehicles[0]", "work_speed_kmh is missing"]),
        (lambda d: d["operation"].update(working_width_m=-1), ["operation.working_width_m", "greater than 0"]),
    ],
)
def test_bad_fleet(tmp_path, field, change, needles):
    import yaml

    path = write_fleet(tmp_path / "fleet.yaml", width=12, depot=(-50, -50))
    doc = yaml.safe_load(path.read_text())
    change(doc)
    path.write_text(yaml.safe_dump(doc))
    out = tmp_path / "o"
    assert_bad(run("lines", field, path, "--out", out), "fleet.yaml", *needles, out=out)


def test_fleet_not_yaml(tmp_path, field):
    path = tmp_path / "fleet.yaml"
    path.write_text("operation: [unclosed")
    assert_bad(run("lines", field, path, "--out", tmp_path / "o"), "fleet.yaml", "not valid YAML", out=tmp_path / "o")


def test_depot_inside_working_area(tmp_path, field):
    fleet = write_fleet(tmp_path / "fleet.yaml", width=12, depot=(200, 150))
    assert_bad(
        run("lines", field, fleet, "--out", tmp_path / "o"),
        "fleet.yaml",
        "the depot",
        "inside the working area of plot A",
        out=tmp_path / "o",
    )


def test_depot_from_field_file_is_used(tmp_path):
    """The fleet file names no depot: the field file's depot point is where every vehicle starts
    and ends, in the task graph, in lines.geojson and in the plan's routes."""
    depot = np.array([-40.0, -40.0])
    f = write_field(tmp_path / "f.geojson", {"A": box(0, 0, 400, 300)}, depot=tuple(depot))
    fleet = write_fleet(tmp_path / "fleet.yaml", width=12)
    assert "depot" not in fleet.read_text()
    r = run("lines", f, fleet, "--out", tmp_path / "o")
    assert r.exit_code == 0, r.stderr
    near = dict(atol=0.05)  # m: the files round lon/lat to 1e-7° (about 1 cm)
    tg = json.loads((tmp_path / "o" / "task_graph.json").read_text())
    assert len(tg["vehicles"]) == 2
    for v in tg["vehicles"]:
        np.testing.assert_allclose(to_local(v["start_lonlat"])[0], depot, **near)
        np.testing.assert_allclose(to_local(v["end_lonlat"])[0], depot, **near)
    feats = json.loads((tmp_path / "o" / "lines.geojson").read_text())["features"]
    [dp] = [x for x in feats if x["properties"]["kind"] == "depot"]
    np.testing.assert_allclose(to_local(dp["geometry"]["coordinates"])[0], depot, **near)
    # the plan: each vehicle's first transfer leaves the depot, its last one returns there
    r = run("plan", f, fleet, "--solver", "greedy", "--out", tmp_path / "p")
    assert r.exit_code == 0, r.stderr
    routes = json.loads((tmp_path / "p" / "routes.geojson").read_text())["features"]
    for name in ("T1", "T2"):
        segs = sorted((x for x in routes if x["properties"]["vehicle"] == name), key=lambda x: x["properties"]["seq"])
        assert any(s["properties"]["kind"] == "work" for s in segs), name
        assert segs[0]["properties"]["kind"] == segs[-1]["properties"]["kind"] == "transfer"
        np.testing.assert_allclose(to_local(segs[0]["geometry"]["coordinates"][0])[0], depot, **near)
        np.testing.assert_allclose(to_local(segs[-1]["geometry"]["coordinates"][-1])[0], depot, **near)


@pytest.mark.parametrize("flag", ["--width", "--headland"])
@pytest.mark.parametrize("value", ["0", "-3"])
def test_non_positive_widths(tmp_path, field, fleet, flag, value):
    assert_bad(
        run("lines", field, fleet, "--out", tmp_path / "o", flag, value),
        flag,
        f"must be > 0 (got {value})",
        out=tmp_path / "o",
    )


def test_output_exists_needs_force_and_force_never_deletes_foreign_files(tmp_path, field, fleet, monkeypatch):
    out = tmp_path / "o"
    assert run("lines", field, fleet, "--out", out).exit_code == 0
    before = (out / "task_graph.json").stat().st_mtime_ns
    snap = tree(out)
    assert_bad(
        run("lines", field, fleet, "--out", out),
        str(out),
        "output folder already exists",
        "--force",
        out=out,
        before=snap,
    )
    assert (out / "task_graph.json").stat().st_mtime_ns == before
    r = run("lines", field, fleet, "--out", out, "--force")  # a farmroute folder: replaced
    assert r.exit_code == 0, r.stderr
    (out / "mine.txt").write_text("keep me")
    snap = tree(out)
    assert_bad(
        run("lines", field, fleet, "--out", out, "--force"),
        str(out),
        "would delete files farmroute did not write",
        "mine.txt",
        out=out,
        before=snap,
    )
    assert (out / "mine.txt").read_text() == "keep me"
    # the folder holding the inputs, and the current folder, are never replaced
    snap = tree(tmp_path)
    assert_bad(
        run("lines", field, fleet, "--out", tmp_path, "--force"),
        "holds the input file field.geojson",
        out=tmp_path,
        before=snap,
    )
    monkeypatch.chdir(out)
    snap = tree(out)
    assert_bad(run("lines", field, fleet, "--out", ".", "--force"), "current folder", out=out, before=snap)
    assert (out / "mine.txt").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_missing_file(tmp_path, fleet):
    assert_bad(
        run("lines", tmp_path / "nope.geojson", fleet, "--out", tmp_path / "o"),
        "nope.geojson",
        "no such file",
        out=tmp_path / "o",
    )


def test_null_role_polygon_is_a_plot(tmp_path, fleet):
    f = write_field(tmp_path / "f.geojson", {"A": box(0, 0, 400, 300)})
    doc = json.loads(f.read_text())
    doc["features"][0]["properties"]["role"] = None  # what QGIS/geopandas write for mixed layers
    f.write_text(json.dumps(doc))
    r = run("lines", f, fleet, "--out", tmp_path / "o")
    assert r.exit_code == 0, r.stderr


def test_swapped_lonlat_depot_is_refused(tmp_path, field):
    fleet = write_fleet(tmp_path / "fleet.yaml", width=12)
    doc = __import__("yaml").safe_load(fleet.read_text())
    lon, lat = to_lonlat([(-50, -50)])[0]
    doc["depot"] = [lat, lon]
    fleet.write_text(__import__("yaml").safe_dump(doc))
    assert_bad(
        run("lines", field, fleet, "--out", tmp_path / "o"),
        "fleet.yaml",
        "the depot",
        "km from the nearest plot",
        "longitude first",
        out=tmp_path / "o",
    )


def test_vehicle_start_inside_a_field_names_the_vehicle(tmp_path, field):
    vehicles = [
        {
            "name": "T9",
            "work_speed_kmh": 8,
            "transfer_speed_kmh": 20,
            "work_fuel_lph": 30,
            "transfer_fuel_lph": 20,
            "start": to_lonlat([(200, 150)])[0],
        }
    ]
    fleet = write_fleet(tmp_path / "fleet.yaml", width=12, depot=(-50, -50), vehicles=vehicles)
    assert_bad(
        run("lines", field, fleet, "--out", tmp_path / "o"),
        "fleet.yaml",
        "vehicle 'T9'",
        "vehicles[0].start",
        "inside the working area of plot A",
        out=tmp_path / "o",
    )


def test_crs_option_on_lonlat_data_is_refused(tmp_path, field, fleet):
    assert_bad(
        run("lines", field, fleet, "--out", tmp_path / "o", "--crs", "EPSG:25832"),
        "field.geojson",
        "--crs",
        "look like WGS84",
        "EPSG:25832",
        out=tmp_path / "o",
    )


def test_swath_angle_out_of_range(tmp_path, fleet):
    f = write_field(tmp_path / "f.geojson", {"A": box(0, 0, 400, 300)}, props={"A": {"swath_angle_deg": 400}})
    assert_bad(
        run("lines", f, fleet, "--out", tmp_path / "o"),
        "f.geojson",
        "feature 0 (A)",
        "swath_angle_deg=400",
        "bearing",
        out=tmp_path / "o",
    )


def test_misspelled_required_key_is_named(tmp_path, field):
    path = tmp_path / "fleet.yaml"
    path.write_text(
        "operation: {working_widht_m: 12}\ndepot: [9.9, 57.0]\nvehicles:\n"
        "  - {name: A, work_speed_kmh: 8, transfer_speed_kmh: 20, work_fuel_lph: 30, transfer_fuel_lph: 20}\n"
    )
    assert_bad(
        run("lines", field, path, "--out", tmp_path / "o"),
        "fleet.yaml",
        "operation",
        "unknown key 'working_widht_m'",
        "did you mean 'working_width_m'",
        out=tmp_path / "o",
    )


def test_bracketed_plot_names_survive_the_table(tmp_path, fleet):
    f = write_field(tmp_path / "f.geojson", {"Achter [oost]": box(0, 0, 400, 300)})
    r = run("lines", f, fleet, "--out", tmp_path / "o")
    assert r.exit_code == 0 and "Achter [oost]" in r.stdout


@pytest.mark.parametrize(
    "doc, needles",
    [
        ('{"type": "FeatureCollection"}', ["'features' is missing or not a list"]),
        ('{"type": "FeatureCollection", "features": [1, 2]}', ["feature 0", "is not a GeoJSON Feature"]),
        (
            '{"type": "FeatureCollection", "features": [{"type": "Feature", "properties": [1]}]}',
            ["feature 0", "is not a GeoJSON Feature"],
        ),
    ],
)
def test_malformed_feature_collections(tmp_path, fleet, doc, needles):
    f = tmp_path / "bad.geojson"
    f.write_text(doc)
    assert_bad(run("lines", f, fleet, "--out", tmp_path / "o"), "bad.geojson", *needles, "Fix:", out=tmp_path / "o")


@pytest.mark.parametrize(
    "key, value", [("turning_radius_m", ".inf"), ("working_width_m", ".nan"), ("headland_width_m", ".inf")]
)
def test_non_finite_fleet_numbers(tmp_path, field, key, value):
    path = tmp_path / "fleet.yaml"
    path.write_text(
        f"operation: {{working_width_m: 12, {key}: {value}}}\ndepot: {to_lonlat([(-50, -50)])[0]}\n"
        "vehicles:\n  - {name: A, work_speed_kmh: 8, transfer_speed_kmh: 20, work_fuel_lph: 30, "
        "transfer_fuel_lph: 20}\n"
    )
    assert_bad(
        run("lines", field, path, "--out", tmp_path / "o"),
        "fleet.yaml",
        f"operation.{key}",
        "finite number",
        out=tmp_path / "o",
    )


@pytest.mark.parametrize(
    "flag, value, needles",
    [
        ("--width", "nan", ["--width", "must be a finite number (got nan)"]),
        ("--headland", "inf", ["--headland", "must be a finite number (got inf)"]),
        ("--width", "0.001", ["field.geojson", "plot A", "working width of 0.001 m gives", "passes", "in metres"]),
    ],
)
def test_non_finite_or_absurd_widths(tmp_path, field, fleet, flag, value, needles):
    assert_bad(run("lines", field, fleet, "--out", tmp_path / "o", flag, value), *needles, out=tmp_path / "o")


def test_swapped_arguments_are_named(tmp_path, field):
    assert_bad(
        run("lines", field, field, "--out", tmp_path / "o"),
        "field.geojson",
        "GeoJSON field file, not a fleet file",
        out=tmp_path / "o",
    )


# ---------------------------------------------------------------- failure (exit 1)


def test_compare_exits_1_and_writes_nothing_when_no_solver_plans(tmp_path, monkeypatch):
    import farmroute.app.compare

    def broken(graph, objective, solver, *a, **kw):
        raise RuntimeError(f"{solver} is broken")

    monkeypatch.setattr(farmroute.app.compare, "run_solver", broken)
    out = tmp_path / "c"
    r = run(
        "compare",
        SAMPLES / "synthetic" / "fields.geojson",
        SAMPLES / "synthetic" / "fleet.yaml",
        "--solvers",
        "greedy,random",
        "--out",
        out,
    )
    assert r.exit_code == 1, (r.exit_code, r.stdout, r.stderr, r.exception)
    assert isinstance(r.exception, SystemExit) and "Traceback" not in r.stderr + r.stdout
    msg = " ".join(r.stderr.split())
    assert "error: no solver produced a plan; nothing written" in msg
    for name in ("greedy", "random"):  # each failure is named
        assert f"solver {name} failed: RuntimeError: {name} is broken" in msg
    assert not r.stdout.strip()  # no table
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".c.")]
