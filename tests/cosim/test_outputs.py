"""The run's outputs are claimed before its first step (cosim/outputs.py): one writer per log,
and an output that cannot be written stops the run at once with exit 5 (issue [hardening])."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cosim.cli import EXIT_RECORDING, main
from cosim.log.outputs import LogLock, OutputError, check_writable, lock_path
from tests.cosim.test_writer_process import _read

ROOT = Path(__file__).resolve().parents[2]
QUICK = ROOT / "scenarios" / "quick.toml"


def test_a_second_lock_on_the_same_log_names_the_holder(tmp_path) -> None:
    log = tmp_path / "a.mcap"
    with LogLock(log):
        assert lock_path(log).read_text().strip() == str(os.getpid())
        with pytest.raises(OutputError, match=rf"another run \(PID {os.getpid()}\)"):
            LogLock(log).acquire()
        with LogLock(tmp_path / "b.mcap"):  # another log: no conflict
            pass
    assert not lock_path(log).exists()  # released and removed
    with LogLock(log):  # free again
        pass


def test_a_stale_lock_file_of_a_killed_run_does_not_block(tmp_path) -> None:
    log = tmp_path / "a.mcap"
    lock_path(log).write_text("999999\n")  # left by a SIGKILL: the kernel dropped its flock
    with LogLock(log):
        assert lock_path(log).read_text().strip() == str(os.getpid())


def test_a_lock_held_by_another_process_is_refused(tmp_path) -> None:
    log = tmp_path / "a.mcap"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from cosim.log.outputs import LogLock; "
         f"l = LogLock({str(log)!r}).acquire(); print('held', flush=True); time.sleep(60)"],
        cwd=ROOT, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(OutputError, match=rf"PID {holder.pid}\)"):
            LogLock(log).acquire()
    finally:
        holder.kill()
        holder.wait()
    with LogLock(log):  # the kernel released the killed holder's lock
        pass


@pytest.mark.parametrize("what", ["directory", "no folder", "read-only"])
def test_an_output_that_cannot_be_written_is_refused(tmp_path, what) -> None:
    if what == "directory":
        path = tmp_path
    elif what == "no folder":
        (tmp_path / "file").write_text("")
        path = tmp_path / "file" / "x.json"
    else:
        path = Path("/proc/cosim-test.json")  # root passes os.access here; creating fails
    with pytest.raises(OutputError, match=str(path)):
        check_writable(path, "metrics file")
    assert not (what == "read-only" and path.exists())


def test_an_unwritable_metrics_file_stops_the_run_before_it_starts(tmp_path, capsys) -> None:
    started = time.perf_counter()
    code = main(["run", str(QUICK), "--metrics", str(tmp_path), "--out", str(tmp_path / "a.mcap"),
                 "--quiet"])  # fmt: skip
    assert code == EXIT_RECORDING
    assert f"metrics file {tmp_path} is a directory" in capsys.readouterr().err
    assert not (tmp_path / "a.mcap").exists() and not list(tmp_path.glob("*.partial"))
    assert time.perf_counter() - started < 30  # no run happened (it takes seconds, not this)


def _cosim_run(out: Path, seed: int) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "cosim.cli", "run", str(QUICK), "--seed", str(seed), "--out",
         str(out), "--quiet"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


@pytest.mark.slow
def test_two_runs_racing_on_one_log_leave_one_valid_log(tmp_path) -> None:
    """Two real processes started together on one --out, 20 times: one writes a complete log,
    the other exits 5 naming the winner, and never touches the winner's file."""
    for race in range(20):
        out = tmp_path / f"race-{race}.mcap"
        procs = [_cosim_run(out, 1), _cosim_run(out, 2)]
        results = [(p.wait(timeout=300), *p.communicate()) for p in procs]
        codes = sorted(code for code, _, _ in results)
        assert codes == [0, EXIT_RECORDING], results
        winner, loser = sorted(zip(procs, results, strict=True), key=lambda r: r[1][0])
        assert f"is being written by another run (PID {winner[0].pid})" in loser[1][2]
        meta, count = _read(out)
        assert meta["cosim.log.recording"]["status"] == "complete" and count > 1000
        assert meta["cosim.run"]["seed"] == str(1 if winner[0] is procs[0] else 2)
        assert not lock_path(out).exists() and not out.with_name(out.name + ".partial").exists()
