"""A scenario set on disk: one folder per scenario (fields.geojson + fleet.yaml), a manifest,
and every task graph in one compact ``dataset.npz`` for fast loading by training and benchmarks.

The npz is written with fixed zip timestamps, so the same seed gives the same bytes.
"""

from __future__ import annotations

import io
import json
import logging
import zipfile
from dataclasses import asdict
from pathlib import Path

import numpy as np

from farmroute.io.fleet import HEADLAND_MODES
from farmroute.parallel import task_pool
from farmroute.problem.task_graph import Resources, TaskGraph, Vehicle
from farmroute.scenarios.generator import ScenarioSpec, scenario_texts

DATASET_SCHEMA = "farmroute.dataset/1"
RESOURCES_SCHEMA = "farmroute.dataset-resources/1"
RESOURCES_FILE = "resources.json"  # per scenario its tanks and shifts (task_graph.json's "resources"), or null


def _one(args):
    seed, index, spec = args
    log = logging.getLogger("farmroute")
    level = log.level
    log.setLevel(logging.ERROR)  # skipped plots etc. are expected here, not news
    try:
        field_text, fleet_text, problem = scenario_texts(seed, index, spec)
    finally:
        log.setLevel(level)
    g = problem.graph
    return (
        index,
        field_text,
        fleet_text,
        {
            "D": g.D.astype(np.float32),
            "O": g.O.astype(np.float32),
            "E": g.E.astype(np.float32),
            "length_m": g.length_m.astype(np.float32),
            "heading_deg": g.heading_deg.astype(np.float32),
            "plot": np.array([sorted(set(g.line_plot)).index(p) for p in g.line_plot], dtype=np.int16),
            "headland": g.is_headland.astype(np.int8),
            "vehicles": np.array(
                [[v.work_speed_mps, v.transfer_speed_mps, v.work_fuel_lps, v.transfer_fuel_lps] for v in g.vehicles],
                dtype=np.float64,
            ),
            "resources": None if g.resources is None else g.resources.to_json_dict(),
            "meta": {
                "lines": g.n_lines,
                "vehicles": g.n_vehicles,
                "plots": len(set(g.line_plot)),
                "width_m": g.working_width_m,
                "turning_radius_m": g.turning_radius_m,
                "crs": g.crs,
                "headland": g.headland,
            },
        },
    )


def _one_task(job, _shared):
    return _one(job)


def generate_set(
    out: Path, count: int, seed: int, spec: ScenarioSpec, workers: int = 2, progress=None, scheduler: str | None = None
) -> dict:
    """Write ``count`` scenarios into ``out`` (which must be new or empty) and return the manifest.
    ``scheduler``: where they are made (:func:`farmroute.parallel.task_pool`); the same files
    wherever they are made."""
    jobs = [(seed, i, spec) for i in range(count)]
    results = [None] * count
    if scheduler or (workers > 1 and count > 1):
        with task_pool(workers, scheduler) as pool:
            for r in pool.map(_one_task, jobs, chunksize=max(1, min(32, count // (4 * workers) or 1))):
                results[r[0]] = r
                if progress:
                    progress()
    else:
        for j in jobs:
            r = _one(j)
            results[r[0]] = r
            if progress:
                progress()
    width = max(4, len(str(count - 1)))
    for index, field_text, fleet_text, _ in results:
        d = out / "scenarios" / f"{index:0{width}d}"
        d.mkdir(parents=True, exist_ok=True)
        (d / "fields.geojson").write_text(field_text, encoding="utf-8")
        (d / "fleet.yaml").write_text(fleet_text, encoding="utf-8")
    arrays = [r[3] for r in results]
    write_dataset(out / "dataset.npz", arrays)
    if any(a["resources"] is not None for a in arrays):  # tanks and shifts, beside the npz
        doc = {"schema": RESOURCES_SCHEMA, "scenarios": [a["resources"] for a in arrays]}
        (out / RESOURCES_FILE).write_text(json.dumps(doc) + "\n", encoding="utf-8")
    manifest = {
        "schema": DATASET_SCHEMA,
        "seed": seed,
        "count": count,
        "spec": asdict(spec),
        "scenarios": [{"id": f"{i:0{width}d}", **a["meta"]} for i, a in enumerate(arrays)],
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
    return manifest


def _concat(arrays, key):
    parts = [np.asarray(a[key]).reshape(-1) for a in arrays]
    offsets = np.concatenate([[0], np.cumsum([len(p) for p in parts])]).astype(np.int64)
    return np.concatenate(parts), offsets


def write_dataset(path: Path, arrays: list[dict]) -> None:
    """Flat arrays + offsets per field, in a zip with fixed timestamps (deterministic bytes)."""
    payload = {
        "n_lines": np.array([a["meta"]["lines"] for a in arrays], dtype=np.int32),
        "n_vehicles": np.array([a["meta"]["vehicles"] for a in arrays], dtype=np.int32),
        "width_m": np.array([a["meta"]["width_m"] for a in arrays], dtype=np.float32),
        "turning_radius_m": np.array([a["meta"]["turning_radius_m"] for a in arrays], dtype=np.float32),
        "headland_mode": np.array([HEADLAND_MODES.index(a["meta"]["headland"]) for a in arrays], dtype=np.int8),
    }
    for key in ("D", "O", "E", "length_m", "heading_deg", "plot", "vehicles", "headland"):
        flat, offsets = _concat(arrays, key)
        payload[key] = flat
        payload[f"{key}_offsets"] = offsets
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name in sorted(payload):
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(payload[name]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, buf.getvalue())


class Dataset:
    """Task graphs of a set, loaded lazily from ``dataset.npz`` (float32 tables)."""

    def __init__(self, path: str | Path):
        with np.load(path, allow_pickle=False) as z:
            self._z = {k: z[k] for k in z.files}
        self.n_lines = self._z["n_lines"]
        self.n_vehicles = self._z["n_vehicles"]
        self._rounds = "headland_mode" in self._z  # sets written before the headland rounds: lines only
        res = Path(path).with_name(RESOURCES_FILE)
        self._resources = json.loads(res.read_text(encoding="utf-8"))["scenarios"] if res.exists() else None

    def __len__(self) -> int:
        return len(self.n_lines)

    def _get(self, key, i):
        off = self._z[f"{key}_offsets"]
        return self._z[key][off[i] : off[i + 1]]

    def graph(self, i: int) -> TaskGraph:
        n, m = int(self.n_lines[i]), int(self.n_vehicles[i])
        veh = self._get("vehicles", i).reshape(m, 4)
        plots = self._get("plot", i)
        return TaskGraph(
            crs="EPSG:32632",
            line_ids=tuple(f"L{j:04d}" for j in range(n)),
            line_plot=tuple(f"P{int(p) + 1}" for p in plots),
            length_m=self._get("length_m", i).astype(float),
            heading_deg=self._get("heading_deg", i).astype(float),
            entrances_lonlat=np.zeros((n, 2, 2)),
            vehicles=tuple(Vehicle(f"V{k + 1}", *map(float, veh[k]), (0.0, 0.0), (0.0, 0.0)) for k in range(m)),
            D=self._get("D", i).reshape(n, n, 2, 2).astype(float),
            O=self._get("O", i).reshape(m, n, 2).astype(float),
            E=self._get("E", i).reshape(m, n, 2).astype(float),
            working_width_m=float(self._z["width_m"][i]),
            turning_radius_m=float(self._z["turning_radius_m"][i]),
            task_kind=tuple("headland" if h else "line" for h in self._get("headland", i)) if self._rounds else (),
            headland=HEADLAND_MODES[int(self._z["headland_mode"][i])] if self._rounds else "skip",
            resources=None
            if self._resources is None or self._resources[i] is None
            else Resources.from_json_dict(self._resources[i], n, m),
        )
