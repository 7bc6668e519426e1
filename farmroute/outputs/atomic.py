"""Output folders written atomically: into a temporary sibling folder, renamed at the end."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from farmroute.errors import InputError


def check_output_dir(out: str | Path, force: bool) -> Path:
    """Refuse an existing output folder unless ``force``; call before doing any work."""
    out = Path(out)
    if out.exists() and not force:
        raise InputError("output folder already exists", path=out,
                         fix="choose another --out or add --force to replace it")
    if out.exists() and not out.is_dir():
        raise InputError("output path exists and is not a folder", path=out, fix="choose another --out")
    return out


@contextmanager
def atomic_output_dir(out: str | Path, force: bool) -> Iterator[Path]:
    """Yield a temporary folder; on success it replaces ``out``, on failure it is removed."""
    out = check_output_dir(out, force)
    parent = out.resolve().parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=parent))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it 0700
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if out.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=parent))
        os.replace(out, old / "x")
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, out)


def write_json(path: Path, doc, compact: bool = False) -> None:
    """Write JSON; ``compact`` for large numeric documents (the task graph)."""
    with open(path, "w", encoding="utf-8") as f:
        # json.dumps uses the C encoder; json.dump streams in Python and is ~5x slower
        f.write(json.dumps(doc, separators=(",", ":")) if compact else json.dumps(doc, indent=2))
        f.write("\n")
