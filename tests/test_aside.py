"""farmroute.parallel.aside: a function run in a second process while the block runs (the plan
folder's maps), its error raised at the block's end, its worker ended at once when the block
fails, and inline without a second core."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

import farmroute.parallel as parallel


def _write_pid(path: Path, wait_s: float = 0.0) -> None:
    time.sleep(wait_s)
    path.write_text(str(os.getpid()))


def _fail() -> None:
    raise ValueError("drawing failed")


def test_aside_runs_in_another_process_alongside_the_block(tmp_path, monkeypatch):
    monkeypatch.setattr(parallel, "spare_core", lambda: True)
    out = tmp_path / "pid"
    t0 = time.perf_counter()
    with parallel.aside(_write_pid, out, 0.5):
        assert not out.exists()  # the block does not wait for it
        time.sleep(0.5)
    assert time.perf_counter() - t0 < 0.5 + 0.5 + 0.8  # the two half seconds overlapped
    assert out.read_text() != str(os.getpid())


def test_asides_error_is_raised_at_the_blocks_end(monkeypatch):
    monkeypatch.setattr(parallel, "spare_core", lambda: True)
    ran = []
    with pytest.raises(ValueError, match="drawing failed"):
        with parallel.aside(_fail):
            ran.append(True)
    assert ran == [True]


def test_a_failing_block_ends_the_worker_at_once(tmp_path, monkeypatch):
    monkeypatch.setattr(parallel, "spare_core", lambda: True)
    out = tmp_path / "pid"
    t0 = time.perf_counter()
    with pytest.raises(KeyError):
        with parallel.aside(_write_pid, out, 30.0):
            raise KeyError("the block fails")
    assert time.perf_counter() - t0 < 10.0
    assert not out.exists()


def test_without_a_second_core_it_runs_first_in_this_process(tmp_path, monkeypatch):
    monkeypatch.setattr(parallel, "spare_core", lambda: False)
    out = tmp_path / "pid"
    with parallel.aside(_write_pid, out):
        assert out.read_text() == str(os.getpid())
