"""Shared helpers: fields drawn in UTM metres (exact geometry), written as WGS84 GeoJSON."""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from pyproj import Transformer
from shapely.geometry import mapping

from farmroute.problem.plane import plane_graph  # noqa: F401 - the tests' synthetic instances

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "samples"
ORIGIN = (560000.0, 6310000.0)  # UTM 32N, Denmark; local metres are added to it
_TO_LL = Transformer.from_crs(32632, 4326, always_xy=True)
_TO_UTM = Transformer.from_crs(4326, 32632, always_xy=True)


def to_lonlat(xy) -> list:
    a = np.asarray(xy, dtype=float).reshape(-1, 2)
    lon, lat = _TO_LL.transform(a[:, 0] + ORIGIN[0], a[:, 1] + ORIGIN[1])
    return [[float(x), float(y)] for x, y in zip(lon, lat)]


def to_local(lonlat) -> np.ndarray:
    a = np.asarray(lonlat, dtype=float).reshape(-1, 2)
    x, y = _TO_UTM.transform(a[:, 0], a[:, 1])
    return np.column_stack([x - ORIGIN[0], y - ORIGIN[1]])


def _ll_geom(geom) -> dict:
    m = mapping(geom)

    def conv(c):
        if isinstance(c[0], (int, float)):
            return to_lonlat([c])[0]
        return [conv(x) for x in c]

    return {"type": m["type"], "coordinates": conv(m["coordinates"])}


def write_field(path: Path, plots: dict, roads=(), depot=None, props=None) -> Path:
    """Plots (shapely, local metres) -> GeoJSON file in lon/lat."""
    feats = []
    for pid, geom in plots.items():
        p = {"field_id": pid, **((props or {}).get(pid, {}))}
        feats.append({"type": "Feature", "properties": p, "geometry": _ll_geom(geom)})
    for r in roads:
        feats.append({"type": "Feature", "properties": {"role": "road"}, "geometry": _ll_geom(r)})
    if depot is not None:
        feats.append(
            {
                "type": "Feature",
                "properties": {"role": "depot"},
                "geometry": {"type": "Point", "coordinates": to_lonlat([depot])[0]},
            }
        )
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    return path


def write_fleet(
    path: Path, width=12.0, headland=None, radius=0.0, vehicles=None, depot=None, mode="skip", **extra
) -> Path:
    """A fleet file; ``mode``: the operation's ``headland`` setting (skip: the inner lines only,
    what the tests of lines, networks and solvers check; None: the fleet file's default, last)."""
    op = {"working_width_m": width, "turning_radius_m": radius}
    if headland is not None:
        op["headland_width_m"] = headland
    if mode is not None:
        op["headland"] = mode
    doc = {"operation": op, **extra}
    if depot is not None:
        doc["depot"] = to_lonlat([depot])[0]
    doc["vehicles"] = (
        vehicles
        if vehicles is not None
        else [
            {
                "name": "T1",
                "work_speed_kmh": 8.0,
                "transfer_speed_kmh": 20.0,
                "work_fuel_lph": 30.0,
                "transfer_fuel_lph": 20.0,
            },
            {
                "name": "T2",
                "work_speed_kmh": 10.0,
                "transfer_speed_kmh": 25.0,
                "work_fuel_lph": 36.0,
                "transfer_fuel_lph": 22.0,
            },
        ]
    )
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def large_farm_problem(tmp: Path, n_fields: int, width_m: float, n_vehicles: int, seed: int):
    """A generated grid farm (farmroute.scenarios.large) written to ``tmp`` and read back as a
    problem, the way a user's files would be."""
    from farmroute.io.fields import read_field_file
    from farmroute.io.fleet import load_fleet
    from farmroute.problem.build import problem_from
    from farmroute.scenarios.generator import dump_field, dump_fleet
    from farmroute.scenarios.large import large_farm

    field, fleet = large_farm(n_fields, width_m, n_vehicles, seed=seed)
    (tmp / "f.geojson").write_text(dump_field(field))
    (tmp / "fleet.yaml").write_text(dump_fleet(fleet))
    return problem_from(read_field_file(tmp / "f.geojson"), load_fleet(tmp / "fleet.yaml"))


def tree(path: Path) -> dict | None:
    """What is at ``path``: every file under it (relative name -> bytes; ``""`` for a file),
    or None where nothing is there. Compare before and after a refused command."""
    path = Path(path)
    if not path.exists():
        return None
    if path.is_file():
        return {"": path.read_bytes()}
    return {p.relative_to(path).as_posix(): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def assert_refused(result, out: Path, *needles: str, before: dict | None = None) -> str:
    """Bad input refused: exit code 2, one message on stderr holding every needle (whitespace
    collapsed, so that wrapped lines match), no traceback, nothing on stdout, and nothing
    written: ``out`` does not exist afterwards or, where it existed (pass ``before=tree(out)``),
    holds exactly the same files, and no half-written ``.<name>.*`` sibling is left.

    ``result``: a CliRunner result or a subprocess.CompletedProcess. Returns the message."""
    code = result.exit_code if hasattr(result, "exit_code") else result.returncode
    stderr, stdout = result.stderr or "", result.stdout or ""
    exc = getattr(result, "exception", None)
    assert code == 2, (code, stdout, stderr, exc)
    assert exc is None or isinstance(exc, SystemExit), repr(exc)  # CliRunner keeps a crash here
    assert "Traceback" not in stderr + stdout
    assert not stdout.strip(), stdout
    msg = " ".join(stderr.split())
    for n in needles:
        assert n in msg, (n, msg)
    out = Path(out)
    assert tree(out) == before, f"{out} was written"
    if out.parent.is_dir():
        left = [p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]
        assert not left, left
    return msg


@pytest.fixture(scope="session")
def dk_problem():
    from farmroute.problem.build import build_problem

    return build_problem(SAMPLES / "dk_farm" / "fields.geojson", SAMPLES / "dk_farm" / "fleet.yaml")


@pytest.fixture(scope="session")
def synthetic_problem():
    from farmroute.problem.build import build_problem

    return build_problem(SAMPLES / "synthetic" / "fields.geojson", SAMPLES / "synthetic" / "fleet.yaml")


@pytest.fixture(scope="session")
def dk_plan_dir(tmp_path_factory) -> Path:
    """The bundled Danish farm (7 fields, one with a hole, 4 tractors) planned with every export."""
    from typer.testing import CliRunner

    from farmroute.cli import app

    out = tmp_path_factory.mktemp("dk") / "plan"
    r = CliRunner().invoke(
        app,
        [
            "plan",
            str(SAMPLES / "dk_farm" / "fields.geojson"),
            str(SAMPLES / "dk_farm" / "fleet.yaml"),
            "--objective",
            "time",
            "--format",
            "geojson,isoxml,kml",
            "--out",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.stderr
    return out


TIMED_FIELD_KMH = (10.0, 8.0, None)  # field_speed_kmh of the synthetic fleet's T1, T2, T3 (None: its working speed)
TIMED_FARM_ROAD_KMH = 15.0  # the cap on the synthetic farm's roads (they have no class)


@functools.lru_cache(maxsize=1)
def timed_problem_once():
    """The synthetic farm with road and field speeds: T1 and T2 drive inside plots at 10 and 8
    km/h, T3 at its working speed, and every farm road is capped at 15 km/h (below T1's and
    T2's transfer speeds): three speed profiles, every table timed edge by edge."""
    import tempfile

    from farmroute.problem.build import build_problem

    fleet = yaml.safe_load((SAMPLES / "synthetic" / "fleet.yaml").read_text())
    fleet["operation"]["road_speeds_kmh"] = {"farm": TIMED_FARM_ROAD_KMH}
    for v, kmh in zip(fleet["vehicles"], TIMED_FIELD_KMH):
        if kmh is not None:
            v["field_speed_kmh"] = kmh
    d = Path(tempfile.mkdtemp(prefix="farmroute-timed-"))
    (d / "fleet.yaml").write_text(yaml.safe_dump(fleet, sort_keys=False))
    return build_problem(SAMPLES / "synthetic" / "fields.geojson", d / "fleet.yaml")


@pytest.fixture(scope="session")
def timed_problem():
    return timed_problem_once()
