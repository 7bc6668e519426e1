"""Ctrl-C and killed parents: one line and exit code 130, nothing half-written, no orphan workers."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
from typer.testing import CliRunner

from farmroute.cli import INTERRUPTED, app
from farmroute.parallel import worker_pool
from tests.conftest import SAMPLES

linux = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc, sends POSIX signals")
runner = CliRunner()


def _farmroute() -> list[str]:
    """The venv's console script (``python -m farmroute`` where there is none)."""
    script = Path(sys.executable).parent / "farmroute"
    return [str(script)] if script.is_file() else [sys.executable, "-m", "farmroute"]


def _start(args, exe=None, **kw) -> subprocess.Popen:
    # SIGINT back to its default: a shell's background job (or nohup) would have it ignored
    return subprocess.Popen(
        [*(exe or _farmroute()), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        **kw,
    )


def _stat(pid: int) -> tuple[str, int, int] | None:
    """(state, ppid, start time) of a process, or None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()
    return fields[0], int(fields[1]), int(fields[19])


def _children(pid: int) -> dict[int, int]:
    """Child pid → start time, from every /proc/*/stat (a child of any of its threads counts)."""
    kids = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            st = _stat(int(d.name))
            if st and st[1] == pid:
                kids[int(d.name)] = st[2]
    return kids


def _alive(pid: int, start: int) -> bool:
    st = _stat(pid)
    return st is not None and st[2] == start and st[0] not in "ZX"  # a zombie has ended


def _wait_for_workers(p: subprocess.Popen, n: int, timeout: float = 20.0) -> dict[int, int]:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end and p.poll() is None:
        kids = _children(p.pid)
        if len(kids) >= n:
            return kids
        time.sleep(0.1)
    raise AssertionError(f"no {n} workers within {timeout} s (return code {p.poll()})")


def _interrupt_lines(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if "interrupted" in ln]


@linux
def test_ctrl_c_while_planning_writes_nothing(tmp_path):
    out = tmp_path / "plan"
    p = _start(
        [
            "plan",
            str(SAMPLES / "dk_farm" / "fields.geojson"),
            str(SAMPLES / "dk_farm" / "fleet.yaml"),
            "--objective",
            "time",
            "--solver",
            "ls",
            "--time-limit",
            "20",
            "--out",
            str(out),
        ],
        exe=[sys.executable, "-m", "farmroute"],
    )  # the entry point, farmroute.__main__.main
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(p.stderr), daemon=True)
    reader.start()
    t_end = time.monotonic() + 10
    while time.monotonic() < t_end and not any("plot(s) around" in ln for ln in lines):  # the field is read
        time.sleep(0.05)
    time.sleep(1.0)  # solving now
    assert p.poll() is None
    p.send_signal(signal.SIGINT)
    rc = p.wait(timeout=10)
    reader.join(5)
    stderr = "".join(lines)
    assert rc == 130, stderr
    assert stderr.splitlines()[-1] == INTERRUPTED and _interrupt_lines(stderr) == [INTERRUPTED], stderr
    assert "Traceback" not in stderr and "Aborted" not in stderr
    assert not out.exists() and list(tmp_path.iterdir()) == []  # no .plan.*.tmp either


@linux
def test_ctrl_c_to_the_group_stops_the_workers_too(tmp_path):
    """A terminal's Ctrl-C reaches every process of the group: the workers stay quiet, the
    parent ends them and prints the one line, at once (not after the current tasks)."""
    out = tmp_path / "set"
    p = _start(["generate", "--count", "200", "--workers", "2", "--out", str(out)], start_new_session=True)
    try:
        kids = _wait_for_workers(p, 2)
        time.sleep(0.5)
        t0 = time.monotonic()
        os.killpg(p.pid, signal.SIGINT)
        _, stderr = p.communicate(timeout=10)
        assert time.monotonic() - t0 < 5
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, stderr
    assert _interrupt_lines(stderr) == [INTERRUPTED] and "Traceback" not in stderr, stderr
    assert not any(_alive(pid, start) for pid, start in kids.items())
    assert not out.exists() and list(tmp_path.iterdir()) == []


@linux
def test_workers_end_when_the_parent_is_killed(tmp_path):
    p = _start(["generate", "--count", "200", "--workers", "2", "--out", str(tmp_path / "set")])
    kids = {}
    try:
        kids = _wait_for_workers(p, 2)
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=5)
        t_end = time.monotonic() + 5
        while time.monotonic() < t_end and any(_alive(pid, start) for pid, start in kids.items()):
            time.sleep(0.05)
        assert not [pid for pid, start in kids.items() if _alive(pid, start)], "orphaned workers"
    finally:
        p.stdout.close()
        p.stderr.close()
        for pid, start in kids.items():  # only ours, by pid
            if _alive(pid, start):
                os.kill(pid, signal.SIGKILL)


# ---------------------------------------------------------------- the pool itself (in-process)

_FLAG: list = []


def _remember(value):
    _FLAG.append(value)


def _flag_and_parent():
    return _FLAG, os.getppid(), signal.getsignal(signal.SIGINT)


def test_worker_pool_chains_the_initializer_and_ignores_ctrl_c():
    with worker_pool(max_workers=1, initializer=_remember, initargs=(42,)) as pool:
        flag, ppid, handler = pool.submit(_flag_and_parent).result(timeout=30)
    assert flag == [42] and ppid == os.getpid() and handler == signal.SIG_IGN


def test_worker_pool_terminates_its_workers_when_the_block_fails():
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        with worker_pool(max_workers=2) as pool:
            futures = [pool.submit(time.sleep, 30) for _ in range(4)]
            futures[0].running() or time.sleep(0.5)
            procs = list(pool._processes.values())
            raise KeyboardInterrupt
    assert time.monotonic() - t0 < 10
    gone = time.monotonic() + 5  # the executor's thread reaps them concurrently
    while any(p.is_alive() for p in procs) and time.monotonic() < gone:
        time.sleep(0.05)
    assert procs and not any(p.is_alive() for p in procs)
    import concurrent.futures

    concurrent.futures.wait(futures, timeout=5)  # the executor marks them broken from its own thread
    assert all(f.done() for f in futures)


# ---------------------------------------------------------------- the messages (CliRunner)


def test_interrupt_message_and_exit_code(tmp_path, monkeypatch):
    import farmroute.app.plan as pipeline

    def interrupted(*a, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(pipeline, "plan_field", interrupted)
    out = tmp_path / "p"
    r = runner.invoke(
        app,
        [
            "plan",
            str(SAMPLES / "dk_farm" / "fields.geojson"),
            str(SAMPLES / "dk_farm" / "fleet.yaml"),
            "--out",
            str(out),
        ],
    )
    assert r.exit_code == 130, (r.stdout, r.stderr, r.exception)
    assert r.stderr == INTERRUPTED + "\n"
    assert not out.exists()


def test_interrupted_training_says_the_checkpoint_is_kept(tmp_path, monkeypatch):
    import farmroute.nn.train as train

    data = tmp_path / "data"
    data.mkdir()
    (data / "dataset.npz").write_bytes(b"")
    out = tmp_path / "run"

    def run(progress):
        out.mkdir()
        (out / "checkpoint.pt").write_bytes(b"")
        raise KeyboardInterrupt

    fake = SimpleNamespace(state=SimpleNamespace(step=0, pretrain_step=0), run=run)
    monkeypatch.setattr(train, "trainer_from", lambda *a, **kw: fake)
    r = runner.invoke(app, ["train", "--objective", "time", "--steps", "5", "--data", str(data), "--out", str(out)])
    assert r.exit_code == 130, (r.stdout, r.stderr, r.exception)
    assert (
        r.stderr == f"interrupted; the last checkpoint is kept in {out / 'checkpoint.pt'} "
        f"(continue with --resume {out / 'checkpoint.pt'})\n"
    )
