"""Tanks and working days in the written plan, checked from the files alone; bad tank input."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from farmroute.cli import app
from tests.conftest import SAMPLES, assert_refused

runner = CliRunner()
FIELD = SAMPLES / "dk_farm" / "fields.geojson"
SPRAYERS = SAMPLES / "dk_farm" / "sprayers.yaml"


@pytest.fixture(scope="module")
def sprayed(tmp_path_factory) -> Path:
    """The dk sample with the two 24 m sprayers, tanks shrunk so that every vehicle refills."""
    d = tmp_path_factory.mktemp("tanks")
    fleet = yaml.safe_load(SPRAYERS.read_text())
    for v in fleet["vehicles"]:
        v["capacity"] = 1500
        v["shift_h"] = 2.0
    (d / "fleet.yaml").write_text(yaml.safe_dump(fleet))
    out = d / "plan"
    r = runner.invoke(
        app,
        [
            "plan",
            str(FIELD),
            str(d / "fleet.yaml"),
            "--objective",
            "distance",
            "--solver",
            "ls",
            "--time-limit",
            "1",
            "--out",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.output
    return out


def test_tank_levels_days_and_service_legs_from_routes_geojson(sprayed):
    routes = json.loads((sprayed / "routes.geojson").read_text())
    graph = json.loads((sprayed / "task_graph.json").read_text())
    res = graph["resources"]
    demand = dict(zip([x["id"] for x in graph["lines"]], res["demand"]))
    points = np.array(res["points_lonlat"])
    caps = dict(zip([v["name"] for v in graph["vehicles"]], res["capacity"]))
    shifts = dict(zip([v["name"] for v in graph["vehicles"]], res["shift_s"]))
    by_vehicle: dict[str, list] = {}
    for f in routes["features"]:
        by_vehicle.setdefault(f["properties"]["vehicle"], []).append(f)
    stops = 0
    for name, feats in by_vehicle.items():
        feats.sort(key=lambda f: f["properties"]["seq"])
        level = caps[name]  # apply: leaves full
        day_end: dict[int, float] = {}
        for f in feats:
            p = f["properties"]
            if p["kind"] == "work":
                level -= demand[p["line"]]
                assert level >= -1e-6, (name, p)
                assert p["level"] == pytest.approx(level, abs=1e-3)
            if p["leg"] == "serve":
                stops += 1
                xy = np.array(f["geometry"]["coordinates"][0])
                assert np.min(np.abs(points - xy).sum(axis=1)) < 1e-6  # at a service point
                level = caps[name]
            day_end[p["day"]] = max(day_end.get(p["day"], 0.0), p["end_s"])
            assert p["start_s"] >= -1e-6
        for day, end in day_end.items():
            assert end <= shifts[name] + 1e-3, (name, day, end)
    summary = json.loads((sprayed / "summary.json").read_text())
    assert stops == sum(v["service_stops"] for v in summary["vehicles"]) >= 2
    assert max(v["days"] for v in summary["vehicles"]) >= 2  # 2 h days: more than one
    # the totals from the segments
    transfer = sum(f["properties"]["length_m"] for f in routes["features"] if f["properties"]["kind"] != "work")
    assert transfer == pytest.approx(summary["totals"]["transfer_distance_m"], rel=1e-6)
    fuel = sum(f["properties"]["fuel_l"] for f in routes["features"])
    assert fuel == pytest.approx(summary["totals"]["fuel_l"], rel=1e-4)
    with open(sprayed / "plan.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert {"day", "stop_before", "material", "level_after"} <= set(rows[0])
    assert sum(r["stop_before"].startswith("service") for r in rows) <= stops


def test_simulate_and_export_read_a_plan_with_tanks(sprayed, tmp_path):
    r = runner.invoke(app, ["simulate", str(sprayed), "--at", "50%"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["export", str(sprayed), "--format", "kml,html,isoxml", "--out", str(tmp_path / "x")])
    assert r.exit_code == 0, r.output
    summary = json.loads((sprayed / "summary.json").read_text())
    stops = sum(v["service_stops"] for v in summary["vehicles"])
    page = (tmp_path / "x" / "map.html").read_text()
    assert page.count("fr-service fr-v") == stops  # a marker per service stop
    kml = (tmp_path / "x" / "routes.kml").read_text()
    assert kml.count("<name>service stop</name>") == stops
    import zipfile

    with zipfile.ZipFile(tmp_path / "x" / "taskdata.zip") as z:
        xml = z.read(next(n for n in z.namelist() if n.upper().endswith("TASKDATA.XML"))).decode()
    days = sum(v["days"] for v in summary["vehicles"] if v["lines"])
    assert xml.count("<TSK ") == days  # one ISOXML task per vehicle and day


def _fleet(tmp_path: Path, change) -> Path:
    fleet = yaml.safe_load(SPRAYERS.read_text())
    change(fleet)
    p = tmp_path / "fleet.yaml"
    p.write_text(yaml.safe_dump(fleet))
    return p


@pytest.mark.parametrize(
    "change, needles",
    [
        (lambda f: f["operation"].pop("rate_per_ha"), ["capacity", "rate_per_ha is missing"]),
        (lambda f: [v.pop("capacity") for v in f["vehicles"]], ["rate_per_ha", "no vehicle has a capacity"]),
        (
            lambda f: f["operation"].update(service_points=[[9.931808, 56.9984]]),
            ["service point 1", "inside the working area"],
        ),
        (lambda f: f["vehicles"][0].update(shift_h=0.05), ["S1", "shift", "h"]),
    ],
)
def test_bad_tank_input_is_refused(tmp_path, change, needles):
    fleet = _fleet(tmp_path, change)
    out = tmp_path / "out"
    r = runner.invoke(app, ["plan", str(FIELD), str(fleet), "--out", str(out)])
    assert_refused(r, out, "fleet.yaml", *needles)


def test_polish_keeps_a_plan_with_tanks_drivable(tmp_path):
    out = tmp_path / "p"
    r = runner.invoke(
        app,
        ["plan", str(FIELD), str(SPRAYERS), "--solver", "greedy", "--polish", "--time-limit", "0.5", "--out", str(out)],
    )
    assert r.exit_code == 0, r.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["solver"] == "greedy+ls"
    assert all("stops" in v and v["days"] >= (1 if v["lines"] else 0) for v in summary["vehicles"])
    r = runner.invoke(app, ["simulate", str(out), "--at", "25%"])  # read back: stops and routes agree
    assert r.exit_code == 0, r.output
