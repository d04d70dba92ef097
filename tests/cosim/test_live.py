"""The live view (``cosim run --live``, cosim/live.py): a WebSocket client speaking Foxglove's
protocol subscribes during a run and decodes the scene, truth and metrics messages; the log
is written as before; Ctrl-C stops both."""

from __future__ import annotations

import asyncio
import json
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
import websockets
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from cosim.log.live import LiveView, Pacer
from cosim.master import run
from cosim.scenario import load_scenario

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
QUICK = ROOT / "scenarios" / "quick.toml"
TOPICS = ("/swarm/scene", "/chute_00/truth", "/swarm/metrics")
SUBPROTOCOL = "foxglove.sdk.v1"  # foxglove-sdk's server (Foxglove's ws-protocol, v1)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start(port: int, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "cosim.cli", "run", str(QUICK), "--live", "--live-port", str(port),
         "--quiet", *extra],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


async def _listen(port: int, enough: int, timeout_s: float = 120.0) -> tuple[dict, dict]:
    """Connect (retrying until the server is up), subscribe to TOPICS, and collect messages
    until each topic has ``enough`` (or the server closes, or ``timeout_s``): a condition the
    test observes, so a busy machine only makes it wait."""
    deadline = time.monotonic() + 60
    while True:
        try:
            ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL])
            break
        except OSError:
            assert time.monotonic() < deadline, "the live view never came up"
            await asyncio.sleep(0.1)
    channels: dict[int, dict] = {}
    subscribed: dict[int, dict] = {}
    got: dict[str, list[tuple[int, bytes]]] = {}
    async def subscribe(wanted: list[dict]) -> None:
        new = []
        for c in wanted:
            sid = len(subscribed) + 1
            subscribed[sid] = c
            new.append({"id": sid, "channelId": c["id"]})
        if new:
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))

    async with ws:
        end = time.monotonic() + timeout_s
        retry = time.monotonic() + 1.0
        while time.monotonic() < end:
            if len(got) == len(TOPICS) and all(len(v) >= enough for v in got.values()):
                break
            if time.monotonic() > retry:
                # a subscription the server refused (a channel advertised to us before the
                # server could take subscriptions to it, on a busy machine): ask again
                retry = time.monotonic() + 1.0
                await subscribe([c for c in channels.values()
                                 if c["topic"] in TOPICS and c["topic"] not in got])
            try:
                frame = await asyncio.wait_for(ws.recv(), 0.5)
            except TimeoutError:
                continue
            except websockets.ConnectionClosed:
                break
            if isinstance(frame, str):
                message = json.loads(frame)
                if message["op"] != "advertise":
                    continue
                for c in message["channels"]:
                    channels[c["id"]] = c
                await subscribe([c for c in message["channels"] if c["topic"] in TOPICS])
            else:  # MessageData: opcode 1, subscription id u32, log time u64, payload
                opcode, sid, log_time = struct.unpack_from("<BIQ", frame)
                assert opcode == 1
                got.setdefault(subscribed[sid]["topic"], []).append((log_time, frame[13:]))
    return {c["topic"]: c for c in channels.values()}, got


def test_a_client_subscribes_and_decodes_scene_truth_and_metrics() -> None:
    port = _free_port()
    proc = _start(port, "--no-record", "--live-speed", "10")
    try:
        channels, got = asyncio.run(_listen(port, enough=5))
    finally:
        proc.wait(timeout=120)
    assert proc.returncode == 0, proc.stderr.read()
    assert channels["/swarm/scene"]["schemaName"] == "foxglove.SceneUpdate"
    assert channels["/chute_00/truth"]["encoding"] == "json"
    assert set(got) == set(TOPICS) and all(len(v) >= 5 for v in got.values())
    truth = [json.loads(data) for _, data in got["/chute_00/truth"]]
    assert {"x", "y", "z", "vx", "vy", "vz", "heading", "phase"} <= set(truth[-1])
    times = [t for t, _ in got["/chute_00/truth"]]
    assert times == sorted(times) and times[-1] > times[0]  # simulation time, advancing
    heights = [m["z"] for m in truth]
    assert heights[-1] < heights[0]  # falling
    metrics = json.loads(got["/swarm/metrics"][-1][1])
    assert {"landed", "collisions", "centroid_error_m"} <= set(metrics)
    scene = SceneUpdate.FromString(got["/swarm/scene"][-1][1])
    assert any(e.id.startswith("chute_00") for e in scene.entities)


def test_pacing_follows_the_live_speed() -> None:
    s = load_scenario(QUICK, ["run.end_s=20", "localization.enabled=false"])
    started = time.perf_counter()
    result = run(s, record=False, observers=[Pacer(10.0)])
    wall = time.perf_counter() - started
    assert result.metrics["sim_s"] == 20.0
    assert wall >= 20.0 / 10.0 * 0.95  # never faster than asked (the first step at t = 0)


def test_the_log_is_written_as_before_and_ctrl_c_stops_both(tmp_path) -> None:
    s = load_scenario(QUICK, ["run.end_s=40", "record.writer=inline"])
    plain = run(s, log_path=tmp_path / "plain.mcap")
    live = run(s, log_path=tmp_path / "live.mcap", live=LiveView(port=0, speed=0.0))
    assert plain.status == live.status == "ok"
    assert (tmp_path / "live.mcap").read_bytes() == (tmp_path / "plain.mcap").read_bytes()
    port = _free_port()
    out = tmp_path / "stopped.mcap"
    proc = _start(port, "--out", str(out), "--live-speed", "2")
    asyncio.run(_listen(port, enough=2))
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert out.is_file() and not out.with_name(out.name + ".partial").exists()
    with socket.socket() as s:  # the server is gone with the run
        assert s.connect_ex(("127.0.0.1", port)) != 0


def test_bad_live_options_are_bad_input(capsys) -> None:
    from cosim.cli import main

    assert main(["run", str(QUICK), "--live", "--live-speed", "-1", "--no-record"]) == 2
    assert "live speed must be >= 0" in capsys.readouterr().err


def test_a_busy_port_is_an_output_error(capsys) -> None:
    from cosim.cli import EXIT_RECORDING, main

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        code = main(["run", str(QUICK), "--live", "--live-port", str(port), "--no-record",
                     "--quiet"])  # fmt: skip
    assert code == EXIT_RECORDING
    assert f"cannot serve the live view on 127.0.0.1:{port}" in capsys.readouterr().err
