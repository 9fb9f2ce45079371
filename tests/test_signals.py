"""SIGTERM is handled as Ctrl-C (parts kept, the resume hint, exit 143), and no process a run
started (loky's workers, loky's and multiprocessing's resource trackers) outlives it: measured
with psutil on a real `smfbench run --jobs 2` subprocess.

The deadlines are generous (the machine may be loaded); loky's idle workers would otherwise
live 300 s, orphans of a SIGTERM-killed run too, so the tests tell the two apart by far. The
measured times are printed (`pytest -s`)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pandas as pd
import psutil
import pytest

from conftest import CONFIGS, ROOT, as_a_terminal_foreground_job

GAUSSIAN = str(CONFIGS / "gaussian.yaml")
DEADLINE_S = 30.0  # for the processes to end once the run has ended (loky's idle wait is 300 s)


def _alive(p: psutil.Process) -> bool:
    try:
        return p.is_running() and p.status() != psutil.STATUS_ZOMBIE
    except psutil.Error:
        return False


class Watched:
    """A `python -m smfbench` subprocess and every descendant seen while it ran."""

    def __init__(self, args: list[str]) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "smfbench", *args],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.main = psutil.Process(self.proc.pid)
        self.seen: dict[int, psutil.Process] = {}
        self.cmd: dict[int, str] = {}  # the last command line read while alive

    def poll(self) -> bool:
        """Record the current descendants; whether the command is still running."""
        try:
            children = self.main.children(recursive=True)
        except psutil.Error:
            children = []
        for c in children:
            self.seen.setdefault(c.pid, c)
            self.cmd[c.pid] = _cmdline(c) or self.cmd.get(c.pid, "")
        return self.proc.poll() is None

    def workers(self) -> int:
        return sum("LokyProcess" in cmd for cmd in self.cmd.values())

    def wait_all_gone(self, deadline: float) -> list[int]:
        """Poll until every process seen has ended (or the deadline); the pids still alive."""
        while time.monotonic() < deadline:
            left = [pid for pid, p in self.seen.items() if _alive(p)]
            if not left and not _alive(self.main):
                return []
            time.sleep(0.05)
        return [pid for pid, p in self.seen.items() if _alive(p)]


def _cmdline(p: psutil.Process) -> str:
    try:
        return " ".join(p.cmdline())
    except psutil.Error:
        return ""


@pytest.mark.slow
def test_after_a_run_with_two_jobs_returns_no_process_of_it_is_alive(tmp_path):
    out = tmp_path / "study"
    w = Watched(
        ["run", GAUSSIAN, "-n", "4", "--jobs", "2", "-q", "--out", str(out)]
        + ["--set", "scene.max_time_s=2"]
    )
    while w.poll():
        time.sleep(0.02)
    ended = time.monotonic()
    err = w.proc.stderr.read()
    assert w.proc.returncode == 0, err
    assert w.workers() >= 2, w.cmd  # it did fan out
    left = w.wait_all_gone(ended + DEADLINE_S)
    print(f"after return: all {len(w.seen)} processes gone {time.monotonic() - ended:.2f} s later")
    assert left == [], {p: w.cmd[p] for p in left}
    assert len(pd.read_parquet(out / "trials.parquet")) == 12


@pytest.mark.slow
def test_sigterm_is_handled_as_ctrl_c_and_leaves_no_process(tmp_path):
    out = tmp_path / "study"
    w = Watched(
        ["run", GAUSSIAN, "-n", "40", "--jobs", "2", "-q", "--out", str(out)]
        + ["--set", "scene.max_time_s=5"]
    )
    start = time.monotonic()
    while w.poll() and time.monotonic() < start + 600:
        if len(list((out / "parts").glob("trial_*.json"))) >= 1 and w.workers() >= 2:
            break
        time.sleep(0.02)
    assert w.proc.poll() is None, "the run ended before it could be interrupted"
    w.proc.send_signal(signal.SIGTERM)  # to the main process only, as a batch scheduler does
    sent = time.monotonic()
    _, err = w.proc.communicate(timeout=120)
    exited = time.monotonic() - sent
    left = w.wait_all_gone(sent + DEADLINE_S)
    gone = time.monotonic() - sent
    print(f"SIGTERM: exit {exited:.2f} s, all {len(w.seen)} processes gone {gone:.2f} s after it")
    assert w.proc.returncode == 143, err
    assert "Traceback" not in err and "interrupted" in err and "--resume" in err, err
    assert left == [], {p: w.cmd[p] for p in left}
    kept = len(list((out / "parts").glob("trial_*.json")))
    assert kept >= 1 and f"{kept} of 40 trials are stored" in err, err
    assert kept < 40 and not (out / "trials.parquet").exists()


@pytest.mark.parametrize(
    ("jobs", "cores", "tasks", "expected"),
    [
        (None, 2, None, 2),  # default: all cores
        (0, 8, None, 8),  # 0: all cores
        (-1, 8, None, 8),  # joblib's convention: -1 all cores
        (-2, 8, None, 7),  # -2 all but one
        (-8, 8, None, 1),
        (-1000, 8, None, 1),  # at least one
        (3, 8, None, 3),
        (1000, 2, None, 1000),  # more than the cores is allowed (a dask cluster has more)
        (1000, 2, 1, 1),  # capped at the number of tasks
        (1000, 2, 100, 100),
        (0, 8, 3, 3),
        (-2, 8, 0, 1),
    ],
)
def test_jobs_values(monkeypatch, jobs, cores, tasks, expected):
    from smfbench.studies import parallel

    monkeypatch.setattr(parallel.os, "cpu_count", lambda: cores)
    assert parallel.resolve_jobs(jobs, tasks) == expected


def _pid(_: int) -> int:
    import os

    return os.getpid()


def test_workers_are_capped_at_the_number_of_tasks(monkeypatch):
    import os

    from smfbench.studies import parallel

    # one task with --jobs 1000: no pool at all, the task runs in this process
    assert list(parallel.imap_unordered(_pid, [(0,)], jobs=1000)) == [os.getpid()]
    assert list(parallel.imap_unordered(_pid, [], jobs=1000)) == []
    asked = []
    real = parallel.parallel_config

    def spy(**kw):
        asked.append(kw["n_jobs"])
        return real(**kw)

    monkeypatch.setattr(parallel, "parallel_config", spy)
    pids = list(parallel.imap_unordered(_pid, [(i,) for i in range(3)], jobs=1000))
    assert asked == [3] and len(pids) == 3 and os.getpid() not in pids


_EARLY = """
import os, signal, sys, time
import smfbench.config
def loading(*args, **kwargs):  # the stop signal arrives while the config loads
    os.kill(os.getpid(), signal.{sig})
    time.sleep(30)
smfbench.config.load_navigation = loading
from smfbench.cli import main
sys.argv = ["smfbench", "run", {config!r}, "-q", "--out", {out!r}]
main()
"""


@pytest.mark.parametrize(("sig", "code"), [("SIGTERM", 143), ("SIGINT", 130)])
def test_a_stop_signal_before_the_study_starts_exits_with_its_code_and_says_so(tmp_path, sig, code):
    # typer turns a KeyboardInterrupt raised in a command into a silent exit 130: SIGTERM's
    # 143 and the message must survive it
    out = tmp_path / "study"
    script = _EARLY.format(sig=sig, config=GAUSSIAN, out=str(out))
    proc = subprocess.run(
        [sys.executable, "-c", script],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=as_a_terminal_foreground_job,  # SIGINT is not ignored, wherever pytest runs
    )
    assert proc.returncode == code, proc.stderr
    assert "interrupted" in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    assert not out.exists()


_SWALLOWED = """
import os, signal, sys
import smfbench.cli as cli
from smfbench.stop import request_stop
from smfbench.studies.runner import PartStore

def swallowed(signum, frame):  # the handler ran, its KeyboardInterrupt swallowed where it landed
    request_stop(signum)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)

cli._stop = swallowed
write = PartStore.write

def write_then_stop(self, res):  # SIGTERM once the first trial is stored
    write(self, res)
    os.kill(os.getpid(), signal.SIGTERM)

PartStore.write = write_then_stop
sys.argv = ["smfbench", "run", {config!r}, "-n", "8", "--jobs", "2", "-q", "--out", {out!r},
            "--set", "scene.max_time_s=2"]
cli.main()
"""


@pytest.mark.slow
def test_a_stop_whose_keyboard_interrupt_was_swallowed_still_ends_the_study(tmp_path):
    # the handler's KeyboardInterrupt can land in any frame, and a frame may swallow it: the
    # recorded signal ends the study at the next result all the same
    out = tmp_path / "study"
    script = _SWALLOWED.format(config=GAUSSIAN, out=str(out))
    proc = subprocess.run(
        [sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 143, proc.stderr
    assert "interrupted: 1 of 8 trials are stored" in proc.stderr and "--resume" in proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    assert not (out / "trials.parquet").exists()


def test_a_stop_that_surfaces_as_another_exception_in_a_serial_run_is_a_stop(monkeypatch):
    """A handler's KeyboardInterrupt raised inside a numba kernel comes out as a SystemError;
    the serial fan-in asks the recorded signal and stops (exit 130), not fails (exit 1)."""
    from smfbench import stop
    from smfbench.studies.parallel import imap_unordered

    monkeypatch.setattr(stop, "_received", [])

    def stopped_inside_a_kernel(i: int) -> int:
        stop.request_stop(signal.SIGINT)
        raise SystemError("returned a result with an exception set")

    with pytest.raises(KeyboardInterrupt):
        list(imap_unordered(stopped_inside_a_kernel, [(1,)], jobs=1))
    monkeypatch.setattr(stop, "_received", [])

    def fails(i: int) -> int:
        raise SystemError("a real bug")

    with pytest.raises(SystemError):  # without a recorded stop the error is the error
        list(imap_unordered(fails, [(1,)], jobs=1))


_IN_A_STRING_EVAL = """
import os, signal, sys
import smfbench.cli as cli
from smfbench.studies.runner import PartStore

write = PartStore.write

def write_then_ctrl_c_inside_exec(self, res):  # Ctrl-C lands in code a library string-evals
    write(self, res)
    exec("os.kill(os.getpid(), signal.SIGINT)\\nimport time\\ntime.sleep(30)",
         {{"os": os, "signal": signal}})

PartStore.write = write_then_ctrl_c_inside_exec
sys.argv = ["smfbench", "run", {config!r}, "-n", "4", "--jobs", "1", "-q", "--out", {out!r},
            "--set", "scene.max_time_s=2"]
cli.main()
"""


def test_ctrl_c_inside_a_string_eval_still_exits_130_under_python_m(tmp_path):
    """CPython marks a KeyboardInterrupt that leaves a string `exec`/`eval` (cma's options,
    dataclass and namedtuple creation) as unhandled even when caught later, and `python -m`
    then dies by SIGINT (-2) after our exit 130: the study's stop must not look like one."""
    out = tmp_path / "study"
    (tmp_path / "ctrl_c_in_exec.py").write_text(
        _IN_A_STRING_EVAL.format(config=GAUSSIAN, out=str(out))
    )
    proc = subprocess.run(
        [sys.executable, "-m", "ctrl_c_in_exec"],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(tmp_path)},
        capture_output=True,
        text=True,
        timeout=300,
        preexec_fn=as_a_terminal_foreground_job,
    )
    assert proc.returncode == 130, proc.stderr
    assert "interrupted: 1 of 4 trials are stored" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
