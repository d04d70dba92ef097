"""SIGINT / SIGTERM to a running `cosim run` (subprocess): the log is finished, indexed and
renamed, and its message counts match what it holds (RELIABILITY "Logs are never lost")."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest
from mcap.reader import make_reader

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_leaves_a_finished_log(tmp_path, sig):
    out = tmp_path / "long.mcap"
    partial = tmp_path / "long.mcap.partial"
    proc = subprocess.Popen(
        [sys.executable, "-m", "cosim.cli", "run", "scenarios/paper_unicycle_13.toml",
         "--out", str(out), "--quiet", "--set", "swarm.count=30"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while not partial.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(1.0)  # let it record some steps
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted; the log is finished" in err
    assert out.is_file() and not partial.exists()
    with out.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        counted: dict[int, int] = {}
        for _, channel, _ in reader.iter_messages():
            counted[channel.id] = counted.get(channel.id, 0) + 1
        assert counted == dict(summary.statistics.channel_message_counts)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["cosim.log.recording"]["status"] == "aborted"
    assert sum(counted.values()) > 100
