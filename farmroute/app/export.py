"""``farmroute export``: a written plan folder → ISOXML TaskData, KML, the interactive map."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from farmroute.errors import InputError
from farmroute.outputs.atomic import atomic_output_dir
from farmroute.outputs.plan_folder import PlanFolder

EXPORT_FORMATS = ("isoxml", "kml", "html")


def export_plan_dir(
    plan_dir: str | Path,
    formats: list[str],
    out: str | Path | None = None,
    force: bool = False,
    basemap: str | None = None,
) -> tuple[Path, list[str]]:
    """Export a written plan folder (``formats`` of EXPORT_FORMATS): into the folder itself, or
    into a new folder ``out``. An existing file is replaced only with ``force``; nothing is left
    half-written (every file goes to a temporary folder first)."""
    from farmroute.outputs.exports import EXPORT_FILES, write_exports

    folder = PlanFolder.read(plan_dir)
    plan_dir = Path(plan_dir)
    plots_fc = folder.plots()
    routes_fc = folder.document("routes.geojson")
    farm = str(plots_fc.get("name") or plan_dir.resolve().name)

    def write(into: Path) -> list[str]:
        try:
            return write_exports(
                into, formats, folder.graph, folder.summary, plots_fc, routes_fc, farm, basemap=basemap
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(
                f"damaged plan files ({type(exc).__name__}: {exc})", path=plan_dir, fix="plan again"
            ) from None

    if out is not None:
        with atomic_output_dir(out, force, ()) as tmp:
            written = write(tmp)
        return Path(out), written
    existing = [n for n in (EXPORT_FILES[f] for f in formats) if (plan_dir / n).exists()]
    if existing and not force:
        raise InputError(
            f"{', '.join(existing)} already exist(s)",
            path=plan_dir,
            fix="add {opt:force} to replace, or give {opt:out} a new folder",
        )
    tmp = Path(tempfile.mkdtemp(prefix=".export.", suffix=".tmp", dir=plan_dir))
    try:
        written = write(tmp)
        for n in written:
            os.replace(tmp / n, plan_dir / n)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return plan_dir, written
