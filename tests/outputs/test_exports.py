"""ISOXML TaskData and KML: written files read back with independent parsers (the isoxml library,
xml.etree, GDAL) and compared with the plan's own files; ISOXML and KML as field input."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
import shapely
from isoxml.converter.shapely_geom import ShapelyConverterV4
from isoxml.util.isoxml_io import isoxml_from_path, isoxml_to_zip
from pyproj import Geod
from shapely.geometry import box, shape
from typer.testing import CliRunner

from farmroute.cli import app
from farmroute.io.fields import read_field_file
from farmroute.problem.build import build_problem
from tests.conftest import SAMPLES, assert_refused, to_lonlat, tree, write_field, write_fleet

runner = CliRunner()
KML = "{http://www.opengis.net/kml/2.2}"


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture
def dk_plan(dk_plan_dir) -> Path:
    return dk_plan_dir


def _docs(plan: Path):
    return tuple(json.loads((plan / n).read_text()) for n in ("summary.json", "task_graph.json", "plots.geojson"))


def _plot_polygons(plots_fc) -> dict[str, list]:
    """plot id -> [shapely Polygon parts] from plots.geojson."""
    return {
        f["properties"]["plot"]: list(shapely.get_parts(shape(f["geometry"])))
        for f in plots_fc["features"]
        if f["properties"]["kind"] == "plot"
    }


def _same_polygon(a, b, atol=1e-7):
    np.testing.assert_allclose(np.asarray(a.exterior.coords), np.asarray(b.exterior.coords), atol=atol)
    assert len(a.interiors) == len(b.interiors)
    for ra, rb in zip(a.interiors, b.interiors):
        np.testing.assert_allclose(np.asarray(ra.coords), np.asarray(rb.coords), atol=atol)


def _read_taskdata(zip_path: Path, tmp: Path):
    """Unzip and read with the isoxml library (its own zip reader wants TASKDATA.XML at the root)."""
    with zipfile.ZipFile(zip_path) as z:
        assert z.namelist() == ["TASKDATA/TASKDATA.XML"]
        z.extractall(tmp)
    task_data, _ = isoxml_from_path(tmp / "TASKDATA")
    return task_data


# ------------------------------------------------------------------ ISOXML out


def test_taskdata_round_trip_fields_holes_guidance_lines(dk_plan, tmp_path):
    summary, tg, plots_fc = _docs(dk_plan)
    td = _read_taskdata(dk_plan / "taskdata.zip", tmp_path)
    conv = ShapelyConverterV4()
    assert td.customers and td.farms and td.farms[0].customer_id_ref == td.customers[0].id
    assert str(td.version_major.value) == "4"

    # one partfield per plot with its area, boundary rings (holes too) within 1e-7°
    want = _plot_polygons(plots_fc)
    areas = {
        f["properties"]["plot"]: f["properties"]["area_ha"]
        for f in plots_fc["features"]
        if f["properties"]["kind"] == "plot"
    }
    assert [p.designator for p in td.partfields] == list(want)
    n_holes = 0
    for pfd in td.partfields:
        assert pfd.area == pytest.approx(areas[pfd.designator] * 1e4, abs=1)
        bounds = [conv.to_shapely_polygon(pln) for pln in pfd.polygons if pln.type.value == "1"]
        assert len(bounds) == len(want[pfd.designator])
        for got, exp in zip(bounds, want[pfd.designator]):
            _same_polygon(got, exp)
            n_holes += len(exp.interiors)
        obstacles = [pln for pln in pfd.polygons if pln.type.value == "6"]
        assert len(obstacles) == sum(len(p.interiors) for p in want[pfd.designator])
    assert n_holes >= 1  # F07 has a hole

    # entrances as field-access points: two per line, lat/lon of the task graph
    ent = {x["id"]: np.array(x["entrances_lonlat"]) for x in tg["lines"]}
    access = [p for pfd in td.partfields for p in pfd.points if p.type.value == "3"]
    assert len(access) == 2 * len(tg["lines"])

    # per vehicle: a planned task whose guidance groups hold its lines in working order, A→B
    # in the working direction, AB without propagation or extension, width in mm
    ggps = {g.id: (pfd, g) for pfd in td.partfields for g in pfd.guidance_groups}
    tasks = {t.designator: t for t in td.tasks}
    used = [v for v in summary["vehicles"] if v["route"]]
    assert sorted(tasks) == sorted(v["name"] for v in used)
    for v in used:
        task = tasks[v["name"]]
        assert task.status.value == "1" and task.customer_id_ref and task.farm_id_ref
        got = []
        for gan in task.guidance_allocations:
            pfd, ggp = ggps[gan.guidance_group_id_ref]
            for gpn in ggp.guidance_patterns:
                line = tg["lines"][[x["id"] for x in tg["lines"]].index(gpn.designator)]
                kind = "1" if line["kind"] == "line" else "3"  # a headland round: a curve along its ring
                assert (gpn.type.value, gpn.propagation_direction.value, gpn.extension.value) == (kind, "4", "4")
                lsg = gpn.line_strings[0]
                assert lsg.type.value == "5" and lsg.width == round(tg["working_width_m"] * 1000)
                types = [p.type.value for p in lsg.points]
                assert types == (["6", "7"] if kind == "1" else ["6"] + ["9"] * (len(types) - 2) + ["7"])
                if kind == "3":
                    ring = [[float(p.east), float(p.north)] for p in lsg.points]
                    path = (
                        line["path_lonlat"]
                        if ring[1] == pytest.approx(line["path_lonlat"][1])
                        else line["path_lonlat"][::-1]
                    )
                    np.testing.assert_allclose(ring, path, atol=1e-7)
                a, b = ([float(p.east), float(p.north)] for p in lsg.points[:: len(lsg.points) - 1])
                got.append((gpn.designator, pfd.designator, a, b))
        assert task.partfield_id_ref == ggps[task.guidance_allocations[0].guidance_group_id_ref][0].id
        assert [g[0] for g in got] == [s["line"] for s in v["route"]]
        for (lid, plot, a, b), step in zip(got, v["route"]):
            assert plot == lid.rsplit("-", 1)[0]
            np.testing.assert_allclose(a, ent[lid][step["entrance"]], atol=1e-7)
            np.testing.assert_allclose(b, ent[lid][1 - step["entrance"]], atol=1e-7)


def test_isoxml_points_are_latitude_first(tmp_path):
    """A farm in Argentina (lon ≈ −60.6, lat ≈ −33.1): PNT C is the latitude, D the longitude.
    Read with xml.etree, not the isoxml library."""
    lon0, lat0 = -60.61, -33.12
    ring = [[lon0, lat0], [lon0 + 0.005, lat0], [lon0 + 0.005, lat0 + 0.003], [lon0, lat0 + 0.003], [lon0, lat0]]
    field = tmp_path / "ar.geojson"
    field.write_text(
        json.dumps(
            {
                "type": "FeatureCollection",
                "features": [
                    {
                        "type": "Feature",
                        "properties": {"field_id": "AR1"},
                        "geometry": {"type": "Polygon", "coordinates": [ring]},
                    },
                    {
                        "type": "Feature",
                        "properties": {"role": "depot"},
                        "geometry": {"type": "Point", "coordinates": [lon0 - 0.001, lat0 - 0.001]},
                    },
                ],
            }
        )
    )
    fleet = tmp_path / "fleet.yaml"
    fleet.write_text(
        "operation: {working_width_m: 12}\nvehicles:\n  - {name: A, work_speed_kmh: 8, "
        "transfer_speed_kmh: 20, work_fuel_lph: 30, transfer_fuel_lph: 20}\n"
    )
    out = tmp_path / "plan"
    r = run("plan", field, fleet, "--format", "isoxml", "--out", out)
    assert r.exit_code == 0, r.stderr
    with zipfile.ZipFile(out / "taskdata.zip") as z:
        root = ET.fromstring(z.read("TASKDATA/TASKDATA.XML"))
    lsg = root.find("PFD/PLN[@A='1']/LSG[@A='1']")
    lat = np.array([float(p.get("C")) for p in lsg.findall("PNT")])
    lon = np.array([float(p.get("D")) for p in lsg.findall("PNT")])
    assert np.all((lat > -33.121) & (lat < -33.116)) and np.all((lon > -60.611) & (lon < -60.604))
    want = shapely.Polygon(ring).normalize()
    assert shapely.Polygon(np.column_stack([lon, lat])).normalize().equals_exact(want, 1e-7)
    a = root.find(".//GPN/LSG/PNT[@A='6']")
    assert -34 < float(a.get("C")) < -33 and -61 < float(a.get("D")) < -60
    # and the field reader puts the partfield back where it was
    back = read_field_file(out / "taskdata.zip")
    assert back.plots[0].polygon.normalize().equals_exact(want, 1e-7)


def test_isoxml_field_input_gives_the_plans_working_lines(dk_plan):
    """The exported TaskData, read as a field file, gives the same working lines as the GeoJSON the
    plan was made from (the AB lines carry the working directions)."""
    tg = json.loads((dk_plan / "task_graph.json").read_text())
    # ISOXML carries no depot (the sample has it in the field file): name it in the fleet file
    import yaml

    fleet_doc = yaml.safe_load((SAMPLES / "dk_farm" / "fleet.yaml").read_text())
    fleet_doc["depot"] = tg["vehicles"][0]["start_lonlat"]
    fleet = dk_plan.parent / "fleet-with-depot.yaml"
    fleet.write_text(yaml.safe_dump(fleet_doc))
    got = build_problem(dk_plan / "taskdata.zip", fleet).graph
    assert list(got.line_ids) == [x["id"] for x in tg["lines"]]
    want = np.array([x["entrances_lonlat"] for x in tg["lines"]])
    # 1e-7° ≈ 1 cm: the AB points carry 9 decimals, so the direction is exact to ~1e-6°
    np.testing.assert_allclose(got.entrances_lonlat, want, atol=1e-7)


def _hand_made_taskdata(path: Path, plot, hole, a_lonlat, b_lonlat, version_dir: bool):
    """ISOXML built with the isoxml library alone (not farmroute's writer)."""
    import isoxml.models.base.v4 as iso

    conv = ShapelyConverterV4()
    poly = shapely.Polygon(plot, [hole])
    gpn = iso.GuidancePattern(
        id="GPN1",
        type=iso.GuidancePatternType.AB,
        line_strings=[
            iso.LineString(
                type=iso.LineStringType.GuidancePattern,
                points=[
                    conv.to_iso_point(shapely.Point(a_lonlat), iso.PointType.GuidanceReferenceA),
                    conv.to_iso_point(shapely.Point(b_lonlat), iso.PointType.GuidanceReferenceB),
                ],
            )
        ],
    )
    pfd = iso.Partfield(
        id="PFD1",
        designator="Kirkemarken",
        area=1,
        polygons=[conv.to_iso_polygon(poly, iso.PolygonType.PartfieldBoundary)],
        guidance_groups=[iso.GuidanceGroup(id="GGP1", guidance_patterns=[gpn])],
    )
    td = iso.Iso11783TaskData(
        management_software_manufacturer="test",
        management_software_version="1",
        data_transfer_origin=iso.Iso11783TaskDataDataTransferOrigin.FMIS,
        partfields=[pfd],
    )
    isoxml_to_zip(path, td, include_folder=version_dir)


@pytest.mark.parametrize("layout", ["TASKDATA/TASKDATA.XML", "TASKDATA.XML", "xml"])
def test_isoxml_field_input_equals_geojson(tmp_path, layout):
    """A partfield with a hole and an AB line → the same working lines as the GeoJSON plot with
    that hole and swath_angle_deg = the AB line's bearing."""
    plot = to_lonlat([(0, 0), (420, 0), (420, 300), (0, 300), (0, 0)])
    hole = to_lonlat([(180, 120), (240, 120), (240, 170), (180, 170), (180, 120)])
    a, b = to_lonlat([(210, 40), (290, 180)])  # A near the middle, about 30° from north
    bearing = Geod(ellps="WGS84").inv(a[0], a[1], b[0], b[1])[0] % 360.0
    zpath = tmp_path / "taskdata.zip"
    _hand_made_taskdata(zpath, plot, hole, a, b, version_dir=(layout != "TASKDATA.XML"))
    src = zpath
    if layout == "xml":  # a TASKDATA folder on a USB stick, with a lower-case file name
        (tmp_path / "usb").mkdir()
        src = tmp_path / "usb" / "taskdata.xml"
        with zipfile.ZipFile(zpath) as z:
            src.write_bytes(z.read("TASKDATA/TASKDATA.XML"))
    gj = tmp_path / "f.geojson"
    gj.write_text(
        json.dumps(
            {
                "type": "FeatureCollection",
                "features": [
                    {
                        "type": "Feature",
                        "properties": {"field_id": "Kirkemarken", "swath_angle_deg": bearing},
                        "geometry": {"type": "Polygon", "coordinates": [plot, hole]},
                    }
                ],
            }
        )
    )
    fleet = write_fleet(tmp_path / "fleet.yaml", width=12, depot=(-30, -30))
    fi = read_field_file(src)
    assert [p.id for p in fi.plots] == ["Kirkemarken"] and len(fi.plots[0].polygon.interiors) == 1
    assert fi.plots[0].swath_angle_deg == pytest.approx(bearing, abs=0.01)
    got, want = build_problem(src, fleet).graph, build_problem(gj, fleet).graph
    assert got.line_ids == want.line_ids and got.n_lines > 20
    # the two bearings differ by the meridian convergence between A and the plot (< 0.01°): mm
    np.testing.assert_allclose(got.entrances_lonlat, want.entrances_lonlat, atol=2e-7)


def test_isoxml_v3_partfield(tmp_path):
    """ISOXML v3 (no guidance patterns; rings closed implicitly): the boundary, lat first."""
    path = tmp_path / "TASKDATA.XML"
    path.write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n<ISO11783_TaskData VersionMajor="3" VersionMinor="3" '
        'ManagementSoftwareManufacturer="x" ManagementSoftwareVersion="1" DataTransferOrigin="1">'
        '<PFD A="PFD1" C="Old field" D="120000"><PLN A="1"><LSG A="1">'
        '<PNT A="2" C="56.99" D="9.9"/><PNT A="2" C="56.99" D="9.906"/>'
        '<PNT A="2" C="56.993" D="9.906"/><PNT A="2" C="56.993" D="9.9"/>'
        "</LSG></PLN></PFD></ISO11783_TaskData>"
    )
    fi = read_field_file(path)
    assert [p.id for p in fi.plots] == ["Old field"] and fi.plots[0].swath_angle_deg is None
    assert fi.plots[0].polygon.normalize().equals_exact(box(9.9, 56.99, 9.906, 56.993).normalize(), 1e-12)


def _bad(tmp_path, name: str, content: bytes | None, zipped: str | None = None):
    path = tmp_path / name
    if zipped is not None:
        with zipfile.ZipFile(path, "w") as z:
            z.writestr(zipped, content)
    else:
        path.write_bytes(content)
    out = tmp_path / "out"
    r = run("plan", path, write_fleet(tmp_path / "fleet.yaml", width=12, depot=(-30, -30)), "--out", out)
    return assert_refused(r, out, str(path), "Fix:")


def test_bad_isoxml_is_a_clear_error(tmp_path):
    head = (
        b'<?xml version="1.0"?>\n<ISO11783_TaskData VersionMajor="4" VersionMinor="3" '
        b'ManagementSoftwareManufacturer="x" ManagementSoftwareVersion="1" DataTransferOrigin="1">'
    )
    msg = _bad(tmp_path, "TASKDATA.XML", head + b'\n<PFD A="PFD1" C="x" D="1"><PLN A="1"><LSG')
    assert "cannot read the ISOXML TaskData" in msg
    msg = _bad(tmp_path, "broken.zip", head + b"<CTR", zipped="TASKDATA/TASKDATA.XML")
    assert "cannot read the ISOXML TaskData" in msg
    msg = _bad(tmp_path, "empty.zip", head + b'<CTR A="CTR1" B="x"/></ISO11783_TaskData>', zipped="TASKDATA.XML")
    assert "no partfield (PFD)" in msg
    msg = _bad(tmp_path, "nobound.xml", head + b'<PFD A="PFD1" C="North" D="100"/></ISO11783_TaskData>')
    assert "has a boundary" in msg
    msg = _bad(tmp_path, "other.xml", b'<?xml version="1.0"?><kml><Document/></kml>')
    assert "not ISOXML" in msg
    (tmp_path / "TASKDATA").mkdir()
    r = run("plan", tmp_path / "TASKDATA", tmp_path / "fleet.yaml", "--out", tmp_path / "o2")
    assert_refused(r, tmp_path / "o2", str(tmp_path / "TASKDATA"), "holds no TASKDATA.XML")


# ------------------------------------------------------------------ KML out and in


def test_routes_kml_read_back(dk_plan):
    summary, tg, plots_fc = _docs(dk_plan)
    doc = ET.parse(dk_plan / "routes.kml").getroot().find(f"{KML}Document")
    folders = {f.findtext(f"{KML}name").split(" ")[0]: f for f in doc.findall(f"{KML}Folder")}
    # boundaries with holes, within 1e-7°
    want = _plot_polygons(plots_fc)
    fields = folders["Fields"].findall(f"{KML}Placemark")
    polys = {}
    for pm in fields:
        rings = []
        for poly in pm.iter(f"{KML}Polygon"):
            rs = [
                np.array([[float(x) for x in c.split(",")[:2]] for c in el.text.split()])
                for el in poly.iter(f"{KML}coordinates")
            ]
            rings.append(shapely.Polygon(rs[0], rs[1:]))
        if rings:
            polys[pm.findtext(f"{KML}name")] = rings
    assert list(polys) == list(want)
    for pid, parts in want.items():
        for got, exp in zip(polys[pid], parts):
            _same_polygon(got, exp)
    # a folder per vehicle; working lines in order and transfers, styled apart
    styles = {s.get("id"): s for s in doc.findall(f"{KML}Style")}
    for k, v in enumerate(summary["vehicles"]):
        folder = folders[v["name"]]
        sub = {f.findtext(f"{KML}name"): f.findall(f"{KML}Placemark") for f in folder.findall(f"{KML}Folder")}
        works, transfers = sub["Working lines"], sub["Transfers"]
        lines = [
            next(d.findtext(f"{KML}value") for d in pm.iter(f"{KML}Data") if d.get("name") == "line") for pm in works
        ]
        assert lines == [s["line"] for s in v["route"]]
        assert len(transfers) == (len(v["route"]) + 1 if v["route"] else 0)
        w = {pm.findtext(f"{KML}styleUrl") for pm in works}
        t = {pm.findtext(f"{KML}styleUrl") for pm in transfers}
        if v["route"]:
            assert w == {f"#work-{k}"} and t == {f"#transfer-{k}"}
        wstyle, tstyle = styles[f"work-{k}"].find(f"{KML}LineStyle"), styles[f"transfer-{k}"].find(f"{KML}LineStyle")
        assert float(wstyle.findtext(f"{KML}width")) > float(tstyle.findtext(f"{KML}width"))
        ent = {x["id"]: x["entrances_lonlat"] for x in tg["lines"]}
        for pm, step in zip(works, v["route"]):
            c = [[float(x) for x in p.split(",")] for p in pm.find(f".//{KML}coordinates").text.split()]
            np.testing.assert_allclose(c[0], ent[step["line"]][step["entrance"]], atol=1e-7)


def test_routes_kml_reads_back_as_a_field_file(dk_plan):
    """routes.kml through the field reader (GDAL's KML driver): the same plots, holes and depot."""
    _, _, plots_fc = _docs(dk_plan)
    fi = read_field_file(dk_plan / "routes.kml")
    want = _plot_polygons(plots_fc)
    assert [p.id for p in fi.plots] == list(want)
    for p in fi.plots:
        for got, exp in zip(shapely.get_parts(p.polygon), want[p.id]):
            _same_polygon(got, exp)
        assert p.headland_width_m == 24.0
    depot = next(f["geometry"]["coordinates"] for f in plots_fc["features"] if f["properties"]["kind"] == "depot")
    np.testing.assert_allclose(fi.depot_lonlat, depot, atol=1e-7)


GOOGLE_EARTH_KML = """<?xml version="1.0" encoding="UTF-8"?>
<kml xmlns="http://www.opengis.net/kml/2.2" xmlns:gx="http://www.google.com/kml/ext/2.2">
<Document><name>Gården.kmz</name>
 <Style id="s1"><PolyStyle><color>7f00ff00</color></PolyStyle></Style>
 <Folder><name>Marker</name>
  <Folder><name>2024</name>
   <Placemark><name>North field</name><styleUrl>#s1</styleUrl>
    <Polygon><tessellate>1</tessellate>
     <outerBoundaryIs><LinearRing><coordinates>{outer}</coordinates></LinearRing></outerBoundaryIs>
     <innerBoundaryIs><LinearRing><coordinates>{inner}</coordinates></LinearRing></innerBoundaryIs>
    </Polygon></Placemark>
   <Placemark><name>South field</name><Polygon><outerBoundaryIs><LinearRing>
    <coordinates>{south}</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>
  </Folder>
  <Placemark><name>Depot</name><Point><coordinates>{depot}</coordinates></Point></Placemark>
  <Placemark><name>track to the road</name><LineString><coordinates>{track}</coordinates></LineString></Placemark>
 </Folder>
</Document></kml>"""


@pytest.mark.parametrize("fmt", ["kml", "kmz"])
def test_google_earth_kml_field_input_equals_geojson(tmp_path, fmt):
    """Boundaries as Google Earth saves them (nested folders, 3-D coordinates, names only, a Point
    named Depot) give the same working lines as the equivalent GeoJSON."""
    north = box(0, 200, 400, 500)
    hole = [(150, 300), (220, 300), (220, 360), (150, 360), (150, 300)]
    south = box(0, 0, 300, 160)

    def kml_coords(xy):
        return " ".join(f"{lon:.9f},{lat:.9f},0" for lon, lat in to_lonlat(xy))

    text = GOOGLE_EARTH_KML.format(
        outer=kml_coords(list(north.exterior.coords)),
        inner=kml_coords(hole),
        south=kml_coords(list(south.exterior.coords)),
        depot=kml_coords([(-30, 180)]),
        track=kml_coords([(-30, 180), (-30, 0)]),
    )
    path = tmp_path / "farm.kml"
    path.write_text(text, encoding="utf-8")
    if fmt == "kmz":
        kmz = tmp_path / "farm.kmz"
        with zipfile.ZipFile(kmz, "w") as z:
            z.write(path, "doc.kml")
        path = kmz
    gj = write_field(
        tmp_path / "f.geojson",
        {"North field": shapely.Polygon(north.exterior.coords, [hole]), "South field": south},
        depot=(-30, 180),
    )
    fleet = write_fleet(tmp_path / "fleet.yaml", width=12)
    fi = read_field_file(path)
    assert [p.id for p in fi.plots] == ["North field", "South field"]
    assert len(fi.plots[0].polygon.interiors) == 1 and fi.depot_lonlat is not None
    got, want = build_problem(path, fleet).graph, build_problem(gj, fleet).graph
    assert got.line_ids == want.line_ids
    np.testing.assert_allclose(got.entrances_lonlat, want.entrances_lonlat, atol=1e-8)


# ------------------------------------------------------------------ export


def test_export_existing_plan_folder(dk_plan, tmp_path):
    import shutil

    plan = tmp_path / "plan"
    shutil.copytree(dk_plan, plan)
    for n in ("taskdata.zip", "routes.kml"):
        (plan / n).unlink()
    r = run("export", plan, "--format", "isoxml,kml")
    assert r.exit_code == 0, r.stderr
    # the same documents as 'plan --format' wrote
    with zipfile.ZipFile(plan / "taskdata.zip") as a, zipfile.ZipFile(dk_plan / "taskdata.zip") as b:
        assert a.read("TASKDATA/TASKDATA.XML") == b.read("TASKDATA/TASKDATA.XML")
    assert (plan / "routes.kml").read_bytes() == (dk_plan / "routes.kml").read_bytes()
    # nothing replaced without --force; nothing half-written
    before = (plan / "taskdata.zip").stat().st_mtime_ns
    snap = tree(plan)
    r = run("export", plan, "--format", "isoxml")
    assert_refused(r, plan, "taskdata.zip", "already exist", "--force", before=snap)
    assert (plan / "taskdata.zip").stat().st_mtime_ns == before
    assert run("export", plan, "--format", "isoxml", "--force").exit_code == 0
    assert not [p for p in plan.iterdir() if p.name.startswith(".")]
    # into a new folder
    r = run("export", plan, "--format", "kml,html", "--out", tmp_path / "usb")
    assert r.exit_code == 0, r.stderr
    assert sorted(p.name for p in (tmp_path / "usb").iterdir()) == ["map.html", "routes.kml"]
    # bad formats and old plan folders
    snap = tree(plan)
    assert_refused(run("export", plan, "--format", "shp"), plan, "--format", "unknown format(s) shp", before=snap)
    (plan / "plots.geojson").unlink()
    snap = tree(plan)
    assert_refused(
        run("export", plan, "--format", "isoxml", "--force"),
        plan,
        "plots.geojson is missing",
        "plan again",
        before=snap,
    )
    assert_refused(run("export", tmp_path / "nowhere"), tmp_path / "nowhere", "nowhere", "no such plan folder")
