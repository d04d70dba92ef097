"""Bad input and faults (issue [hardening]): contract parameters are the master's, the weak
cases of the scenario are errors with their reason, the second signal changes nothing, a crash
in the plant says so and leaves a finished log and no folder behind, and a ``.partial`` left by
a hard kill is recovered by ``cosim recover``."""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from cosim.cli import main
from cosim.log.recover import RecoverError, recover, scan
from cosim.plant.fmu import EXTRACT_PREFIX, remove_stale_extractions
from tests.cosim.mcap_scan import messages_on_disk
from tests.cosim.test_faults import RENAMED_MAP, _scenario

ROOT = Path(__file__).resolve().parents[2]
QUICK = ROOT / "scenarios" / "quick.toml"
LONG = ["scenarios/paper_unicycle_13.toml", "--quiet", "--set", "swarm.count=30"]
ON_DISK = 200


def _problems(capsys, *overrides: str, fmu: bool = False) -> list[str]:
    args = ["validate", str(QUICK)] + ([] if fmu else ["--no-fmu"])
    for item in overrides:
        args += ["--set", item]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return [line[4:] for line in err.splitlines() if line.startswith("  - ")]


# ---------------------------------------------------------------- contract parameters


@pytest.mark.parametrize(("key", "fix"), [("x0", "swarm.release_m and swarm.spread_m"),
                                          ("z0", "swarm.release_m"), ("seed", "run.seed"),
                                          ("heading0", "heading along +x"),
                                          ("wind_sigma", "wind.sigma_mps"),
                                          ("step_s", "plant.step_s")])  # fmt: skip
def test_parameters_the_master_sets_are_refused(capsys, key, fix) -> None:
    (problem,) = _problems(capsys, f"plant.parameters.{key}=5", fmu=True)
    assert problem.startswith(f"plant.parameters.{key}: ") and fix in problem
    assert "set by the master for every agent" in problem


def test_a_mapped_contract_parameter_is_refused_under_its_fmu_name(tmp_path, capsys,
                                                                   test_fmu) -> None:  # fmt: skip
    path = _scenario(tmp_path, test_fmu("renamed"), RENAMED_MAP, params="start_e = 5.0")
    assert main(["run", str(path), "--no-record", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "plant.parameters.start_e: start_e (the contract's x0) is set by the master" in err


# ---------------------------------------------------------------- the weak cases


@pytest.mark.parametrize(("override", "expected"), [
    ("run.step_s=1e-6", "run.step_s: 1e-06 is below 0.001 s"),
    ("run.end_s=2e7", "run.end_s = 20000000.0: 2e+07 steps"),
    ('events=[{at_s = 5000.0, kind = "gps_outage"}]', "would never happen"),
    ('events=[{at_s = 400.0, kind = "link_loss"}]', "would never happen"),
    ('events=[{at_s = 10.0, kind = "gust", values = [1e308, 0, 0]}]', "a gust of 1e+308 m/s"),
    ("wind.mean_mps=[0, -150, 0]", "a mean wind of -150 m/s is beyond 100 m/s"),
    ("wind.sigma_mps=1e308", "a turbulence σ of 1e+308 m/s"),
    ('run.name="../../x"', "'../../x' is not a file name"),
    ('run.name=".."', "'..' is not a file name"),
    ('run.name="a/b"', "'a/b' is not a file name"),
    ("swarm.count=3\nrun.seed=5", "a line break in a value"),
])  # fmt: skip
def test_weak_input_is_an_error_with_its_reason(capsys, override, expected) -> None:
    (problem,) = _problems(capsys, override)  # one problem per mistake
    assert expected in problem


@pytest.mark.parametrize(("value", "expected"), [("nan", "must be a finite number"),
                                                 ("'abc'", "expected a number or true or false"),
                                                 ("inf", "must be a finite number")])  # fmt: skip
def test_one_problem_for_one_bad_parameter(capsys, value, expected) -> None:
    (problem,) = _problems(capsys, f"plant.parameters.mass={value}")
    assert problem.startswith("plant.parameters.mass = ") and expected in problem


def test_an_event_inside_the_run_is_accepted(capsys) -> None:
    events = 'events=[{at_s = 399.0, kind = "gps_outage", duration_s = 50.0}]'
    assert main(["validate", str(QUICK), "--no-fmu", "--set", events]) == 0


# ---------------------------------------------------------------- signals and crashes


def _start(args: list[str], out: Path, **popen) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", *args, "--out", str(out)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            **popen)  # fmt: skip
    partial = out.with_name(out.name + ".partial")
    deadline = time.monotonic() + 300
    while messages_on_disk(partial) < ON_DISK and proc.poll() is None:
        assert time.monotonic() < deadline, "the run wrote too little in 300 s"
        time.sleep(0.05)
    return proc


@pytest.mark.slow
def test_a_second_sigterm_does_not_change_the_exit_code(tmp_path) -> None:
    out = tmp_path / "twice.mcap"
    proc = _start(LONG, out)
    assert proc.poll() is None
    proc.send_signal(signal.SIGTERM)
    time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted; the log is finished" in err
    with out.open("rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert reader.get_summary().statistics.message_count >= ON_DISK
    assert meta["cosim.log.recording"]["status"] == "aborted"


def _extractions() -> set[Path]:
    return set(Path(tempfile.gettempdir()).glob(f"{EXTRACT_PREFIX}*"))


def test_stale_extraction_folders_of_dead_processes_are_removed(tmp_path) -> None:
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()  # fmt: skip
    stale = tmp_path / f"{EXTRACT_PREFIX}{dead}-LinearChute-abc"
    alive = tmp_path / f"{EXTRACT_PREFIX}{os.getppid()}-LinearChute-def"
    mine = tmp_path / f"{EXTRACT_PREFIX}{os.getpid()}-LinearChute-ghi"
    other = tmp_path / "cosim-something-else"
    for d in (stale, alive, mine, other):
        (d / "binaries").mkdir(parents=True)
    assert remove_stale_extractions(tmp_path) == [stale]
    assert not stale.exists() and alive.exists() and mine.exists() and other.exists()


@pytest.mark.slow
def test_a_crash_in_the_plant_says_so_and_the_next_run_cleans_up(tmp_path, test_fmu) -> None:
    """A segfault inside fmi2DoStep kills the run's process (no isolation here): the writer
    process finishes the log and says what happened; the extraction folder the dead process
    left is removed by the next run."""
    path = _scenario(tmp_path, test_fmu("faulty"), params="crash_at_s = 20.0")
    out = tmp_path / "crash.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", str(path), "--out",
                             str(out), "--quiet"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == -signal.SIGSEGV
    assert "a crash inside the plant FMU" in stderr and str(out) in stderr
    with out.open("rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert meta["cosim.log.recording"]["status"] == "aborted"
    # its own folders (other processes on this machine may be extracting FMUs right now)
    left = {d for d in _extractions() if d.name.startswith(f"{EXTRACT_PREFIX}{proc.pid}-")}
    assert left, "the crashed run left its extraction folder (this test needs one)"
    assert main(["run", str(QUICK), "--no-record", "--quiet", "--set", "run.end_s=5"]) == 0
    assert not any(d.exists() for d in left)


# ---------------------------------------------------------------- cosim recover


@pytest.mark.slow
@pytest.mark.parametrize("writer", ["process", "inline"])
def test_a_partial_left_by_sigkill_of_the_group_is_recovered(tmp_path, capsys, writer) -> None:
    out = tmp_path / "killed.mcap"
    proc = _start([*LONG, "--set", f"record.writer={writer}"], out, start_new_session=True)
    os.killpg(proc.pid, signal.SIGKILL)  # the run and its writer: nobody finishes the log
    proc.communicate(timeout=60)
    partial = out.with_name(out.name + ".partial")
    assert partial.is_file() and not out.exists()
    seen = scan(partial.read_bytes())
    assert len(seen.messages) >= ON_DISK and not seen.finished
    # summary reads what can be read and points at recover
    assert main(["summary", str(partial)]) == 2
    err = capsys.readouterr().err
    assert f"A stream reader reads {len(seen.messages)} messages" in err
    assert f"cosim recover {partial}" in err
    assert main(["recover", str(partial)]) == 0
    assert f"{out}: recovered {len(seen.messages)} messages" in capsys.readouterr().out
    with out.open("rb") as f:  # the indexed reader, summary and all
        reader = make_reader(f)
        summary = reader.get_summary()
        messages = list(reader.iter_messages())
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = [a.name for a in reader.iter_attachments()]
    assert summary.statistics.message_count == len(messages) >= len(seen.messages)
    assert meta["cosim.log.recording"]["status"] == "recovered"
    assert meta["cosim.log.recording"]["message_count"] == str(len(messages))
    assert meta["cosim.run"]["name"] == "paper_unicycle_13" and "scenario.toml" in attachments
    assert [m.log_time for _, _, m in messages] == sorted(m.log_time for _, _, m in messages)
    assert main(["summary", str(out)]) == 0
    assert "recording recovered" in capsys.readouterr().out
    assert partial.is_file()  # the source is kept
    assert main(["recover", str(partial)]) == 2  # the output exists now
    assert "exists" in capsys.readouterr().err


def test_recover_refuses_what_it_cannot_use(tmp_path) -> None:
    with pytest.raises(RecoverError, match="no such file"):
        recover(tmp_path / "none.mcap.partial")
    empty = tmp_path / "empty.mcap.partial"
    empty.write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(RecoverError, match="no readable message"):
        recover(empty)
    assert not (tmp_path / "empty.mcap").exists()


def test_recover_keeps_away_from_a_log_a_run_is_writing(tmp_path) -> None:
    from cosim.log.outputs import LogLock

    partial = tmp_path / "live.mcap.partial"
    partial.write_bytes(b"\x89MCAP0\r\n")
    with LogLock(tmp_path / "live.mcap"), pytest.raises(Exception, match="another run"):
        recover(partial)


def test_a_corrupt_chunk_is_skipped_whole(tmp_path) -> None:
    """Flip bytes inside the second chunk of a finished log: the scan keeps every other chunk's
    messages whole and none of the corrupt one's (the records around it still frame)."""
    log = tmp_path / "q.mcap"
    assert main(["run", str(QUICK), "--out", str(log), "--quiet", "--set", "run.end_s=40"]) == 0
    data = bytearray(log.read_bytes())
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    offsets, position = [], 0
    stream = io.BytesIO(bytes(data))
    for record in StreamReader(stream, skip_magic=False, emit_chunks=True).records:
        if isinstance(record, Chunk):
            offsets.append((position, record))
        position = stream.tell()
    assert len(offsets) >= 3
    whole = scan(bytes(data))
    start, second = offsets[1]
    middle = start + 9 + 8 * 5 + len(second.compression) + len(second.data) // 2
    data[middle : middle + 16] = b"\xff" * 16
    broken = scan(bytes(data))
    assert broken.chunks == whole.chunks - 1 and len(broken.corrupt) == 1
    assert len(broken.messages) == len(whole.messages) - scan_chunks(second)
    assert broken.finished  # the file's end is intact


def scan_chunks(chunk) -> int:
    """Messages in one chunk, by the recover module's own chunk reader."""
    from cosim.log.recover import Scan, _chunk

    out = Scan()
    _chunk(chunk, out)
    return len(out.messages)
