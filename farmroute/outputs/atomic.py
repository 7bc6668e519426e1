"""Output folders written atomically: into a temporary sibling folder, renamed at the end."""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from farmroute.errors import InputError
from farmroute.outputs.plan_folder import FILES as PLAN_FOLDER_FILES

# Every file name any farmroute command writes into an output folder (``scenarios`` is the one
# folder, checked inside by ``foreign_entries``). ``--force`` replaces a folder only if it holds
# nothing else, so that it never deletes a user's own files.
OUTPUT_NAMES = frozenset(PLAN_FOLDER_FILES) | {
    "lines.geojson",  # lines
    "lines.png",
    "compare.csv",  # compare
    "compare.json",
    "compare.png",
    "scenarios",  # generate
    "manifest.json",
    "dataset.npz",
    "benchmark.md",  # benchmark
    "benchmark.csv",
    "benchmark.json",
    "benchmark.png",
}


# What ``farmroute generate`` writes under scenarios/: numbered folders (0000, 0001, …; at least
# four digits) holding these two files (farmroute/scenarios/dataset.py generate_set).
SCENARIO_DIR = re.compile(r"[0-9]{4,}")
SCENARIO_FILES = frozenset({"fields.geojson", "fleet.yaml"})


def _plain_file(p: Path) -> bool:
    return p.is_file() and not p.is_symlink()


def _plain_dir(p: Path) -> bool:
    return p.is_dir() and not p.is_symlink()


def foreign_entries(out: Path) -> list[str]:
    """What ``--force`` would delete in ``out`` that farmroute did not write, as paths relative to
    ``out`` (folders with a trailing ``/``; a foreign folder is named, not looked into).

    Allowed: the files of OUTPUT_NAMES, as plain files, and a ``scenarios/`` folder exactly as
    ``farmroute generate`` writes it. Anything else is foreign: other names, a folder (or link) with
    an output file's name, a file named ``scenarios``, a user's file inside ``scenarios/0003/``.
    """

    def name(p: Path) -> str:
        rel = p.relative_to(out).as_posix()
        return rel + "/" if p.is_dir() and not p.is_symlink() else rel

    foreign = []
    for p in sorted(out.iterdir()):
        if p.name != "scenarios":
            if p.name not in OUTPUT_NAMES or not _plain_file(p):
                foreign.append(name(p))
            continue
        if not _plain_dir(p):
            foreign.append(name(p))
            continue
        for s in sorted(p.iterdir()):
            if not (SCENARIO_DIR.fullmatch(s.name) and _plain_dir(s)):
                foreign.append(name(s))
                continue
            foreign.extend(name(f) for f in sorted(s.iterdir()) if f.name not in SCENARIO_FILES or not _plain_file(f))
    return foreign


def check_output_dir(out: str | Path, force: bool, inputs: tuple = ()) -> Path:
    """Refuse an existing output folder unless ``force``; call before doing any work.

    Even with ``force``, a folder that holds anything farmroute did not write (see
    ``foreign_entries``; nested folders are looked into), or the inputs, or that is the current
    folder, is refused.
    """
    out = Path(out)
    if not out.exists():
        return out
    if not out.is_dir():
        raise InputError("output path exists and is not a folder", path=out, fix="choose another {opt:out}")
    if not force:
        raise InputError(
            "output folder already exists", path=out, fix="choose another {opt:out} or add {opt:force} to replace it"
        )
    resolved = out.resolve()
    if resolved == Path.cwd().resolve() or resolved in Path.cwd().resolve().parents:
        raise InputError(
            "refusing to replace the current folder (or one above it)", path=out, fix="give {opt:out} a new folder"
        )
    for f in inputs:
        if f is not None and resolved in Path(f).resolve().parents:
            raise InputError(
                f"the output folder holds the input file {Path(f).name}",
                path=out,
                fix="give {opt:out} a folder of its own",
            )
    foreign = foreign_entries(out)
    if foreign:
        raise InputError(
            f"{{opt:force}} would delete files farmroute did not write ({', '.join(foreign[:3])}"
            f"{', …' if len(foreign) > 3 else ''})",
            path=out,
            fix="give {opt:out} a folder of its own",
        )
    return out


@contextmanager
def atomic_output_dir(out: str | Path, force: bool, inputs: tuple = ()) -> Iterator[Path]:
    """Yield a temporary folder; on success it replaces ``out``, on failure it is removed.

    Any failure, KeyboardInterrupt (Ctrl-C) included, removes the temporary folder and leaves
    the previous ``out`` as it was.
    """
    out = check_output_dir(out, force, inputs)
    parent = out.resolve().parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=parent))
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it 0700
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    try:
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=parent))
            os.replace(out, old / "x")
        os.replace(tmp, out)
    except BaseException as exc:  # OSError, or Ctrl-C between the two renames
        if old is not None and (old / "x").exists() and not out.exists():
            os.replace(old / "x", out)  # put the previous folder back
        shutil.rmtree(tmp, ignore_errors=True)
        if not isinstance(exc, OSError):
            raise
        raise InputError(
            f"cannot write the output folder ({exc.strerror})", path=out, fix="choose another {opt:out}"
        ) from None
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def write_json(path: Path, doc, compact: bool = False) -> None:
    """Write JSON; ``compact`` for large numeric documents (the task graph)."""
    with open(path, "w", encoding="utf-8") as f:
        # json.dumps uses the C encoder; json.dump streams in Python and is ~5x slower
        f.write(json.dumps(doc, separators=(",", ":")) if compact else json.dumps(doc, indent=2))
        f.write("\n")
