"""``lines.geojson``: working lines, entrances, working areas and the drivable network (WGS84)."""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import mapping
from shapely.geometry.polygon import orient

from farmroute.geometry.field import FieldModel
from farmroute.geometry.network import EDGE_CORRIDOR
from farmroute.problem.task_graph import TaskGraph

DECIMALS = 7


def _geom(g) -> dict:
    g = shapely.set_precision(g, 10**-DECIMALS)
    if g.geom_type in ("Polygon", "MultiPolygon"):
        g = (
            shapely.MultiPolygon([orient(p, 1.0) for p in shapely.get_parts(g)])
            if g.geom_type == "MultiPolygon"
            else orient(g, 1.0)
        )
    return mapping(g)


def _feature(geom, **props) -> dict:
    return {"type": "Feature", "properties": props, "geometry": _geom(geom)}


def lines_feature_collection(model: FieldModel, graph: TaskGraph) -> dict:
    fr = model.frame
    feats = []
    for p in model.plots:
        feats.append(
            _feature(
                fr.unproject(p.polygon),
                kind="plot",
                plot=p.id,
                area_ha=round(p.area_ha, 4),
                headland_width_m=p.headland_m,
                skipped=p.skipped,
            )
        )
        for k, piece in enumerate(p.pieces):
            feats.append(
                _feature(
                    fr.unproject(piece), kind="working_area", plot=p.id, piece=k, area_ha=round(piece.area / 1e4, 4)
                )
            )
    for i, lid in enumerate(graph.line_ids):
        ent = graph.entrances_lonlat[i]
        path = graph.work_path_lonlat[i]
        feats.append(
            _feature(
                shapely.LineString(ent if path is None else path),
                kind="working_line" if graph.task_kind[i] == "line" else "headland_round",
                id=lid,
                plot=graph.line_plot[i],
                length_m=round(float(graph.length_m[i]), 3),
                heading_deg=round(float(graph.heading_deg[i]), 3),
            )
        )
        for e in (0, 1):
            feats.append(_feature(shapely.Point(ent[e]), kind="entrance", line=lid, entrance=e))
    net = model.network
    for e in model.paths.drawn_edges():
        if net.edge_kind[e] == EDGE_CORRIDOR:
            continue
        xy = net.edge_geometry(int(e))
        extra = {}
        c = int(net.edge_chain[e])
        if c >= 0 and c < len(net.chain_highway) and net.chain_highway[c] is not None:
            extra = {"highway": net.chain_highway[c] or None, "maxspeed_kmh": net.chain_maxspeed_kmh[c]}
        elif net.edge_free_m[e] > 0:
            extra = {"cross_country_m": round(float(net.edge_free_m[e]), 1)}
        feats.append(
            _feature(
                shapely.LineString(fr.lonlat(xy)),
                kind="network",
                length_m=round(float(net.edge_length_m[e]), 3),
                **extra,
            )
        )
    for q, (lon, lat) in enumerate(model.points_lonlat):
        kind = "depot" if q == model.depot_index else "vehicle_point"
        feats.append(_feature(shapely.Point(lon, lat), kind=kind))
    feats += _gate_features(model)
    return {"type": "FeatureCollection", "features": feats}


def _gate_features(model: FieldModel) -> list[dict]:
    plots = model.active_plots
    return [
        _feature(shapely.Point(*model.frame.lonlat(xy)[0]), kind="gate", plot=plots[int(p)].id)
        for xy, p in zip(model.gates.xy, model.gates.plot)
    ]


def plots_feature_collection(model: FieldModel) -> dict:
    """``plots.geojson`` of a plan folder: the plot boundaries (holes included) and working areas,
    the depot and the vehicle start/end points, the roads (class, speed limit, name) and the
    gates, so that exports (ISOXML, KML, map.html) can be made from the folder alone."""
    fr = model.frame
    feats = []
    for p in model.plots:
        feats.append(
            _feature(
                fr.unproject(p.polygon),
                kind="plot",
                plot=p.id,
                area_ha=round(p.area_ha, 4),
                headland_width_m=p.headland_m,
                heading_deg=None if p.bearing_true_deg is None else round(p.bearing_true_deg, 3),
                skipped=p.skipped,
            )
        )
        for k, piece in enumerate(p.pieces):
            feats.append(
                _feature(
                    fr.unproject(piece), kind="working_area", plot=p.id, piece=k, area_ha=round(piece.area / 1e4, 4)
                )
            )
    for q, (lon, lat) in enumerate(model.points_lonlat):
        kind = "depot" if q == model.depot_index else "vehicle_point"
        feats.append(_feature(shapely.Point(lon, lat), kind=kind))
    for r in model.roads:
        props = {"highway": r.highway, "maxspeed_kmh": r.maxspeed_kmh, "name": r.name}
        feats.append(_feature(fr.unproject(r.line), kind="road", **props))
    feats += _gate_features(model)
    return {"type": "FeatureCollection", "features": feats}


def plot_summary_rows(model: FieldModel) -> list[dict]:
    """Per plot: area, working direction, number of lines, total and dropped line length."""
    rows = []
    for p in model.plots:
        lines = p.lines
        rows.append(
            {
                "plot": p.id,
                "area_ha": p.area_ha,
                "headland_m": p.headland_m,
                "worked_ha": p.working_area_ha,
                "heading_deg": None if p.bearing_true_deg is None else p.bearing_true_deg % 180.0,
                "lines": (lines.count if p.has_lines and lines is not None else 0)
                + (0 if p.rounds is None else len(p.rounds.cores)),  # a small plot's core line is a line
                "rounds": 0 if p.rounds is None else len(p.rounds.rings),
                "length_m": 0.0 if lines is None else float(np.sum(lines.length_m)),
                "dropped_m": 0.0 if lines is None else lines.dropped_length_m,
                "skipped": p.skipped,
            }
        )
    return rows
