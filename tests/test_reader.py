"""The reader's own behaviour beyond conformance: constant columns, streams, summaries."""

from __future__ import annotations

import io

import numpy as np
import pytest

from armtrack.formats.mcap.reader import read_mcap
from armtrack.formats.mcap.writer import McapWriter, WriterSettings
from conftest import NonSeekable


def _file(n, covariance, chunk_size=8192):
    rng = np.random.default_rng(3)
    t = np.arange(n, dtype=np.int64) * 5_000_000
    gyro = rng.normal(size=(n, 3))
    buf = io.BytesIO()
    w = McapWriter(buf, WriterSettings(chunk_size=chunk_size))
    w.write_topic("/forearm/imu", "sensor_msgs/msg/Imu",
                  {"t": t, "angular_velocity": gyro, "angular_velocity_covariance": covariance},
                  frame_id="forearm")
    w.finish()
    return buf.getvalue(), t, gyro


@pytest.mark.parametrize("stream", [False, True])
def test_constant_columns_are_broadcast_views(stream):
    n = 5000
    cov = np.tile(np.diag([1e-4, 2e-4, 3e-4]).ravel(), (n, 1))
    data, t, gyro = _file(n, cov)
    src = NonSeekable(data) if stream else io.BytesIO(data)
    imu = read_mcap(src, ["/forearm/imu"]).topic("/forearm/imu")
    np.testing.assert_array_equal(imu["angular_velocity_covariance"], cov)
    np.testing.assert_array_equal(imu["angular_velocity"], gyro)
    np.testing.assert_array_equal(imu.t, t)
    c = imu["angular_velocity_covariance"]
    assert c.strides[0] == 0 and not c.flags.writeable  # one row, shared
    assert imu["angular_velocity"].flags.writeable


@pytest.mark.parametrize("stream", [False, True])
@pytest.mark.parametrize("change_at", [1, 2500, 4999])
def test_column_constant_at_first_then_changing(stream, change_at):
    """A column that only starts changing in a later chunk is decoded exactly everywhere."""
    n = 5000
    cov = np.tile(np.eye(3).ravel(), (n, 1))
    cov[change_at:, 4] = np.arange(n - change_at) + 2.0
    data, _, gyro = _file(n, cov)
    src = NonSeekable(data) if stream else io.BytesIO(data)
    rec = read_mcap(src, ["/forearm/imu"])
    np.testing.assert_array_equal(rec.topic("/forearm/imu")["angular_velocity_covariance"], cov)
    np.testing.assert_array_equal(rec.topic("/forearm/imu")["angular_velocity"], gyro)


def test_stream_and_file_agree(tmp_path):
    n = 3000
    cov = np.zeros((n, 9))
    data, _, _ = _file(n, cov)
    a = read_mcap(io.BytesIO(data), None, raw=True)
    b = read_mcap(NonSeekable(data), None, raw=True)
    for name in a.topics:
        for col in a.topics[name].columns:
            np.testing.assert_array_equal(a.topics[name][col], b.topics[name][col])
    assert a.raw["/forearm/imu"].data.tobytes() == b.raw["/forearm/imu"].data.tobytes()


def test_a_chunk_whose_ends_are_one_channel_still_splits_its_middle():
    """Two topics of one type in one chunk: the first 64 messages and the last are the first
    topic's, the second's lie between. Each topic gets its own messages (the run was once taken
    for one channel's from its ends, and the second topic's values read as the first's)."""
    rng = np.random.default_rng(8)
    ta = np.arange(200, dtype=np.int64) * 1_000_000
    tb = 100_500_000 + np.arange(50, dtype=np.int64) * 1_000_000
    va, vb = rng.normal(size=(200, 3)), rng.normal(size=(50, 3)) + 10.0
    buf = io.BytesIO()
    w = McapWriter(buf, WriterSettings(chunk_size=1 << 20))
    w.write_topic("/a", "geometry_msgs/msg/Vector3Stamped", {"t": ta, "vector": va}, frame_id="x")
    w.write_topic("/b", "geometry_msgs/msg/Vector3Stamped", {"t": tb, "vector": vb}, frame_id="x")
    w.finish()
    rec = read_mcap(io.BytesIO(buf.getvalue()), ["/a", "/b"])
    assert rec.chunk_count == 1
    np.testing.assert_array_equal(rec.topic("/a").t, ta)
    np.testing.assert_array_equal(rec.topic("/a")["vector"], va)
    np.testing.assert_array_equal(rec.topic("/b")["vector"], vb)


def test_a_flush_behind_writes_the_bytes_a_flush_writes(tmp_path):
    """flush_behind does a flush's work on another thread while topics are added: the same file,
    byte for byte, and a file every reader opens (the mcap package here, as an independent one)."""
    from mcap.reader import make_reader

    rng = np.random.default_rng(12)
    paths = {}
    for kind in ("flush", "flush_behind"):
        paths[kind] = tmp_path / f"{kind}.mcap"
        with open(paths[kind], "wb") as f:
            w = McapWriter(f, WriterSettings(chunk_size=4096))
            for block in range(5):
                t = (block * 100 + np.arange(100, dtype=np.int64)) * 1_000_000
                w.write_topic("/a", "geometry_msgs/msg/Vector3Stamped", {"t": t, "vector": rng.normal(size=(100, 3))},
                              frame_id="x")
                if block == 2:  # a topic that first comes between flushes
                    w.write_topic("/b", "geometry_msgs/msg/QuaternionStamped",
                                  {"t": t, "quaternion": np.tile([1.0, 0, 0, 0], (100, 1))}, frame_id="x")
                getattr(w, kind)()
            w.finish()
        rng = np.random.default_rng(12)
    assert paths["flush"].read_bytes() == paths["flush_behind"].read_bytes()
    with open(paths["flush_behind"], "rb") as f:
        counts = {}
        for _, channel, _ in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts == {"/a": 500, "/b": 100}
