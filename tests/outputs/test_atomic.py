"""The atomic output writer: --force looks into nested folders; a failure keeps the old folder."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from farmroute.app import benchmark as app_bench
from farmroute.cli import app
from farmroute.errors import InputError
from farmroute.outputs.atomic import atomic_output_dir, check_output_dir, foreign_entries

runner = CliRunner()


def _write_benchmark_dir(out, md, doc, rows, fields, chart, objs, force):
    """The benchmark folder writer (farmroute.app.benchmark.write) with a report of these parts."""
    app_bench.write(app_bench.BenchmarkReport(md, doc, rows, fields, chart, 0.0), out, force, objs)


def _scenario_set(out: Path, ids=("0000", "0001", "0002", "0003")) -> Path:
    """A folder shaped as 'farmroute generate' writes it (contents are placeholders)."""
    for i in ids:
        d = out / "scenarios" / i
        d.mkdir(parents=True)
        (d / "fields.geojson").write_text("{}")
        (d / "fleet.yaml").write_text("old: true\n")
    (out / "manifest.json").write_text('{"old": true}\n')
    (out / "dataset.npz").write_bytes(b"old")
    return out


def _snapshot(root: Path) -> dict:
    return {p.relative_to(root).as_posix(): (p.read_bytes() if p.is_file() else None) for p in sorted(root.rglob("*"))}


def _no_temp_beside(out: Path) -> bool:
    return not [p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]


def test_a_generated_set_may_be_replaced(tmp_path):
    out = _scenario_set(tmp_path / "set", ids=("0000", "0001", "12345"))
    assert foreign_entries(out) == []
    assert check_output_dir(out, True) == out


def test_a_user_file_inside_a_scenario_folder_is_refused_and_nothing_deleted(tmp_path):
    out = _scenario_set(tmp_path / "set")
    (out / "scenarios" / "0003" / "notes.txt").write_text("mine")
    before = _snapshot(out)
    with pytest.raises(InputError, match="scenarios/0003/notes.txt"):
        check_output_dir(out, True)
    r = runner.invoke(app, ["generate", "--count", "1", "--workers", "1", "--out", str(out), "--force"])
    assert r.exit_code == 2, (r.stderr, r.exception)
    assert "--force would delete files farmroute did not write" in r.stderr
    assert "scenarios/0003/notes.txt" in r.stderr
    assert _snapshot(out) == before and _no_temp_beside(out)


@pytest.mark.parametrize(
    "make, name",
    [
        (lambda o: (o / "map.png").mkdir(), "map.png/"),  # an output name, as a folder
        (
            lambda o: (
                (o / "scenarios" / "0001" / "fleet.yaml").unlink() or (o / "scenarios" / "0001" / "fleet.yaml").mkdir()
            ),
            "scenarios/0001/fleet.yaml/",
        ),
        (lambda o: (o / "scenarios" / "0002.txt").write_text(""), "scenarios/0002.txt"),
        (lambda o: (o / "scenarios" / "best").mkdir(), "scenarios/best/"),
        (lambda o: (o / "scenarios" / "007").mkdir(), "scenarios/007/"),  # not what generate names
        (lambda o: (o / "scenarios" / "0001" / "sub").mkdir(), "scenarios/0001/sub/"),
        (lambda o: (o / "mine.txt").write_text(""), "mine.txt"),
    ],
)
def test_anything_else_is_refused(tmp_path, make, name):
    out = _scenario_set(tmp_path / "set")
    make(out)
    assert foreign_entries(out) == [name]
    with pytest.raises(InputError, match="did not write"):
        check_output_dir(out, True)


def test_a_file_named_scenarios_is_refused(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "scenarios").write_text("")
    (out / "benchmark.md").write_text("")
    assert foreign_entries(out) == ["scenarios"]


def test_a_link_is_refused(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (tmp_path / "elsewhere.png").write_bytes(b"x")
    (out / "map.png").symlink_to(tmp_path / "elsewhere.png")
    assert foreign_entries(out) == ["map.png"]


def test_generate_failing_while_writing_keeps_the_old_set(tmp_path, monkeypatch):
    import farmroute.scenarios.dataset as dataset

    out = _scenario_set(tmp_path / "set")
    before = _snapshot(out)

    def broken(path, arrays):
        path.write_bytes(b"half")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(dataset, "write_dataset", broken)
    r = runner.invoke(app, ["generate", "--count", "1", "--workers", "1", "--out", str(out), "--force"])
    assert r.exit_code != 0 and isinstance(r.exception, OSError)
    assert _snapshot(out) == before and _no_temp_beside(out)


def test_generate_replaces_the_old_set_with_force(tmp_path):
    out = _scenario_set(tmp_path / "set")
    r = runner.invoke(app, ["generate", "--count", "1", "--workers", "1", "--out", str(out), "--force"])
    assert r.exit_code == 0, r.stderr
    assert json.loads((out / "manifest.json").read_text())["count"] == 1
    assert sorted(p.name for p in (out / "scenarios").iterdir()) == ["0000"] and _no_temp_beside(out)


def _old_benchmark(out: Path) -> Path:
    out.mkdir()
    for n in ("benchmark.md", "benchmark.csv", "benchmark.json", "benchmark.png"):
        (out / n).write_text(f"old {n}")
    return out


def test_benchmark_failing_while_writing_keeps_the_old_folder(tmp_path, monkeypatch):
    import farmroute.benchmark as bm

    out = _old_benchmark(tmp_path / "bench")
    before = _snapshot(out)

    def broken(path, chart, objs):
        path.write_bytes(b"half")
        raise RuntimeError("the chart failed")

    monkeypatch.setattr(bm, "bar_chart", broken)
    with pytest.raises(RuntimeError, match="the chart failed"):
        _write_benchmark_dir(out, "# new", {"new": True}, [{"a": 1}], ["a"], {"table": []}, ["time"], True)
    assert _snapshot(out) == before and _no_temp_beside(out)
    with pytest.raises(KeyboardInterrupt):  # Ctrl-C while writing: the same
        with atomic_output_dir(out, True) as tmp:
            (tmp / "benchmark.md").write_text("new")
            raise KeyboardInterrupt
    assert _snapshot(out) == before and _no_temp_beside(out)


def test_benchmark_folder_replaced_when_complete(tmp_path):
    out = _old_benchmark(tmp_path / "bench")
    _write_benchmark_dir(out, "# new", {"new": True}, [{"a": 1}], ["a"], None, ["time"], True)
    assert (out / "benchmark.md").read_text() == "# new" and not (out / "benchmark.png").exists()
    assert json.loads((out / "benchmark.json").read_text()) == {"new": True} and _no_temp_beside(out)
    with pytest.raises(InputError, match="already exists"):  # without --force
        _write_benchmark_dir(out, "# newer", {}, [], ["a"], None, ["time"], False)
    assert (out / "benchmark.md").read_text() == "# new"
