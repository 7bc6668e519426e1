"""Field input from ISOXML (ISO 11783-10) TaskData: ``TASKDATA.XML``, a ``TASKDATA`` folder or a zip.

Every partfield (``PFD``) with a boundary (``PLN`` type 1; ``LSG`` type 1 outer ring, type 2
holes) becomes a plot named by its designator. The first AB guidance line (``GPN`` type 1, or an
A+ line's heading) of a partfield becomes its ``swath_angle_deg`` (the true-north bearing A→B):
farmroute then places the passes itself, w/2 inside the working area. Read with the ``isoxml``
package (v3 and v4); both zip layouts (``TASKDATA/TASKDATA.XML`` and ``TASKDATA.XML`` at the
root) are accepted, and external files (``XFR``) are merged.
"""

from __future__ import annotations

import logging
import shutil
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import shapely

from farmroute.errors import InputError
from farmroute.io.projection import FarmFrame

log = logging.getLogger("farmroute")

MAIN = "TASKDATA.XML"
FIX = "export the fields again as ISOXML TaskData (a TASKDATA folder with TASKDATA.XML, or its zip)"


def is_isoxml_zip(path: Path) -> bool:
    """A zip holding a TASKDATA.XML (any folder, any case) rather than a shapefile."""
    try:
        with zipfile.ZipFile(path) as z:
            return any(Path(n).name.upper() == MAIN for n in z.namelist())
    except (zipfile.BadZipFile, OSError):
        return False


def _stage(path: Path, tmp: Path) -> Path:
    """Copy the TaskData into ``tmp`` with the main file named TASKDATA.XML; return the folder."""
    if path.is_dir():
        xml = next((p for p in path.iterdir() if p.name.upper() == MAIN), None)
        if xml is None:
            raise InputError(f"the folder holds no {MAIN}", path=path, fix=FIX)
        path = xml
    if path.suffix.lower() == ".zip":
        try:
            with zipfile.ZipFile(path) as z:
                names = [n for n in z.namelist() if Path(n).name.upper() == MAIN]
                if not names:
                    raise InputError(f"the zip holds no {MAIN}", path=path, fix=FIX)
                main = min(names, key=lambda n: n.count("/"))  # the outermost one
                folder = main[: len(main) - len(Path(main).name)]
                for n in z.namelist():
                    if n.startswith(folder) and "/" not in n[len(folder) :] and n.upper().endswith(".XML"):
                        target = MAIN if n == main else Path(n).name
                        (tmp / target).write_bytes(z.read(n))
        except zipfile.BadZipFile:
            raise InputError("not a zip file", path=path, fix=FIX) from None
        return tmp
    for p in path.parent.iterdir():  # its external files (PFD00001.XML, …), then the main file
        if p.is_file() and p.suffix.upper() == ".XML" and p.name.upper() != MAIN and p != path:
            shutil.copyfile(p, tmp / p.name)
    shutil.copyfile(path, tmp / MAIN)
    return tmp


def _load(path: Path):
    from isoxml.util.isoxml_io import isoxml_from_path

    with tempfile.TemporaryDirectory(prefix="farmroute-isoxml-") as tmp:
        folder = _stage(path, Path(tmp))
        head = (folder / MAIN).read_bytes()[:2048].decode("utf-8", errors="replace")
        if "ISO11783_TaskData" not in head:
            raise InputError("not ISOXML TaskData (no ISO11783_TaskData root element)", path=path, fix=FIX)
        try:
            task_data, _ = isoxml_from_path(folder, external_files="merge", read_bin_files=False)
        except Exception as exc:  # noqa: BLE001 - broken XML, unknown version, a missing external file
            detail = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise InputError(f"cannot read the ISOXML TaskData ({detail})", path=path, fix=FIX) from None
    return task_data


def _converter(task_data):
    from isoxml.converter.shapely_geom import ShapelyConverterV3, ShapelyConverterV4

    version = getattr(task_data.version_major, "value", task_data.version_major)
    return ShapelyConverterV3() if str(version) == "3" else ShapelyConverterV4()


def _value(x) -> str:
    return str(getattr(x, "value", x))


def _guidance(pfd) -> list[tuple[str, tuple, tuple] | tuple[str, float]]:
    """The partfield's AB lines as ("ab", (lon, lat) A, (lon, lat) B) and A+ headings ("heading", °)."""
    found = []
    for ggp in getattr(pfd, "guidance_groups", None) or []:  # v3 has no guidance
        for gpn in ggp.guidance_patterns:
            kind = _value(gpn.type)
            if kind == "1" and gpn.line_strings and len(gpn.line_strings[0].points) >= 2:
                pts = gpn.line_strings[0].points
                a = next((p for p in pts if _value(p.type) == "6"), pts[0])
                b = next((p for p in pts if _value(p.type) == "7"), pts[-1])
                found.append(("ab", (float(a.east), float(a.north)), (float(b.east), float(b.north))))
            elif kind == "2" and gpn.heading is not None:
                found.append(("heading", float(gpn.heading) % 360.0))
    return found


def _swath_angle(guidance: list, boundary, frame, where: str, path: Path) -> float | None:
    """True-north bearing A→B of the partfield's longest AB line (or its first A+ heading).

    The AB line's grid bearing in the farm's UTM zone is turned into a true bearing with the
    meridian convergence at the plot's representative point, exactly as the field model turns it
    back, so that the passes run parallel to the AB line in the plane the lines are cut in.
    """
    bearings, lengths = [], []
    for g in guidance:
        if g[0] == "heading":
            bearings.append(g[1])
            lengths.append(0.0)
            continue
        (ax, ay), (bx, by) = frame.xy([g[1], g[2]])
        length = float(np.hypot(bx - ax, by - ay))
        if length > 0:
            grid = float(np.degrees(np.arctan2(bx - ax, by - ay)))
            pc = frame.project(boundary).representative_point()
            lon, lat = frame.lonlat([pc.x, pc.y])[0]
            bearings.append(frame.grid_to_true_bearing(grid, lon, lat))
            lengths.append(length)
    if not bearings:
        return None
    best = bearings[int(np.argmax(lengths))]
    if any(min(abs(x - best) % 180.0, 180.0 - abs(x - best) % 180.0) > 1.0 for x in bearings):
        log.warning(
            "%s: %s has guidance lines in several directions; the longest AB line (%.1f°) sets the working direction",
            path,
            where,
            best,
        )
    return float(best) % 360.0


def read_isoxml(path: Path) -> list[tuple]:
    """Records ``(geometry, properties)`` for the field reader: one per partfield with a boundary."""
    task_data = _load(path)
    conv = _converter(task_data)
    if not task_data.partfields:
        raise InputError(
            "the TaskData holds no partfield (PFD)",
            path=path,
            fix="export the fields (partfields with boundaries) from the farm software, not only tasks",
        )
    found = []
    seen: set[str] = set()
    for pfd in task_data.partfields:
        name = (pfd.designator or pfd.code or pfd.id or "").strip() or f"PFD{len(found) + 1}"
        if name in seen:
            name = f"{name} ({pfd.id})"
        seen.add(name)
        where = f"partfield {pfd.id} ({name})"
        polys = []
        for pln in pfd.polygons:
            if _value(pln.type) != "1":
                continue
            try:
                polys.append(conv.to_shapely_polygon(pln))
            except Exception as exc:  # noqa: BLE001 - the converter raises bare errors (e.g. no exterior ring)
                raise InputError(
                    f"its boundary cannot be read ({exc})",
                    path=path,
                    item=where,
                    fix="check the boundary's LSG rings (type 1 outer, type 2 holes)",
                ) from None
        if not polys:
            log.warning("%s: %s has no boundary (PLN type 1); ignored", path, where)
            continue
        geom = polys[0] if len(polys) == 1 else shapely.MultiPolygon(polys)
        found.append((geom, {"field_id": name, "__item__": where}, _guidance(pfd)))
    if not found:
        raise InputError(
            f"none of its {len(task_data.partfields)} partfield(s) has a boundary (PLN type 1)",
            path=path,
            fix="export the partfields with their boundaries",
        )
    # the farm's frame as the field model picks it: the UTM zone of the middle of every plot
    coords = shapely.get_coordinates([g for g, _, _ in found])
    lon0, lat0 = (coords.min(axis=0) + coords.max(axis=0)) / 2.0
    frame = FarmFrame.for_lonlat(float(lon0), float(lat0))
    records = []
    for geom, props, guidance in found:
        swath = _swath_angle(guidance, geom, frame, props["__item__"], path) if guidance else None
        if swath is not None:
            props["swath_angle_deg"] = swath
        records.append((geom, props))
    return records
