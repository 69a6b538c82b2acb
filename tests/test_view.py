"""`shoal view` as a real process, read by a plain WebSocket client speaking Foxglove's protocol, and `launch --view`.

The client is `websockets`, not the SDK: it opens the Foxglove subprotocol, reads serverInfo and
the channel advertisements, subscribes, and decodes the binary message-data frames (opcode 1,
subscription id uint32 LE, log time uint64 LE, payload) itself: JSON, or protobuf from the
advertised schema.

foxglove-sdk 0.30.3's server sends a new channel's advertisement before it registers the channel
for subscriptions (rust/foxglove/src/websocket/connected_client.rs, advertise_channels), so a
client that subscribes at once to a fish that just joined can be refused with the status
"Unknown channel ID: N" (in 3 runs of 26 on this machine, and in one CI run). The client here
subscribes again, as Foxglove users reconnect (docs/foxglove.md); every topic must still be served.
"""

import asyncio
import base64
import json
import re
import socket
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest
import websockets
from foxglove_decode import message_class
from procs import SHOAL

from replay.foxglove import BODY_LENGTH_CM, SCENE_TOPIC, TF_TOPIC
from replay.recording import read_recording, segment_episode
from replay.view import LiveView, StepErrors, ViewNode
from simhub.config import TaskConfig
from simhub.observation import OBS_FIELDS
from simhub.wire.keys import Keys
from simhub.wire.session import client_session

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
"""The SDK's server speaks foxglove.sdk.v1 (the same messages as foxglove.websocket.v1, which it refuses alone)."""
MESSAGE_DATA = 0x01
GOLDEN = Path(__file__).parent / "golden" / "lockstep_4fish_default.mcap"
WANTED = (SCENE_TOPIC, TF_TOPIC, "/fish/0/obs", "/fish/1/action", "/fish/2/errors", "/swarm/errors")


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _connect(port: int, deadline: float):
    """A client connection, retried while the server is not listening yet (a launched view is still starting)."""
    loop = asyncio.get_running_loop()
    while True:
        try:
            return await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, open_timeout=10)
        except OSError:
            assert loop.time() < deadline, f"nothing listens on port {port}"
            await asyncio.sleep(0.2)


async def _receive(port: int, topics: tuple[str, ...], per_topic: int, timeout_s: float) -> tuple[dict, dict, dict]:
    """(serverInfo, advertised channels by topic, [(log_time_ns, payload)] by topic) once each topic has per_topic."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    async with await _connect(port, deadline) as ws:
        assert ws.subprotocol == "foxglove.sdk.v1"
        info = json.loads(await asyncio.wait_for(ws.recv(), timeout_s))
        channels: dict[str, dict] = {}
        by_subscription: dict[int, str] = {}
        received: dict[str, list] = {t: [] for t in topics}
        statuses: list[dict] = []
        while any(len(v) < per_topic for v in received.values()):
            try:
                frame = await asyncio.wait_for(ws.recv(), max(0.0, deadline - loop.time()))
            except TimeoutError:
                got = {t: len(v) for t, v in received.items()}
                pytest.fail(f"timed out: advertised {sorted(channels)}, received {got}, statuses {statuses}")
            if isinstance(frame, str):
                op = json.loads(frame)
                if op["op"] == "status":
                    statuses.append(op)
                    refused = re.fullmatch(r"Unknown channel ID: (\d+)", op["message"])
                    if refused:  # the SDK's race (module docstring): ask again, as a robust client does
                        await asyncio.sleep(0.1)
                        again = [{"id": i, "channelId": channels[t]["id"]} for i, t in by_subscription.items()
                                 if channels[t]["id"] == int(refused[1])]  # fmt: skip
                        if again:
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": again}))
                if op["op"] == "advertise":
                    new = [c for c in op["channels"] if c["topic"] in topics and c["topic"] not in channels]
                    for c in new:
                        channels[c["topic"]] = c
                        by_subscription[len(by_subscription) + 1] = c["topic"]
                    subscribe = [{"id": i, "channelId": channels[t]["id"]} for i, t in by_subscription.items()
                                 if t in {c["topic"] for c in new}]  # fmt: skip
                    if subscribe:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subscribe}))
                continue
            assert frame[0] == MESSAGE_DATA
            subscription, log_time_ns = struct.unpack_from("<IQ", frame, 1)
            received[by_subscription[subscription]].append((log_time_ns, frame[13:]))
        return info, channels, received


def receive(port: int, topics=WANTED, per_topic: int = 3, timeout_s: float = 60.0):
    """Connect to a Foxglove WebSocket server on loopback and collect messages of `topics`."""
    return asyncio.run(_receive(port, topics, per_topic, timeout_s))


def test_shoal_view_serves_the_scene_and_each_fish_s_named_values_to_a_foxglove_client(swarm):
    endpoint, start = swarm
    port = free_port()
    view = start("view", "--connect", endpoint, "--port", str(port))
    assert view.ready.wait(30), view.lines[-5:]
    assert f"ws://127.0.0.1:{port}" in view.wait_line("serving shoal to Foxglove")
    hub = ["hub", "--connect", endpoint, "--mode", "realtime", "--min-fish", "3", "--steps", "3000"]
    start(*hub, "--start-timeout", "30")
    for i in range(3):
        start("agent", "--id", str(i), "--policy", "classical", "--connect", endpoint)

    info, channels, got = receive(port)

    assert info["op"] == "serverInfo" and info["name"] == "shoal"
    scene_channel = channels[SCENE_TOPIC]
    assert (scene_channel["encoding"], scene_channel["schemaName"], scene_channel["schemaEncoding"]) == (
        "protobuf", "foxglove.SceneUpdate", "protobuf",
    )  # fmt: skip
    scene_class = message_class("foxglove.SceneUpdate", base64.b64decode(scene_channel["schema"]))
    scene = scene_class.FromString(got[SCENE_TOPIC][-1][1])
    fish = {e.id: e for e in scene.entities}["fish"]
    assert sorted(t.text for t in fish.texts) == ["0", "1", "2"]
    assert all(c.size.x == pytest.approx(BODY_LENGTH_CM / 100) for c in fish.cubes)
    tf_class = message_class("foxglove.FrameTransform", base64.b64decode(channels[TF_TOPIC]["schema"]))
    tf = tf_class.FromString(got[TF_TOPIC][0][1])
    assert (tf.parent_frame_id, tf.child_frame_id) == ("world", "pool")

    for topic in ("/fish/0/obs", "/fish/1/action", "/fish/2/errors", "/swarm/errors"):
        c = channels[topic]
        assert c["encoding"] == "json" and c["schemaEncoding"] == "jsonschema", c
        assert json.loads(c["schema"])["title"].startswith("shoal.view.")
    observations = [(t, json.loads(p)) for t, p in got["/fish/0/obs"]]
    for log_time_ns, obs in observations:
        assert obs["fish"] == 0 and len(obs["neighbours"]) == 2
        assert all(isinstance(obs[name], float) for name in OBS_FIELDS), obs  # the 11 values by name
        assert log_time_ns == int(obs["stamp"] * 1e9)  # logged at the message's own stamp
    assert [o["step"] for _, o in observations] == sorted(o["step"] for _, o in observations)
    action = json.loads(got["/fish/1/action"][-1][1])
    assert (
        action["fish"] == 1 and 0 <= action["action"] <= 14 and re.fullmatch(r"(low|middle|high)/\w+", action["name"])
    )
    assert len(action["amplitude_rad"]) == 3 and action["frequency_hz"] > 0
    errors = json.loads(got["/fish/2/errors"][-1][1])
    assert errors["fish"] == 2 and errors["tracking_cm"] >= 0 and errors["formation_cm"] >= 0
    swarm_errors = json.loads(got["/swarm/errors"][-1][1])
    assert swarm_errors["fish"] == 3
    assert swarm_errors["tracking_rms_cm"] == pytest.approx(swarm_errors["err_t_cm2"] ** 0.5)

    with client_session(endpoint, "test") as session:  # a new fish's message is always checked: a bad one is counted
        session.put(Keys().obs(7), b'{"type": "shoal.FishObservation", "fish": "seven"}')
        assert "malformed" in view.wait_line("dropped a message on shoal/fish/7/obs")
    assert view.popen.poll() is None
    assert view.stop() == 0
    stopped = view.wait_line("view stopped")
    assert "'malformed': 1" in stopped


def test_a_port_in_use_is_a_one_line_error_naming_it(swarm):
    endpoint, _start = swarm
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        out = subprocess.run([*SHOAL, "view", "--connect", endpoint, "--port", str(port)],
                             capture_output=True, text=True, timeout=60)  # fmt: skip
    assert out.returncode == 2
    error = out.stderr.strip().splitlines()[-1]
    assert error.startswith("shoal view: error:") and f"127.0.0.1:{port}" in error and "--port" in error


def test_launch_view_serves_the_run_beside_it_and_stops_it_at_the_end(tmp_path):
    port = free_port()
    launcher = subprocess.Popen([*SHOAL, "launch", "--fish", "3", "--mode", "realtime", "--steps", "250",
                                 "--policy", "classical", "--view", str(port), "--json"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        _info, _channels, got = receive(port, topics=(SCENE_TOPIC, "/fish/2/obs"), per_topic=2)
        assert got[SCENE_TOPIC] and got["/fish/2/obs"]
        out, err = launcher.communicate(timeout=90)
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.communicate()
    assert launcher.returncode == 0, err[-2000:]
    summary = json.loads(out)
    assert summary["steps"] == 250 and summary["cpu_s"]["view"] is not None
    assert "view | view ready" in err and "view | view stopped" in err


def test_the_view_s_errors_are_the_metrics_of_replay_for_every_state():
    rec = read_recording(GOLDEN)
    states = rec.of_type("shoal.SwarmState")
    errors = StepErrors(TaskConfig())
    live = [errors.of(s) for s in states]
    episode = segment_episode(states, 1)
    assert np.array([t for t, _ in live]).tolist() == episode.tracking_sq_cm2.tolist()
    assert np.array([f for _, f in live]).tolist() == episode.formation_sq_cm2.tolist()


def test_an_unwatched_view_advertises_every_fish_and_decodes_only_their_first_messages():
    import foxglove

    node = ViewNode(LiveView(foxglove.Context()), "shoal")  # no server: no channel has a subscriber
    entries = [e for e in read_recording(GOLDEN).entries if e.schema in ("shoal.SwarmState", "shoal.FishObservation",
                                                                         "shoal.FishAction")]  # fmt: skip
    for e in entries:
        node.handle(e.topic, e.data)
    assert node.view.fish == {0, 1, 2, 3}
    assert {f"/fish/{f}/{w}" for f in range(4) for w in ("obs", "action", "errors")} <= set(node.view.channels)
    assert node.view.counts == {} and node.rejects.total == 0
    assert node.unwatched == len(entries) - 4  # only the first message naming each fish was decoded


def test_a_view_that_falls_behind_drops_the_oldest_samples_and_counts_them():
    from replay.view import INBOX_MAX, ViewNode

    class Sample:
        def __init__(self, i):
            self.key_expr, self.payload = f"shoal/fish/{i % 3}/obs", type("P", (), {"to_bytes": lambda s: b"{}"})()

    node = ViewNode(None, "shoal")  # the inbox alone: no server, no session
    for i in range(INBOX_MAX + 25):
        node.on_sample(Sample(i))
    assert len(node.inbox) == INBOX_MAX and node.behind == 25
