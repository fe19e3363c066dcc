"""The live view (capture --live, replay --live): what a Foxglove client receives, against fuse's
output on the same file; a slow client against the recording; the encoder against the file
writer's; the bounded queue; the errors a user can meet."""

from __future__ import annotations

import io
import os
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

pytest.importorskip("foxglove")
pytest.importorskip("websockets")

from live_client import Client, address_of  # noqa: E402
from test_capture import _opened  # noqa: E402

from armtrack.formats.mcap.cdr import decode_message  # noqa: E402
from armtrack.formats.mcap.reader import read_mcap  # noqa: E402
from armtrack.formats.mcap.schemas import message_defs  # noqa: E402

QUATERNION = "geometry_msgs/msg/QuaternionStamped"


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """8 s of the fast motion at 200 Hz, the paper's hardware (seed 1), and fuse's
    --compensation off output of it."""
    d = tmp_path_factory.mktemp("live")
    subprocess.run(["armtrack", "simulate", "--motion", "fast", "--duration", "8", "--rate", "200", "--profile",
                    "paper", "--seed", "1", "-o", str(d / "sim.mcap")], check=True, capture_output=True)
    subprocess.run(["armtrack", "fuse", str(d / "sim.mcap"), "--compensation", "off", "-o", str(d / "fused.mcap")],
                   check=True, capture_output=True)
    return d


def _quaternions(payloads) -> np.ndarray:
    defs = message_defs(QUATERNION)
    q = [decode_message(defs, QUATERNION, p)["quaternion"] for p in payloads]
    return np.array([[m["w"], m["x"], m["y"], m["z"]] for m in q])


@pytest.mark.slow
def test_replay_live_serves_the_orientations_fuse_writes(recording):
    fused = read_mcap(recording / "fused.mcap", ["/upper_arm/orientation", "/forearm/orientation"])
    proc = subprocess.Popen(["armtrack", "replay", str(recording / "sim.mcap"), "--live", "--live-port", "0",
                             "--speed", "4", "--loop"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        url, _ = address_of(proc)
        assert url.startswith("ws://127.0.0.1:")  # localhost unless another address is named
        client = Client(url)
        topics = ["/upper_arm/orientation", "/forearm/orientation"]
        client.wait_for(topics)
        client.subscribe(topics)
        got = client.messages(600)
        client.close()
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err.decode()
    assert "stopped by SIGTERM" in err.decode()
    for topic in topics:
        mine = [(t, p) for name, t, p, _ in got if name == topic]
        assert len(mine) >= 100, (topic, len(mine))
        stamps = np.array([t for t, _ in mine], np.int64)
        q = _quaternions([p for _, p in mine])
        ref = fused.topic(topic)
        at = np.searchsorted(ref.t, stamps)
        assert np.array_equal(ref.t[at], stamps)  # every live message is one of fuse's samples
        np.testing.assert_allclose(q, ref["quaternion"][at], atol=1e-9)  # the same filter, the same estimates


def _feed(proc, data: bytes, client_ready=None) -> None:
    """Write the bytes to the capture's stdin: the first MiB (one read of capture's), then, once
    ``client_ready`` is set, the rest."""
    first = 1 << 20
    proc.stdin.write(data[:first])
    proc.stdin.flush()
    if client_ready is not None:
        assert client_ready.wait(120)
    proc.stdin.write(data[first:])
    proc.stdin.close()


def _messages(path) -> dict:
    import mcap.reader

    out: dict[str, list] = {}
    with open(path, "rb") as f:
        for _, channel, message in mcap.reader.make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((message.log_time, message.publish_time, message.data))
    return out


@pytest.mark.slow
def test_a_slow_client_leaves_the_recording_as_it_is(recording, tmp_path):
    sim = tmp_path / "long.mcap"
    subprocess.run(["armtrack", "simulate", "--motion", "fast", "--duration", "120", "--rate", "200", "--profile",
                    "paper", "--seed", "2", "-o", str(sim)], check=True, capture_output=True)
    subprocess.run(["armtrack", "emulate", str(sim), "-o", str(tmp_path / "bytes.bin")], check=True,
                   capture_output=True)
    data = (tmp_path / "bytes.bin").read_bytes()
    assert len(data) > 1 << 20  # two reads of capture's: the client subscribes after the first

    plain = subprocess.Popen(["armtrack", "capture", "--from-file", "-", "-o", str(tmp_path / "plain.mcap")],
                             stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    _feed(plain, data)
    assert plain.wait(120) == 0, plain.stderr.read().decode()

    watched = subprocess.Popen(["armtrack", "capture", "--from-file", "-", "--live", "--live-port", "0", "-o",
                                str(tmp_path / "watched.mcap")], stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    ready = threading.Event()
    writer = threading.Thread(target=_feed, args=(watched, data, ready))
    writer.start()
    try:
        url, _ = address_of(watched)
        client = Client(url)
        client.wait_for(["/upper_arm/imu", "/forearm/imu", "/upper_arm/orientation"])
        client.subscribe(sorted(client.channels))  # and never reads again
        ready.set()
        writer.join(120)
        assert watched.wait(120) == 0, watched.stderr.read().decode()
        err = watched.stderr.read().decode()
        client.close()
    finally:
        ready.set()
        if watched.poll() is None:
            watched.kill()
    assert "live view:" in err and "blocks shown" in err
    a, b = _messages(tmp_path / "plain.mcap"), _messages(tmp_path / "watched.mcap")
    assert sorted(a) == sorted(b)
    for topic in a:
        assert a[topic] == b[topic], topic
    assert sum(len(v) for v in a.values()) > 40_000


def test_the_encoder_gives_the_file_writers_bytes():
    """One encoder: the live payloads are the messages the file writer writes for the same columns."""
    import mcap.reader

    from armtrack.formats.mcap.writer import McapWriter
    from armtrack.pipeline.live.encode import TopicEncoder

    rng = np.random.default_rng(3)
    n = 7
    t = np.arange(n, dtype=np.int64) * 5_000_000 + 1_700_000_000_000_000_000
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    topics = {
        "/q": (QUATERNION, {"t": t, "quaternion": q}, "world", None),
        "/joints": ("sensor_msgs/msg/JointState", {"t": t, "position": rng.normal(size=(n, 5)),
                                                   "velocity": np.zeros((n, 0)), "effort": np.zeros((n, 0))},
                    "", {"name": list("abcde")}),
        "/tf": ("tf2_msgs/msg/TFMessage", {"transforms[0].header.stamp": t,
                                           "transforms[0].transform.rotation": q,
                                           "transforms[1].header.stamp": t,
                                           "transforms[1].transform.translation": rng.normal(size=(n, 3))},
                "", {"transforms[0].header.frame_id": "a", "transforms[0].child_frame_id": "b",
                     "transforms[1].header.frame_id": "b", "transforms[1].child_frame_id": "c"}),
    }
    buf = io.BytesIO()
    w = McapWriter(buf)
    encoder = TopicEncoder()
    mine = {}
    for topic, (type_name, columns, frame_id, strings) in topics.items():
        w.write_topic(topic, type_name, columns, frame_id=frame_id, strings=strings, log_time=t)
        mine[topic] = [r.tobytes() for r in encoder.encode(topic, type_name, columns, frame_id, strings)]
    w.finish()
    buf.seek(0)
    theirs: dict[str, list] = {}
    for _, channel, message in mcap.reader.make_reader(buf).iter_messages():
        theirs.setdefault(channel.topic, []).append(message.data)
    assert theirs == mine


def test_a_live_side_that_falls_behind_drops_blocks_and_never_holds_the_caller_up():
    from armtrack.pipeline.live.view import QUEUE_BLOCKS, LiveView

    release = threading.Event()
    seen = []

    def consume(block):
        release.wait(30)
        seen.append(block)

    view = LiveView(consume)
    t0 = time.perf_counter()
    for i in range(3 * QUEUE_BLOCKS):
        view.offer(i)
    assert time.perf_counter() - t0 < 1.0  # never waited for the stuck consumer
    release.set()
    view.close()
    assert view.dropped >= 3 * QUEUE_BLOCKS - QUEUE_BLOCKS - 1
    assert len(seen) == 3 * QUEUE_BLOCKS - view.dropped
    assert seen == sorted(seen)  # what is shown is shown in order
    assert f"{view.dropped} dropped" in view.summary()


def test_a_port_in_use_is_a_clear_error(recording):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = subprocess.run(["armtrack", "replay", str(recording / "sim.mcap"), "--live", "--live-port", str(port)],
                           capture_output=True, text=True, timeout=120)
    assert r.returncode == 1
    assert r.stderr.startswith(f"Error: the live view cannot listen on 127.0.0.1:{port}"), r.stderr
    assert "--live-port" in r.stderr and "Traceback" not in r.stderr


def test_without_foxglove_sdk_the_error_says_what_to_install(recording, monkeypatch):
    from click.testing import CliRunner

    from armtrack.cli.main import cli

    monkeypatch.setitem(sys.modules, "foxglove", None)  # as if it were not installed
    r = CliRunner().invoke(cli, ["replay", str(recording / "sim.mcap"), "--live"])
    assert r.exit_code == 1
    assert "Error: the live view needs foxglove-sdk: pip install 'armtrack[live]'" in r.output


def test_live_options_without_live_are_refused(recording, tmp_path):
    r = subprocess.run(["armtrack", "capture", "--from-file", os.devnull, "--live-port", "9000", "-o",
                        str(tmp_path / "x.mcap")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "Error: --live-host and --live-port need --live" in r.stderr
    r = subprocess.run(["armtrack", "replay", str(recording / "sim.mcap")], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 1 and "give --live" in r.stderr


def test_a_bad_cpu_share_is_a_clear_error(monkeypatch):
    from armtrack.device.wire_profile import WireProfile
    from armtrack.errors import ArmtrackError
    from armtrack.pipeline.live.capture import LiveCapture

    monkeypatch.setenv("ARMTRACK_LIVE_CPU_SHARE", "lots")
    with pytest.raises(ArmtrackError, match="ARMTRACK_LIVE_CPU_SHARE must be a share of one core"):
        LiveCapture(WireProfile.from_device("paper"), "paper", port=0)


@pytest.mark.slow
def test_capture_live_on_a_pty_serves_every_frame_fused(recording, tmp_path):
    import signal

    from armtrack.device.wire_profile import WireProfile
    from armtrack.pipeline.capture.emulate import frame_stream

    data, module, t_dev, _ = frame_stream(recording / "sim.mcap", WireProfile.from_device("paper"))
    first = t_dev < t_dev[0] + 4.0  # 4 s of frames, at their own pace: the filter starts after 2
    data, module = np.frombuffer(data, np.uint8).reshape(-1, 31)[first].tobytes(), module[first]
    master, slave = os.openpty()
    tty = os.ttyname(slave)
    out = tmp_path / "live.mcap"
    proc = subprocess.Popen(["armtrack", "capture", "--port", tty, "--live", "--live-port", "0", "-o", str(out)],
                            stderr=subprocess.PIPE)
    try:
        url, _ = address_of(proc)
        client = Client(url)
        topics = ["/upper_arm/orientation", "/upper_arm/imu"]
        client.wait_for(topics)  # declared before the address was printed
        client.subscribe(topics)
        _opened(proc, tty)
        start = time.monotonic()
        for k, i in enumerate(range(0, len(data), 31 * 4)):  # 4 frames every 10 ms: the recorded pace
            os.write(master, data[i:i + 31 * 4])
            time.sleep(max(0.0, start + (k + 1) * 0.01 - time.monotonic()))
        n = int((module == 1).sum())
        got = client.messages(2 * n, timeout=60)
        client.close()
        proc.send_signal(signal.SIGINT)
        err = proc.communicate(timeout=60)[1].decode()
    finally:
        os.close(master)
        os.close(slave)
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "live view:" in err and "dropped" not in err
    raw = np.array([t for topic, t, _, _ in got if topic == "/upper_arm/imu"], np.int64)
    fused = [(t, p) for topic, t, p, _ in got if topic == "/upper_arm/orientation"]
    assert len(raw) == n  # every frame, forwarded
    assert len(fused) == n  # every frame fused: 6-axis, the filter waits on no later sample
    stamps = np.array([t for t, _ in fused], np.int64)
    # each orientation at its frame's stamp, to the float seconds the filter keeps time in (as fuse's)
    assert np.abs(stamps - raw[: len(stamps)]).max() < 1000
    q = _quaternions([p for _, p in fused])
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)
    recorded = read_mcap(out, ["/upper_arm/imu"]).topic("/upper_arm/imu").t
    assert len(recorded) == n  # the recording has every frame too
    # the view's host clock sees the arrivals the capture's sees: the stamps agree but for the
    # offset (the capture's is the least latency of its first flush's frames, the view's of its
    # first batch's: a few ms, more on a loaded machine)
    offset = raw - recorded
    assert np.ptp(offset) < 1e6 and abs(np.median(offset)) < 250e6, (np.ptp(offset), np.median(offset))


def test_the_cpu_budget_keeps_its_share_on_average_and_lets_a_dear_push_through():
    from armtrack.pipeline.live.view import CpuBudget

    def run(costs_s, interval_s=0.01, share=0.15):
        """Pushes of the given CPU costs (each taking its cost of wall time), every interval_s at
        the soonest, as LiveView spaces them: the rests, and the share of one core taken."""
        budget, now, last_end, rests = CpuBudget(share), 0.0, 0.0, []
        for cost in costs_s:
            end = now + cost
            rest = budget.rest(cost, end - last_end)
            rests.append(rest)
            last_end = end
            now = end + max(rest, interval_s - cost)
        return np.array(rests), sum(costs_s) / now

    rests, share = run([0.001] * 1000)  # 10 % of a core: under the share, never held back
    assert rests.max() == 0.0 and share == pytest.approx(0.1, rel=0.01)
    rests, share = run(([0.004] + [0.001] * 3) * 250)  # 17.5 % on average: held to 15 %
    assert share == pytest.approx(0.15, rel=0.02)
    rests, _ = run([0.001] * 50 + [0.003] + [0.001] * 50)  # one dear push, paid by the credit
    assert rests.max() == 0.0  # (a rest after each push of its cost / share would be 20 ms)


def test_the_live_arm_sends_the_orientations_at_once_and_the_rest_with_the_arm(monkeypatch):
    import armtrack.pipeline.live.arm as live_arm
    from armtrack.arm import ArmGeometry
    from armtrack.formats.mcap.topic_data import TopicData
    from armtrack.pipeline.fuse.feed import SegmentFeed
    from armtrack.pipeline.fuse.run import fuse_job, stage_gyro_sampling
    from armtrack.pipeline.live.arm import LiveArm, orientation_topic
    from armtrack.units import STANDARD_GRAVITY

    class Out:
        def __init__(self):
            self.written: list[tuple[str, int]] = []  # (topic, rows), in order

        def declare(self, topic, type_name):
            pass

        def watched(self, topic):
            return True

        def write_topic(self, topic, type_name, columns, **_):
            self.written.append((topic, len(columns["t"]) if "t" in columns else len(_["log_time"])))

        def rows(self, topic):
            return sum(n for t, n in self.written if t == topic)

    out = Out()
    segments = ("forearm", "upper_arm")
    feeds = {seg: SegmentFeed(seg, f"/{seg}/imu", None, None, None, None, rails=False) for seg in segments}
    arm = LiveArm(out, feeds, fuse_job(None, stage_gyro_sampling("capture", {"profile": "paper"}), "off"), ArmGeometry())
    rng = np.random.default_rng(3)

    def push(k0, n):
        t = (np.arange(k0, k0 + n, dtype=np.int64) + 1000) * 5_000_000
        pieces = {f"/{seg}/imu": TopicData(f"/{seg}/imu", "sensor_msgs/msg/Imu", t,
                                           {"t": t, "angular_velocity": rng.normal(0, 0.1, (n, 3)),
                                            "linear_acceleration": np.tile([0.0, 0.0, STANDARD_GRAVITY], (n, 1))},
                                           {"frame_id": seg}) for seg in segments}
        arm.push(pieces, {topic: int(t[-1]) for topic in pieces})

    class Clock:  # a push every 10.1 ms (10 ms of samples)
        now = 0.0

        @classmethod
        def monotonic(cls):
            return cls.now

    monkeypatch.setattr(live_arm, "time", Clock)
    push(0, 600)  # 3 s: the filters start, and give them all
    k = 600
    for _ in range(30):  # 10 ms of samples each
        Clock.now += 0.0101
        before = len(out.written)
        push(k, 2)
        k += 2
        for seg in segments:  # every sample's orientation, out as the push returns
            assert out.rows(orientation_topic(seg)) == k
        assert {t for t, _ in out.written[before:before + 2]} == {orientation_topic(s) for s in segments}  # first
    blocks = [n for t, n in out.written if t == "/arm/joint_angles"][1:]
    every = int(np.ceil(live_arm.OTHERS_INTERVAL_S / 0.0101))  # pushes
    assert 1 < every < 30 and len(blocks) == 30 // every and set(blocks) == {2 * every}
    arm.flush()
    for topic in ("/arm/joint_angles", "/tf", "/arm/markers", "/upper_arm/fusion", "/forearm/fusion",
                  "/upper_arm/imu"):
        assert out.rows(topic) == k, topic  # ...and, flushed, every sample is in every topic
