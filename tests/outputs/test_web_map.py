"""map.html: self-contained (nothing fetched when viewed), rendered in a real headless browser,
one SVG layer per vehicle, working lines, transfers, entrances, the depot, replan phases."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from collections import Counter
from html.parser import HTMLParser
from pathlib import Path

import pytest
from typer.testing import CliRunner

from farmroute.cli import app
from farmroute.plotting.colours import vehicle_hex
from farmroute.plotting.web_map import PHASE1_GREY, save_web_map

runner = CliRunner()


class _Refs(HTMLParser):
    """External references a browser would fetch, and the classes of SVG paths."""

    def __init__(self):
        super().__init__()
        self.fetches: list[str] = []
        self.paths: Counter = Counter()
        self.text: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag in ("script", "img", "iframe", "source") and a.get("src"):
            self.fetches.append(a["src"])
        if tag == "link" and a.get("href"):
            self.fetches.append(a["href"])
        if tag == "path":
            self.paths.update((a.get("class") or "").split())

    def handle_data(self, data):
        self.text.append(data)


def _refs(text: str) -> _Refs:
    p = _Refs()
    p.feed(text)
    return p


def _assert_fetches_nothing(text: str) -> None:
    refs = _refs(text)
    assert refs.fetches == []
    assert not re.search(r"url\(\s*['\"]?(https?:)?//", text)  # CSS
    assert "{z}" not in text and "L.tileLayer(" not in text  # no tile layer


def _browser() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chromium-headless-shell"):
        if shutil.which(name):
            return shutil.which(name)
    if os.environ.get("CI"):
        pytest.fail("no chromium on the CI machine: .ci/run installs Debian's chromium")
    pytest.skip("no headless browser on this machine (apt-get install chromium runs this test)")


def _render(html_path: Path, tmp: Path) -> tuple[str, str, Path]:
    """(DOM after the scripts ran, console log, screenshot) from headless Chromium, offline."""
    browser = _browser()
    flags = [
        browser,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--hide-scrollbars",
        "--no-first-run",
        f"--user-data-dir={tmp / 'profile'}",
        "--host-resolver-rules=MAP * ~NOTFOUND",
        "--virtual-time-budget=5000",
        "--window-size=1400,1000",
    ]
    url = html_path.resolve().as_uri()
    dom = subprocess.run(
        flags + ["--enable-logging=stderr", "--v=0", "--dump-dom", url],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert dom.returncode == 0, dom.stderr[-2000:]
    png = tmp / "map.png"
    shot = subprocess.run(
        flags + [f"--screenshot={png}", url], capture_output=True, text=True, timeout=120, check=False
    )
    assert shot.returncode == 0 and png.exists(), shot.stderr[-2000:]
    console = "\n".join(line for line in dom.stderr.splitlines() if "CONSOLE" in line)
    return dom.stdout, console, png


def test_map_html_fetches_nothing(dk_plan_dir, tmp_path):
    _assert_fetches_nothing((dk_plan_dir / "map.html").read_text())
    # a basemap only when asked for: then the tiles are the one thing fetched
    r = runner.invoke(
        app, ["export", str(dk_plan_dir), "--format", "html", "--basemap", "osm", "--out", str(tmp_path / "web")]
    )
    assert r.exit_code == 0, r.stderr
    text = (tmp_path / "web" / "map.html").read_text()
    assert "tile.openstreetmap.org/{z}/{x}/{y}" in text
    assert _refs(text).fetches == []
    r = runner.invoke(
        app, ["export", str(dk_plan_dir), "--format", "html", "--basemap", "google", "--out", str(tmp_path / "web2")]
    )
    assert r.exit_code == 2 and "--basemap" in r.stderr and not (tmp_path / "web2").exists()


def test_map_html_renders_every_layer_in_a_browser(dk_plan_dir, tmp_path):
    summary = json.loads((dk_plan_dir / "summary.json").read_text())
    routes = json.loads((dk_plan_dir / "routes.geojson").read_text())["features"]
    plots = json.loads((dk_plan_dir / "plots.geojson").read_text())["features"]
    dom, console, png = _render(dk_plan_dir / "map.html", tmp_path)
    assert "Uncaught" not in console and "Error" not in console, console
    paths = _refs(dom).paths
    n_lines = sum(v["lines"] for v in summary["vehicles"])
    n_plot_parts = sum(
        1 if f["geometry"]["type"] == "Polygon" else len(f["geometry"]["coordinates"])
        for f in plots
        if f["properties"]["kind"] == "plot"
    )
    assert paths["fr-work"] == n_lines
    assert paths["fr-transfer"] == sum(1 for f in routes if f["properties"]["kind"] == "transfer")
    assert paths["fr-entrance"] == 2 * n_lines
    assert paths["fr-field"] == n_plot_parts
    assert paths["fr-depot"] == 1
    for k, v in enumerate(summary["vehicles"]):  # one layer per vehicle, every segment in it
        assert paths[f"fr-v{k}"] == sum(1 for f in routes if f["properties"]["vehicle"] == v["name"])
        assert v["name"] in dom  # named in the layer control
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def test_map_html_replan_phases(dk_plan_dir, tmp_path):
    """A replan's two phases (synthetic: the plan's first segments as phase 1) get layers of their own."""
    summary = json.loads((dk_plan_dir / "summary.json").read_text())
    plots = json.loads((dk_plan_dir / "plots.geojson").read_text())
    routes = json.loads((dk_plan_dir / "routes.geojson").read_text())
    # names from the user's field file go into popups and tooltips: quotes, backticks, tags
    odd = 'Bob\'s `F1` ${x} </script><b>"x"'
    for f in routes["features"][:4]:
        f["properties"]["plot"] = odd
        if f["properties"]["kind"] == "work":
            f["properties"]["line"] = odd + "-0001"
    plots["features"][0]["properties"]["plot"] = odd
    phase1 = {"type": "FeatureCollection", "features": [f for f in routes["features"] if f["properties"]["seq"] < 6]}
    phase2 = {"type": "FeatureCollection", "features": [f for f in routes["features"] if f["properties"]["seq"] >= 6]}
    path = tmp_path / "replan.html"
    save_web_map(path, plots, phase2, summary["vehicles"], [], "replan test", phase1_routes_fc=phase1)
    text = path.read_text()
    _assert_fetches_nothing(text)
    for v in summary["vehicles"]:
        assert f"phase 1: {v['name']}" in text and f"phase 2: {v['name']}" in text
    dom, console, _ = _render(path, tmp_path)
    paths = _refs(dom).paths
    assert paths["fr-phase1"] == len(phase1["features"])
    assert paths["fr-work"] + paths["fr-transfer"] == len(routes["features"])
    assert "Uncaught" not in console, console
    assert odd not in text  # escaped wherever it went, never raw markup


# ------------------------------------------------------------------ the replan folder's map.html


@pytest.fixture(scope="module")
def dk_replan_dir(dk_plan_dir, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dk-replan") / "replan"
    r = runner.invoke(
        app,
        ["replan", str(dk_plan_dir), "--at", "50%", "--remove-vehicle", "T3", "--solver", "greedy", "--out", str(out)],
    )
    assert r.exit_code == 0, r.stderr
    return out


_POLYLINE = re.compile(r"L\.polyline\(\s*(\[\[.*?\]\]),\s*(\{.*?\})\s*\)\.addTo", re.S)


def _polylines(text: str) -> list[tuple[list, dict]]:
    """Every polyline the page draws: its [lat, lon] points and its Leaflet options."""
    return [(json.loads(a), json.loads(b)) for a, b in _POLYLINE.findall(text)]


def _expected_phase1(plan_dir: Path, t: float) -> list[dict]:
    """What the plan's own routes.geojson says was driven by t (a running segment to be cut at t)."""
    feats = json.loads((plan_dir / "routes.geojson").read_text())["features"]
    return [f for f in feats if f["properties"]["end_s"] <= t or f["properties"]["start_s"] < t]


def test_replan_map_html_draws_both_phases(dk_plan_dir, dk_replan_dir):
    """replan writes map.html: phase 1 (the plan's routes up to T) grey, phase 2 exactly the replan's
    routes.geojson, each route in its vehicle's colour and layer; the page fetches nothing."""
    out = dk_replan_dir
    text = (out / "map.html").read_text()
    _assert_fetches_nothing(text)
    summary = json.loads((out / "summary.json").read_text())
    report = json.loads((out / "replan.json").read_text())
    routes = json.loads((out / "routes.geojson").read_text())["features"]
    names = [v["name"] for v in summary["vehicles"]]
    assert names == ["T1", "T2", "T3", "T4"]
    for name in names:  # a layer per vehicle and phase, named in the layer control
        assert f"phase 1: {name}" in text and f"phase 2: {name}" in text
    assert "replanned at" in text and "withdrawn T3" in text  # the title

    lines = _polylines(text)
    phase1 = [(pts, o) for pts, o in lines if "fr-phase1" in o["className"].split()]
    phase2 = [(pts, o) for pts, o in lines if "fr-phase1" not in o["className"].split()]

    def key(pts, o):
        cls = o["className"].split()
        k = next(int(c[4:]) for c in cls if c.startswith("fr-v"))
        return k, ("work" if "fr-work" in cls else "transfer"), json.dumps(pts)

    # phase 2: exactly the replan's routes, each in its vehicle's colour
    want2 = sorted(
        (
            names.index(f["properties"]["vehicle"]),
            f["properties"]["kind"],
            json.dumps([[c[1], c[0]] for c in f["geometry"]["coordinates"]]),
        )
        for f in routes
    )
    assert sorted(key(pts, o) for pts, o in phase2) == want2
    for pts, o in phase2:
        assert o["color"] == vehicle_hex(key(pts, o)[0])

    # phase 1: the plan's routes driven by T, grey; whole segments as planned, the running one cut at T
    want1 = _expected_phase1(dk_plan_dir, report["t_s"])
    assert len(phase1) == len(want1) > 0
    assert {o["color"] for _, o in phase1} == {PHASE1_GREY}
    for name in names:
        k = names.index(name)
        got = [(pts, o) for pts, o in phase1 if f"fr-v{k}" in o["className"].split()]
        exp = sorted((f for f in want1 if f["properties"]["vehicle"] == name), key=lambda f: f["properties"]["seq"])
        assert len(got) == len(exp) > 0, name
        for (pts, o), f in zip(got, exp):
            p = f["properties"]
            planned = [[c[1], c[0]] for c in f["geometry"]["coordinates"]]
            assert key(pts, o)[1] == p["kind"]
            if p["end_s"] <= report["t_s"]:
                assert pts == planned
            else:  # cut at T: from the segment's start, no further than its end
                assert pts[0] == planned[0] and len(pts) <= len(planned)


class _Strokes(HTMLParser):
    """(classes, stroke colour) of every SVG path the browser drew."""

    def __init__(self):
        super().__init__()
        self.paths: list[tuple[set, str | None]] = []

    def handle_starttag(self, tag, attrs):
        if tag == "path":
            a = dict(attrs)
            self.paths.append((set((a.get("class") or "").split()), a.get("stroke")))


def test_replan_map_html_renders_in_a_browser(dk_plan_dir, dk_replan_dir, tmp_path):
    summary = json.loads((dk_replan_dir / "summary.json").read_text())
    report = json.loads((dk_replan_dir / "replan.json").read_text())
    routes = json.loads((dk_replan_dir / "routes.geojson").read_text())["features"]
    want1 = _expected_phase1(dk_plan_dir, report["t_s"])
    dom, console, png = _render(dk_replan_dir / "map.html", tmp_path)
    assert "Uncaught" not in console and "Error" not in console, console
    strokes = _Strokes()
    strokes.feed(dom)
    drawn = [(cls, stroke) for cls, stroke in strokes.paths if cls & {"fr-work", "fr-transfer"}]
    assert len(drawn) == len(want1) + len(routes)
    assert {s for cls, s in drawn if "fr-phase1" in cls} == {PHASE1_GREY}
    for k, v in enumerate(summary["vehicles"]):
        mine = [s for cls, s in drawn if f"fr-v{k}" in cls and "fr-phase1" not in cls]
        assert len(mine) == sum(1 for f in routes if f["properties"]["vehicle"] == v["name"])
        assert set(mine) <= {vehicle_hex(k)}
        assert sum(1 for cls, _ in drawn if {f"fr-v{k}", "fr-phase1"} <= cls) == sum(
            1 for f in want1 if f["properties"]["vehicle"] == v["name"]
        )
        assert f"phase 2: {v['name']}" in dom
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
