"""``[record] writer = "process"``: the log written by a child process (cosim.log.recording).

Both writers give the same bytes; the promises of RELIABILITY "Logs are never lost or
half-valid" hold with the child: a hard kill of the run leaves a log the child finished, a
Ctrl-C to the whole process group is ignored by the child and ends the log through the run, an
error in the child comes back to the run instead of hanging it, and no child is left behind.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from cosim.log import recording
from cosim.log.recording import LogObserver, RecordingError
from cosim.master import Master, Plant, run
from cosim.scenario import Scenario, load_scenario
from tests.cosim.mcap_scan import messages_on_disk

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
QUICK = ROOT / "scenarios" / "quick.toml"
LONG = ["scenarios/paper_unicycle_13.toml", "--quiet", "--set", "swarm.count=30"]
EVENTS = 'events=[{at_s = 20.0, kind = "gps_outage", agents = [1], duration_s = 10.0}]'


def _messages(path: Path) -> list[tuple[str, int, bytes]]:
    with path.open("rb") as f:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages()]


def _read(path: Path) -> tuple[dict[str, dict[str, str]], int]:
    """The metadata of a finished log and its message count (checked against the summary)."""
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        counted: dict[int, int] = {}
        for _, channel, _ in reader.iter_messages():
            counted[channel.id] = counted.get(channel.id, 0) + 1
        assert counted == dict(summary.statistics.channel_message_counts)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    return meta, sum(counted.values())


def _inline(s: Scenario) -> Scenario:
    return s.model_copy(update={"record": s.record.model_copy(update={"writer": "inline"})})


def _reaped(pid: int) -> bool:
    """True when ``pid`` is no child of this process any more (joined: no zombie)."""
    try:
        os.waitpid(pid, os.WNOHANG)
    except ChildProcessError:
        return True
    return False


@pytest.mark.parametrize("overrides", [["run.end_s=80"], ["run.end_s=60", EVENTS],
                                       ["run.end_s=40", "record.decimation=3"]])  # fmt: skip
def test_process_and_inline_write_identical_bytes(tmp_path, overrides):
    logs = {}
    for writer in ("process", "inline"):
        s = load_scenario(QUICK, [*overrides, f"record.writer={writer}"])
        result = run(s, log_path=tmp_path / f"{writer}.mcap")
        assert result.status == "ok" and result.log_path == tmp_path / f"{writer}.mcap"
        assert (tmp_path / f"{writer}.layout.json").is_file()
        logs[writer] = result.log_path
    process, inline = _messages(logs["process"]), _messages(logs["inline"])
    assert len(process) > 500
    assert process == inline  # topics, log times and payloads
    assert logs["process"].read_bytes() == logs["inline"].read_bytes()  # the whole file
    assert multiprocessing.active_children() == []


def test_spawned_writer_writes_the_same_bytes(tmp_path, monkeypatch):
    """Where there is no fork, the writer process is spawned: same log."""
    s = load_scenario(QUICK, ["run.end_s=30"])
    inline = run(_inline(s), log_path=tmp_path / "inline.mcap")
    monkeypatch.setattr(recording, "_context", lambda: multiprocessing.get_context("spawn"))
    spawned = run(s, log_path=tmp_path / "spawned.mcap")
    assert spawned.status == inline.status == "ok"
    assert spawned.log_path.read_bytes() == inline.log_path.read_bytes()


def test_writer_process_is_joined(tmp_path):
    s = load_scenario(QUICK, ["run.end_s=20"])
    log = LogObserver(tmp_path / "j.mcap", writer="process")
    result = Master(s, [log]).run()
    assert result.status == "ok"
    assert log.process is not None and log.process.exitcode == 0
    assert _reaped(log.process.pid)
    meta, _ = _read(tmp_path / "j.mcap")
    assert meta["cosim.log.recording"]["status"] == "complete"


#: messages that must be on disk in the ``.partial`` (in closed chunks) before a test stops the run
ON_DISK = 200


def _start_run(out: Path, **popen) -> subprocess.Popen:
    """Start a long run and return once ``ON_DISK`` messages of it can be read from its partial
    log: a condition the test observes, not a delay, so a busy machine only makes it wait."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "cosim.cli", "run", *LONG, "--out", str(out)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **popen,
    )  # fmt: skip
    partial = out.with_name(out.name + ".partial")
    deadline = time.monotonic() + 300
    while messages_on_disk(partial) < ON_DISK and proc.poll() is None:
        assert time.monotonic() < deadline, "the run wrote too little in 300 s"
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    return proc


def _processes_writing(out: Path) -> list[int]:
    """Pids whose command line names ``out`` (the run and its forked writer)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / "cmdline").read_bytes()
            except OSError:
                continue
            if str(out).encode() in cmdline:
                pids.append(int(entry.name))
    return pids


@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="needs /proc")
def test_hard_kill_of_the_run_leaves_a_log_the_child_finished(tmp_path):
    out = tmp_path / "killed.mcap"
    proc = _start_run(out)
    proc.kill()  # SIGKILL: the run cannot finish anything; the child sees end of file
    proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    deadline = time.monotonic() + 30
    while (not out.exists() or _processes_writing(out)) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert out.is_file() and not out.with_name(out.name + ".partial").exists()
    assert _processes_writing(out) == []  # the writer has exited too
    meta, count = _read(out)
    assert meta["cosim.log.recording"]["status"] == "aborted"
    assert "ended without ending the log" in meta["cosim.log.recording"]["reason"]
    assert count >= ON_DISK  # what was on disk before the kill is kept


def test_ctrl_c_to_the_process_group_is_left_to_the_run(tmp_path):
    """A terminal's Ctrl-C reaches the run and its writer: the writer ignores it and the run
    ends the log (status aborted, the run's reason)."""
    out = tmp_path / "group.mcap"
    proc = _start_run(out, start_new_session=True)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted; the log is finished" in err
    meta, count = _read(out)
    assert meta["cosim.log.recording"]["status"] == "aborted"
    assert "interrupted by the user" in meta["cosim.log.recording"]["reason"]
    assert count >= ON_DISK


class NanAfter:
    """The real plant, with a NaN vx for agent 0 from step ``k`` on (a value the recorder
    rejects; the master does not read vx)."""

    def __init__(self, plant: Plant, k: int):
        self.plant, self.k, self.calls = plant, k, 0

    def __getattr__(self, name):
        return getattr(self.plant, name)

    def truth(self) -> np.ndarray:
        out = self.plant.truth()
        self.calls += 1
        if self.calls > self.k:
            out[0, 3] = np.nan
        return out


def _nan_master(tmp_path: Path, writer: str) -> tuple[Master, LogObserver]:
    s = load_scenario(QUICK, ["run.end_s=100", "localization.enabled=false"])
    log = LogObserver(tmp_path / f"nan-{writer}.mcap", writer=writer)
    factory = lambda *args: NanAfter(Plant(*args), 5)  # noqa: E731
    return Master(s, [log], plant_factory=factory), log


def test_error_in_the_writer_process_fails_the_run(tmp_path):
    master, log = _nan_master(tmp_path, "process")
    with pytest.raises(RecordingError, match="failed in the writer process") as caught:
        master.run()
    message = str(caught.value)
    assert "/chute_00/truth" in message and "non-finite value nan at key 'vx'" in message
    assert "ValueError" in (caught.value.child_traceback or "")
    assert master.k < 100  # the run stopped at the error, it did not go on to the end
    assert log.process is not None and log.process.exitcode == 1 and _reaped(log.process.pid)
    assert multiprocessing.active_children() == []
    meta, _ = _read(log.path)
    assert meta["cosim.log.recording"]["status"] == "aborted"
    assert "recording failed: ValueError" in meta["cosim.log.recording"]["reason"]
    assert (tmp_path / "nan-process.layout.json").is_file()


def test_the_same_error_inline_raises_it_directly(tmp_path):
    master, log = _nan_master(tmp_path, "inline")
    with pytest.raises(ValueError, match="non-finite value nan at key 'vx'"):
        master.run()
    meta, _ = _read(log.path)
    assert meta["cosim.log.recording"]["status"] == "aborted"


def test_writer_that_cannot_open_the_log_fails_the_run(tmp_path):
    """The master without run()'s early check of the outputs: the child's failure comes back."""
    (tmp_path / "file").write_text("not a folder")
    s = load_scenario(QUICK, ["run.end_s=30"])
    log = LogObserver(tmp_path / "file" / "x.mcap", writer="process")
    with pytest.raises(RecordingError, match="failed in the writer process: FileExistsError"):
        Master(s, [log]).run()
    assert multiprocessing.active_children() == []


class SignalTheWriter:
    """Sends SIGINT and SIGTERM to the writer process at step 5 (to the child only)."""

    def __init__(self, log: LogObserver):
        self.log = log

    def start(self, info) -> None:
        pass

    def observe(self, view) -> None:
        if view.k == 5:
            assert self.log.process is not None
            os.kill(self.log.process.pid, signal.SIGINT)
            os.kill(self.log.process.pid, signal.SIGTERM)

    def finish(self, result) -> None:
        pass


def test_writer_ignores_sigint_and_sigterm(tmp_path):
    """Only the run ends the log: signals to the writer (here with Python's default handlers
    in the run's process) change nothing."""
    s = load_scenario(QUICK, ["run.end_s=60"])
    log = LogObserver(tmp_path / "sig.mcap", writer="process")
    result = Master(s, [log, SignalTheWriter(log)]).run()
    assert result.status == "ok" and log.process is not None and log.process.exitcode == 0
    meta, _ = _read(log.path)
    assert meta["cosim.log.recording"]["status"] == "complete"
    inline = run(_inline(s), log_path=tmp_path / "inline.mcap")
    assert _messages(log.path) == _messages(inline.log_path)


@pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(), reason="needs fork")
def test_a_slow_writer_holds_the_run_back(tmp_path, monkeypatch):
    """Bounded memory: the blocking send keeps the run at most a few steps ahead of a writer
    that falls behind (13 agents with the localization: about 13 kB per step, so a 64 KiB pipe
    holds about 5)."""
    delay, steps = 0.04, 40
    write = recording.LogWriter.write

    def slow_write(self, record):  # the forked child inherits the patch
        time.sleep(delay)
        write(self, record)

    monkeypatch.setattr(recording.LogWriter, "write", slow_write)
    s = load_scenario(ROOT / "scenarios" / "paper_unicycle_13.toml", [f"run.end_s={steps}"])
    assert s.localization.enabled
    master = Master(s, [LogObserver(tmp_path / "slow.mcap", writer="process")])
    assert master.run().status == "ok"
    # without back-pressure the run would take about steps * 6 ms
    assert master.wall_s > (steps - 10) * delay


def _run_in_daemon(path: str, queue) -> None:
    log = LogObserver(Path(path), writer="process")
    result = Master(load_scenario(QUICK, ["run.end_s=20"]), [log]).run()
    queue.put((result.status, log.mode))


def test_a_daemonic_process_records_inline(tmp_path):
    """A daemonic process (a Dask worker, say) may not have children: the log is written
    inline there."""
    ctx = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods()
                                      else "spawn")  # fmt: skip
    queue = ctx.Queue()
    proc = ctx.Process(target=_run_in_daemon, args=(str(tmp_path / "d.mcap"), queue), daemon=True)
    proc.start()
    assert queue.get(timeout=60) == ("ok", "inline")
    proc.join(timeout=60)
    assert proc.exitcode == 0
    meta, _ = _read(tmp_path / "d.mcap")
    assert meta["cosim.log.recording"]["status"] == "complete"


def test_cli_reports_an_unwritable_log_with_exit_5(tmp_path, capsys):
    from cosim.cli import main

    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    code = main(["run", "scenarios/quick.toml", "--out", str(blocker / "x.mcap"), "--quiet",
                 "--set", "run.end_s=5"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 5
    assert f"log {blocker / 'x.mcap'}: cannot create its folder" in err
    assert "Traceback" not in err
