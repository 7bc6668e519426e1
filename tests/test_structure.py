"""The codebase's shape (docs/ARCHITECTURE.md): subpackages import each other without a cycle,
the layers point one way, no function is over 80 lines; the command line's choices are the
library's; library errors never name a flag, the command line does."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "farmroute"


def _imports() -> dict[str, set[str]]:
    """Subpackage (or top-level module) → the farmroute subpackages it imports, anywhere in it."""
    edges: dict[str, set[str]] = defaultdict(set)
    for f in ROOT.rglob("*.py"):
        src = f.relative_to(ROOT).parts[0].removesuffix(".py")
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            names = []
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            for n in names:
                parts = n.split(".")
                if (
                    parts[0] == "farmroute"
                    and len(parts) > 1
                    and (ROOT / parts[1]).exists() | (ROOT / f"{parts[1]}.py").exists()
                ):
                    if parts[1] != src:
                        edges[src].add(parts[1])
    return edges


def _cycle(edges: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}

    def visit(n: str, path: list[str]) -> list[str] | None:
        state[n] = 1
        for m in sorted(edges.get(n, ())):
            if state.get(m) == 1:
                return path + [n, m]
            if m not in state:
                found = visit(m, path + [n])
                if found:
                    return found
        state[n] = 2
        return None

    for n in sorted(edges):
        if n not in state:
            found = visit(n, [])
            if found:
                return found
    return None


def test_no_import_cycle_between_subpackages():
    assert _cycle(_imports()) is None, " -> ".join(_cycle(_imports()) or [])


def test_the_cycle_finder_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) is not None
    assert _cycle({"a": {"b"}, "b": {"c"}}) is None


@pytest.mark.parametrize(
    "low, high",
    [
        ("problem", "solvers"),
        ("plan", "solvers"),
        ("plan", "dynamic"),
        ("nn", "solvers"),
        ("io", "geometry"),
        ("geometry", "problem"),
        ("problem", "app"),
        ("solvers", "app"),
        ("app", "cli"),
    ],
)
def test_layers_point_one_way(low, high):
    """A lower layer never imports a higher one (io → geometry → problem → solvers/nn/plan → app → cli)."""
    assert high not in _imports()[low]


def test_plan_depends_only_on_problem():
    assert _imports()["plan"] <= {"problem", "errors"}


def _body_lines(node: ast.FunctionDef | ast.AsyncFunctionDef, src: list[str]) -> int:
    """A function's lines of code: from the first statement after its docstring to its end,
    blank and comment lines not counted (a command's option declarations are its signature)."""
    body = node.body
    doc = isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
    start = body[0].end_lineno + 1 if doc and len(body) > 1 else body[0].lineno
    end = node.end_lineno or node.lineno
    return sum(1 for line in src[start - 1 : end] if line.strip() and not line.strip().startswith("#"))


def test_no_function_longer_than_80_lines():
    long = []
    for f in ROOT.rglob("*.py"):
        text = f.read_text(encoding="utf-8")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = _body_lines(node, text.splitlines())
                if n > 80:
                    long.append(f"{f.relative_to(ROOT)}:{node.lineno} {node.name} ({n} lines)")
    assert not long, long


def test_the_command_lines_choices_are_the_librarys():
    from farmroute import benchmark as bm
    from farmroute import benchmark_dynamic as bd
    from farmroute.app.generate import SOURCES
    from farmroute.cli import options
    from farmroute.io.fleet import HEADLAND_MODES
    from farmroute.plan.objective import OBJECTIVES, Objective
    from farmroute.plotting.web_map import BASEMAPS
    from farmroute.scenarios.generator import DEPOT_MODES

    assert tuple(options.Depot) == DEPOT_MODES
    assert tuple(options.Headland) == HEADLAND_MODES
    assert tuple(options.Source) == SOURCES
    assert tuple(options.Size) == tuple(bm.SIZES)
    assert tuple(options.Dynamic) == bd.MODES
    assert tuple(options.Basemap) == tuple(BASEMAPS)
    assert tuple(Objective) == OBJECTIVES
    assert tuple(options.TrainObjective) == (*OBJECTIVES, "all")


def test_every_setting_a_message_names_has_a_flag():
    """Every {opt:NAME} and param="NAME" in the library (and the names passed to parse_range and
    parse_formats) has a flag on the command line."""
    import re

    from farmroute.cli.options import FLAGS
    from farmroute.errors import KEYWORDS

    used = set(KEYWORDS) | {"plots", "vehicles", "format"}
    for f in ROOT.rglob("*.py"):
        if f.relative_to(ROOT).parts[0] == "cli":
            continue
        text = f.read_text(encoding="utf-8")
        used |= set(re.findall(r"\{opt:(\w+)\}", text)) | set(re.findall(r'param="(\w+)"', text))
    used.discard("NAME")  # the placeholder in docstrings
    assert len(used) > 20 and used <= set(FLAGS), used - set(FLAGS)
    assert all(f.startswith("--") for f in FLAGS.values())


def test_library_messages_name_settings_not_flags():
    """Outside the command line no string names a flag: messages say {opt:NAME}."""
    import re

    flag = re.compile(
        r"""["'][^"'\n]*(?<![\w-])--(?:width|headland|crs|at|out|force|solver|objective|remove-vehicle|add-plots|field|fleet|time-limit|no-fallback|hours|steps|resume|init|plots|vehicles|roads|no-free-travel|margin-m|private)\b"""
    )
    hits = []
    for f in ROOT.rglob("*.py"):
        rel = f.relative_to(ROOT)
        if rel.parts[0] == "cli" or rel.name == "benchmark.py" and rel.parts[0] == "app":
            continue  # the command line, and the reproducing command a benchmark writes
        for i, line in enumerate(f.read_text(encoding="utf-8").splitlines(), 1):
            s = line.strip()
            if s.startswith("#") or '"""' in s or s.startswith(("``", "-", "(")) or "'farmroute " in s:
                continue
            if flag.search(line):
                hits.append(f"{rel}:{i}: {s}")
    assert not hits, hits


def test_an_input_error_renders_settings_for_its_reader():
    from farmroute.cli.options import FLAGS
    from farmroute.errors import FallbackRefused, InputError

    exc = InputError("must be > 0 (got -1)", param="width_m", fix="give metres, e.g. {opt:width_m} 12")
    assert str(exc) == "width_m: must be > 0 (got -1). Fix: give metres, e.g. width_m 12."
    assert exc.render(FLAGS) == "--width: must be > 0 (got -1). Fix: give metres, e.g. --width 12."
    assert exc.item == "width_m" and exc.reason == "must be > 0 (got -1)"
    fb = FallbackRefused("jpds", "oga", "no checkpoint")
    assert "allow_fallback=False refuses that" in str(fb)
    assert "--no-fallback refuses that" in fb.render(FLAGS)


def test_the_plan_folder_lists_every_file_plan_writes(tmp_path):
    """PlanFolder's one list covers what 'farmroute plan' writes with every option."""
    from typer.testing import CliRunner

    from farmroute.cli import app
    from farmroute.outputs.plan_folder import FILES, PlanFolder

    samples = Path(__file__).resolve().parents[1] / "samples" / "synthetic"
    out = tmp_path / "p"
    r = CliRunner().invoke(
        app,
        [
            "plan",
            str(samples / "fields.geojson"),
            str(samples / "fleet.yaml"),
            "--objective",
            "distance",
            "--solver",
            "oga",
            "--time-limit",
            "0.3",
            "--plot-convergence",
            "--format",
            "geojson,isoxml,kml",
            "--out",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.output
    written = {p.name for p in out.iterdir()}
    assert written <= set(FILES), written - set(FILES)
    assert written >= set(FILES) - {"replan.json", "task_graph.npz"}  # the tables file: large farms only
    folder = PlanFolder.read(out)
    assert folder.plots()["features"] and folder.document("routes.geojson")["features"]


@pytest.mark.parametrize("name", ["time", "distance", "fuel"])
def test_minus_o_with_an_objective_name_is_refused(tmp_path, monkeypatch, name):
    """-o is --out since 0.2: 'plan … -o time' is refused instead of writing a folder called time."""
    from typer.testing import CliRunner

    from farmroute.cli import app
    from tests.conftest import assert_refused

    monkeypatch.chdir(tmp_path)
    samples = Path(__file__).resolve().parents[1] / "samples" / "synthetic"
    r = CliRunner().invoke(app, ["plan", str(samples / "fields.geojson"), str(samples / "fleet.yaml"), "-o", name])
    assert_refused(r, tmp_path / name, "-o/--out", f"--objective {name}")


def test_the_tests_folder_mirrors_the_package():
    """tests/<sub>/ holds the tests of farmroute/<sub>/; whole-project tests sit at the top."""
    tests = Path(__file__).resolve().parent
    subs = [p for p in tests.iterdir() if p.is_dir() and p.name not in ("data", "__pycache__")]
    assert subs, "no test subfolders"
    for p in subs:
        assert (ROOT / p.name).is_dir(), f"tests/{p.name}/ has no farmroute/{p.name}/"
        assert (p / "__init__.py").is_file() and any(p.glob("test_*.py")), p
