"""``taskdata.zip``: a plan as ISO 11783-10 (ISOXML v4.3) TaskData for tractor terminals and FMIS.

Built with the ``isoxml`` package's bindings (xsdata) and its shapely converter. Mapping:

- ``CTR`` (customer) and ``FRM`` (farm): always, some terminals need them;
- one ``PFD`` (partfield) per plot, area in m²: ``PLN`` type 1 (boundary; ``LSG`` type 1 outer
  ring, type 2 per hole), ``PLN`` type 10 (headland: boundary minus the working area), ``PLN``
  type 6 per hole (obstacle), and a ``PNT`` type 3 (field access) at both entrances of every line;
- one ``GGP`` (guidance group) per vehicle and visit of a plot (a guidance group lives inside its
  partfield), holding one ``GPN`` (guidance pattern) per working line in working order: type 1
  (AB), no propagation, no extension, ``LSG`` type 5 with the working width in mm, A (``PNT``
  type 6) → B (type 7) in the working direction; a headland round is a type 3 (curve) along
  its ring, its points between A and B of type 9 (guidance point);
- one ``TSK`` (task, status planned) per vehicle with lines: its first partfield and one ``GAN``
  (guidance allocation) per guidance group, in working order.

ISOXML has no element for travel between fields; routes.geojson/plan.csv stay the authoritative
route. In ``PNT``, C is the latitude (north) and D the longitude (east).
"""

from __future__ import annotations

import itertools
from pathlib import Path

import isoxml.models.base.v4 as iso
import numpy as np
import shapely
from isoxml.converter.shapely_geom import ShapelyConverterV4
from isoxml.util.isoxml_io import isoxml_to_zip
from shapely.geometry import Point, shape

from farmroute import __version__
from farmroute.problem.task_graph import TaskGraph

DESIGNATOR_MAX = 32  # ISOXML string attributes are short


def _name(text: str) -> str:
    return str(text)[:DESIGNATOR_MAX]


def build_taskdata(plots_fc: dict, graph: TaskGraph, summary: dict, farm_name: str) -> iso.Iso11783TaskData:
    """The ISOXML document of a plan: ``plots_fc`` is plots.geojson, ``summary`` summary.json."""
    conv = ShapelyConverterV4()
    customer = iso.Customer(id="CTR1", last_name=_name(farm_name))
    farm = iso.Farm(id="FRM1", designator=_name(farm_name), customer_id_ref=customer.id)
    boundary, area_m2, working = _plot_shapes(plots_fc)
    # at the 7 decimals of task_graph.json, so that 'plan' and 'export' write the same file
    ends = np.round(np.asarray(graph.entrances_lonlat, dtype=float), 7)
    partfields: dict[str, iso.Partfield] = {}
    for n, (pid, geom) in enumerate(boundary.items(), start=1):
        pfd = iso.Partfield(
            id=f"PFD{n}",
            code=_name(pid),
            designator=_name(pid),
            area=round(area_m2[pid]),
            customer_id_ref=customer.id,
            farm_id_ref=farm.id,
        )
        _add_plot_polygons(conv, pfd, pid, geom, area_m2[pid], working.get(pid))
        _add_field_access(conv, pfd, pid, graph, ends)
        partfields[pid] = pfd
    tasks = _tasks(conv, graph, summary, ends, partfields, customer, farm)
    return iso.Iso11783TaskData(
        management_software_manufacturer="farmroute",
        management_software_version=__version__,
        data_transfer_origin=iso.Iso11783TaskDataDataTransferOrigin.FMIS,
        customers=[customer],
        farms=[farm],
        partfields=list(partfields.values()),
        tasks=tasks,
    )


def _plot_shapes(plots_fc: dict) -> tuple[dict[str, shapely.Geometry], dict[str, float], dict[str, list]]:
    """Boundary, area (m²) and working areas of every plot of plots.geojson."""
    boundary: dict[str, shapely.Geometry] = {}
    area_m2: dict[str, float] = {}
    working: dict[str, list] = {}
    for f in plots_fc["features"]:
        p = f["properties"]
        if p.get("kind") == "plot":
            boundary[p["plot"]] = shape(f["geometry"])
            area_m2[p["plot"]] = float(p["area_ha"]) * 1e4
        elif p.get("kind") == "working_area":
            working.setdefault(p["plot"], []).append(shape(f["geometry"]))
    return boundary, area_m2, working


def _add_plot_polygons(conv, pfd: iso.Partfield, pid: str, geom, area_m2: float, working: list | None) -> None:
    """Boundary, headland (boundary minus the working areas) and one obstacle per hole."""
    for poly in shapely.get_parts(geom):
        pfd.polygons.append(
            conv.to_iso_polygon(poly, iso.PolygonType.PartfieldBoundary, designator=_name(pid), area=round(area_m2))
        )
    if working:
        headland = geom.difference(shapely.union_all(working))
        for poly in shapely.get_parts(headland):
            if poly.geom_type == "Polygon" and not poly.is_empty:
                pfd.polygons.append(
                    conv.to_iso_polygon(poly, iso.PolygonType.Headland, designator=_name(f"{pid} headland"))
                )
    for poly in shapely.get_parts(geom):
        for h, ring in enumerate(poly.interiors, start=1):
            pfd.polygons.append(
                conv.to_iso_polygon(
                    shapely.Polygon(ring), iso.PolygonType.Obstacle, designator=_name(f"{pid} obstacle {h}")
                )
            )


def _add_field_access(conv, pfd: iso.Partfield, pid: str, graph: TaskGraph, ends: np.ndarray) -> None:
    """A field access point at both entrances of every line of plot ``pid``."""
    for i, lid in enumerate(graph.line_ids):
        if graph.line_plot[i] != pid:
            continue
        for e in (0, 1):
            lon, lat = ends[i, e]
            pfd.points.append(
                conv.to_iso_point(Point(lon, lat), iso.PointType.FieldAccess, designator=_name(f"{lid} entrance {e}"))
            )


def _visits(route: list, index: dict[str, int], graph: TaskGraph) -> list[tuple[str, list]]:
    """A route as visits of a plot: consecutive (line, entrance) steps in one plot."""
    visits: list[tuple[str, list]] = []
    for step in route:
        i = index[step["line"]]
        plot = graph.line_plot[i]
        if not visits or visits[-1][0] != plot:
            visits.append((plot, []))
        visits[-1][1].append((i, int(step["entrance"])))
    return visits


def _days(summary: dict):
    """(task name, route steps) per vehicle, or per vehicle and working day when its
    route has day breaks (summary.json's ``stops``)."""
    for v in summary["vehicles"]:
        cuts = [s["before"] for s in v.get("stops", []) if "break" in s["kind"]]
        if not cuts:
            yield v["name"], v["route"]
            continue
        bounds = [0, *cuts, len(v["route"])]
        for d, (a, b) in enumerate(zip(bounds[:-1], bounds[1:]), start=1):
            yield f"{v['name']} day {d}", v["route"][a:b]


def _tasks(
    conv,
    graph: TaskGraph,
    summary: dict,
    ends: np.ndarray,
    partfields: dict[str, iso.Partfield],
    customer: iso.Customer,
    farm: iso.Farm,
) -> list[iso.Task]:
    """One task per vehicle with lines (with working days: per vehicle and day); its guidance
    groups go into the partfields they belong to."""
    index = {lid: i for i, lid in enumerate(graph.line_ids)}
    width_mm = round(graph.working_width_m * 1000)
    ggp_ids, gpn_ids = itertools.count(1), itertools.count(1)
    tasks = []
    for name, route in _days(summary):
        visits = _visits(route, index, graph)
        if not visits:
            continue
        allocations = []
        for nv, (plot, steps) in enumerate(visits, start=1):
            ggp = iso.GuidanceGroup(id=f"GGP{next(ggp_ids)}", designator=_name(f"{name} {nv}/{len(visits)} {plot}"))
            for i, e in steps:
                ggp.guidance_patterns.append(
                    _guidance_pattern(conv, f"GPN{next(gpn_ids)}", graph, i, e, ends, width_mm)
                )
            partfields[plot].guidance_groups.append(ggp)
            allocations.append(iso.GuidanceAllocation(guidance_group_id_ref=ggp.id))
        tasks.append(
            iso.Task(
                id=f"TSK{len(tasks) + 1}",
                designator=_name(name),
                customer_id_ref=customer.id,
                farm_id_ref=farm.id,
                partfield_id_ref=partfields[visits[0][0]].id,
                status=iso.TaskStatus.Planned,
                guidance_allocations=allocations,
            )
        )
    return tasks


def _guidance_pattern(
    conv, gpn_id: str, graph: TaskGraph, i: int, e: int, ends: np.ndarray, width_mm: int
) -> iso.GuidancePattern:
    """AB line of line ``i`` entered at entrance ``e``, A → B in the working direction; a headland
    round: a curve (A, its guidance points, B) along its ring in the working direction."""
    path = graph.work_path_lonlat[i]
    if path is None:
        pts = [(ends[i, e], iso.PointType.GuidanceReferenceA), (ends[i, 1 - e], iso.PointType.GuidanceReferenceB)]
    else:
        ring = np.round(np.asarray(path, dtype=float), 7)
        ring = ring if e == 0 else ring[::-1]
        pts = (
            [(ring[0], iso.PointType.GuidanceReferenceA)]
            + [(q, iso.PointType.GuidancePoint) for q in ring[1:-1]]
            + [(ring[-1], iso.PointType.GuidanceReferenceB)]
        )
    lsg = iso.LineString(
        type=iso.LineStringType.GuidancePattern,
        width=width_mm,
        length=round(float(graph.length_m[i])),
        points=[conv.to_iso_point(Point(*q), kind) for q, kind in pts],
    )
    return iso.GuidancePattern(
        id=gpn_id,
        designator=_name(graph.line_ids[i]),
        type=iso.GuidancePatternType.AB if path is None else iso.GuidancePatternType.Curve,
        propagation_direction=iso.GuidancePatternPropagationDirection.NoPropagation,
        extension=iso.GuidancePatternExtension.NoExtensions,
        gnss_method=iso.GuidancePatternGNSSMethod.DesktopGeneratedData,
        line_strings=[lsg],
    )


def write_taskdata_zip(path: Path, task_data: iso.Iso11783TaskData) -> None:
    """The layout terminals expect: a folder ``TASKDATA/`` with an upper-case ``TASKDATA.XML``."""
    isoxml_to_zip(path, task_data, include_folder=True)
