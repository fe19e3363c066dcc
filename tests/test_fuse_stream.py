"""fuse, streamed a few chunks at a time, against the same fuse on the whole recording.

fuse has one path; its blocks come from the file's index, a few chunks at a time, or from the
recording read whole where the index cannot serve (stdin, a bag, stamps to repair). Both must
give the same messages, to the bit, in blocks of any size; the truth here is one block of the
whole recording (which the accuracy tests check against the simulator's truth).
"""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

from armtrack.calibration.saturation import RailTracker, rail_axes
from armtrack.cli.main import cli
from armtrack.formats.mcap.chunk_stream import ALL, ChunkStream
from armtrack.formats.mcap.reader import _defs_for, read_mcap
from armtrack.formats.mcap.writer import McapWriter, WriterSettings, _merge_order
from armtrack.pipeline.engine import source as source_module
from armtrack.pipeline.engine.source import NeedsWholeRecording, open_indexed
from armtrack.pipeline.fuse import bank, fuse_file
from armtrack.pipeline.fuse import run as fuse_run
from conftest import SAMPLE, rechunk, simulate_to


@pytest.fixture(scope="module")
def arm(tmp_path_factory):
    d = tmp_path_factory.mktemp("stream")
    sim, cal = simulate_to(d, "--motion", "fast", "--duration", "30", "--seed", "2", "--profile", "modern")
    small = d / "small.mcap"
    rechunk(sim, small)
    return d, small, cal


@pytest.fixture
def small_blocks(monkeypatch):
    """Blocks of 257 samples and a flush every 1000 messages; counts the blocks streamed and the
    whole reads."""
    monkeypatch.setattr(bank, "BLOCK_SAMPLES", 257)
    monkeypatch.setattr(fuse_run, "FLUSH_MESSAGES", 1000)
    seen = {"blocks": 0, "whole": 0}
    real_blocks, real_whole = fuse_run.read_blocks, source_module.open_whole

    def blocks(*args):
        for b in real_blocks(*args):
            seen["blocks"] += 1
            yield b

    def whole(*args, **kwargs):
        seen["whole"] += 1
        return real_whole(*args, **kwargs)

    monkeypatch.setattr(fuse_run, "read_blocks", blocks)
    monkeypatch.setattr(source_module, "open_whole", whole)
    return seen


def fuse_whole(monkeypatch, *args, **kwargs):
    """fuse_file on the recording read whole, as one block (the index refused)."""
    def refuse(*a, **k):
        raise NeedsWholeRecording("the test reads it whole")

    with monkeypatch.context() as m:
        m.setattr(source_module, "open_indexed", refuse)
        m.setattr(bank, "BLOCK_SAMPLES", 1 << 40)
        return fuse_file(*args, **kwargs)


def assert_same_messages(a, b):
    ra, rb = read_mcap(a, None), read_mcap(b, None)
    assert sorted(ra.topics) == sorted(rb.topics)
    for topic in ra.topics:
        da, db = ra.topics[topic], rb.topics[topic]
        assert len(da) == len(db), topic
        assert np.array_equal(da.log_time, db.log_time), topic
        for name in da.columns:
            assert np.array_equal(da[name], db[name], equal_nan=True), f"{topic} {name}"
        assert da.strings.keys() == db.strings.keys(), topic
        for name in da.strings:
            assert np.array_equal(da.strings[name], db.strings[name]), f"{topic} {name}"
    assert [a.name for a in ra.attachments] == [b.name for b in rb.attachments]
    strip = lambda rec: [(n, {k: v for k, v in m.items() if k != "created_utc"}) for n, m in rec.metadata]  # noqa: E731
    assert strip(ra) == strip(rb)


def assert_streams_as_whole(src, tmp_path, seen, monkeypatch, **options):
    """fuse streams ``src`` in many blocks, and gives what one block of the whole recording gives."""
    streamed, whole = tmp_path / "s.mcap", tmp_path / "w.mcap"
    report = fuse_file(src, streamed, **options)
    assert seen["blocks"] > 20 and seen["whole"] == 0  # it streamed, in many blocks
    expected = fuse_whole(monkeypatch, src, whole, **options)
    assert_same_messages(streamed, whole)
    assert report.to_text() == expected.to_text()
    return report


@pytest.mark.parametrize("compensation", ["on", "off", "both"])
def test_streamed_equals_whole(arm, tmp_path, small_blocks, monkeypatch, compensation):
    d, small, cal = arm
    assert_streams_as_whole(small, tmp_path, small_blocks, monkeypatch, compensation=compensation, cal_file=str(cal))


@pytest.mark.parametrize("compensation", ["on", "both"])
def test_the_smoother_streamed_equals_the_smoother_whole(arm, tmp_path, small_blocks, monkeypatch, compensation):
    """--smoother in blocks, its blocks on disk beside the output (gone afterwards), as one block
    of the whole recording in memory."""
    d, small, cal = arm
    assert_streams_as_whole(small, tmp_path, small_blocks, monkeypatch, compensation=compensation,
                            cal_file=str(cal), smoother=True)
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".armtrack-spill")]


def test_a_baseline_forearm_is_filtered_once(arm, tmp_path, monkeypatch):
    """Without the field (no heading shared) the arm fuses its forearm as the baseline, which is the
    uncompensated forearm: --compensation both filters it once and gives it as both, the same
    messages, to the bit, as filtering it twice."""
    d, small, cal = arm
    pushes = []
    real_push = bank.SegmentStream.push

    def push(self, rows):
        pushes.append(id(self))
        return real_push(self, rows)

    monkeypatch.setattr(bank.SegmentStream, "push", push)
    once, twice = tmp_path / "once.mcap", tmp_path / "twice.mcap"
    fuse_file(small, once, compensation="both", cal_file=str(cal), magnetometer="ignore")
    filters_once = len(set(pushes))
    real_init = bank.FilterBank.__init__

    def init(self, *args):
        real_init(self, *args)
        assert self.forearm_twin
        self.forearm_twin = False

    monkeypatch.setattr(bank.FilterBank, "__init__", init)
    pushes.clear()
    fuse_file(small, twice, compensation="both", cal_file=str(cal), magnetometer="ignore")
    assert (filters_once, len(set(pushes))) == (3, 4)  # upper arm twice, forearm once; else twice
    assert_same_messages(once, twice)
    rec = read_mcap(once, ["/forearm/orientation", "/forearm/orientation/uncompensated"])
    assert np.array_equal(rec.topic("/forearm/orientation")["quaternion"],
                          rec.topic("/forearm/orientation/uncompensated")["quaternion"])


def test_streamed_calibrated_topics(arm, tmp_path, small_blocks, monkeypatch):
    d, small, cal = arm
    calibrated = tmp_path / "calibrated.mcap"
    r = CliRunner().invoke(cli, ["calibrate", "apply", str(small), "--cal", str(cal), "-o", str(calibrated), "-q"])
    assert r.exit_code == 0, r.output
    rechunked = tmp_path / "c.mcap"
    rechunk(calibrated, rechunked)
    assert_streams_as_whole(rechunked, tmp_path, small_blocks, monkeypatch, compensation="both")


def test_streamed_free_imu_on_real_data(tmp_path, small_blocks, monkeypatch):
    """BROAD's hand-held IMU (no arm geometry): fused on its own, streamed as whole."""
    rechunked = tmp_path / "broad.mcap"
    rechunk(SAMPLE, rechunked)
    assert_streams_as_whole(rechunked, tmp_path, small_blocks, monkeypatch, compensation="off")


@pytest.mark.parametrize("magnetometer", ["auto", "use", "ignore"])
def test_streamed_equals_whole_with_an_uncalibrated_magnetometer(tmp_path, small_blocks, monkeypatch, magnetometer):
    """The paper profile's raw session: auto judges the field in a first pass over its topics, leaves
    it out and tells, as the whole read does (the heading errors from the fused attitude too)."""
    sim, _ = simulate_to(tmp_path, "--motion", "session", "--duration", "40", "--seed", "3", "--profile", "paper")
    small = tmp_path / "small.mcap"
    rechunk(sim, small)
    report = assert_streams_as_whole(small, tmp_path, small_blocks, monkeypatch, compensation="both",
                                     magnetometer=magnetometer)
    assert ("looks uncalibrated" in report.to_text()) == (magnetometer == "auto")


def _write_arm(path, gyro_edit=None, stamp_edit=None, chunk_size=8 * 1024):
    """A 2000-sample arm recording (both segments, field at half rate) for the fallbacks."""
    rng = np.random.default_rng(7)
    n = 2000
    t = 1_000_000_000 + np.arange(n, dtype=np.int64) * 5_000_000
    with open(path, "wb") as f:
        w = McapWriter(f, WriterSettings(chunk_size=chunk_size))
        for seg in ("upper_arm", "forearm"):
            gyro = np.round(rng.normal(0, 0.3, (n, 3)), 3)
            acc = rng.normal(0, 0.05, (n, 3)) + [0, 0, 9.81]
            ts = t.copy()
            if gyro_edit is not None:
                gyro_edit(gyro)
            if stamp_edit is not None:
                ts, gyro, acc = stamp_edit(ts, gyro, acc)
            w.write_topic(f"/{seg}/imu", "sensor_msgs/msg/Imu",
                          {"t": ts, "angular_velocity": gyro, "linear_acceleration": acc}, frame_id=seg)
            tm = t[::2] + 1_000_000
            w.write_topic(f"/{seg}/mag", "sensor_msgs/msg/MagneticField",
                          {"t": tm, "magnetic_field": rng.normal(0, 1e-7, (len(tm), 3)) + [2e-5, 0, -4e-5]},
                          frame_id=seg)
        w.finish()


def test_clipped_rates_fall_back_to_the_whole_recording(tmp_path, small_blocks, monkeypatch):
    def clip(gyro):  # the rail held for 5 samples, late in the recording
        gyro[1500:1505, 0] = 4.0

    src = tmp_path / "clipped.mcap"
    _write_arm(src, gyro_edit=clip)
    assert rail_axes(read_mcap(src, ["/upper_arm/imu"]).topic("/upper_arm/imu")["angular_velocity"])[:, 0].sum() == 5
    streamed, whole = tmp_path / "s.mcap", tmp_path / "w.mcap"
    fuse_file(src, streamed, compensation="off")
    assert small_blocks["blocks"] > 0 and small_blocks["whole"] == 1  # began streaming, then read it whole
    fuse_whole(monkeypatch, src, whole, compensation="off")
    assert_same_messages(streamed, whole)


def test_repeated_stamps_fall_back_and_are_logged(tmp_path, small_blocks):
    def repeat(t, gyro, acc):  # sample 1200 recorded twice
        i = np.r_[np.arange(1201), np.arange(1200, len(t))]
        return t[i], gyro[i], acc[i]

    src = tmp_path / "repeat.mcap"
    _write_arm(src, stamp_edit=repeat)
    out = tmp_path / "s.mcap"
    fuse_file(src, out, compensation="off")
    assert small_blocks["whole"] == 1
    rec = read_mcap(out, ["/armtrack/log", "/upper_arm/orientation"])
    assert len(rec.topic("/upper_arm/orientation")) == 2000
    assert len(rec.topic("/armtrack/log")) >= 1


def test_chunk_stream_gives_every_message_once_in_order(arm):
    _, small, _ = arm
    topics = ["/upper_arm/imu", "/upper_arm/mag", "/forearm/imu"]
    rec = read_mcap(small, (), keep_chunks=True)
    whole = read_mcap(small, topics)
    with open(small, "rb") as f:
        stream = ChunkStream(f, str(small), rec.kept_chunks, rec.channels, topics, _defs_for)
        got = {t: [] for t in topics}
        known: dict[str, int] = {}
        for step in stream.steps():
            for topic, piece in step.pieces.items():
                # nothing comes at or before a time the topic was already known whole to
                assert not got[topic] or piece.log_time[0] > known[topic]
                got[topic].append(piece.log_time)
            known = step.known
    assert all(v == ALL for v in known.values())
    for topic in topics:
        assert np.array_equal(np.concatenate(got[topic]), whole.topic(topic).log_time)
        assert len(got[topic]) > 3


def test_chunk_stream_decodes_only_the_messages_picked(arm):
    """fuse's first pass over the field (pick): the messages at the places asked for, no other."""
    _, small, _ = arm
    rec = read_mcap(small, (), keep_chunks=True)
    whole = read_mcap(small, ["/forearm/mag", "/forearm/imu"])
    places = np.array([0, 1, 7, 500, 1499, len(whole.topic("/forearm/mag")) - 1])
    with open(small, "rb") as f:
        stream = ChunkStream(f, str(small), rec.kept_chunks, rec.channels, ["/forearm/mag", "/forearm/imu"],
                             _defs_for, pick={"/forearm/mag": places})
        got = {"/forearm/mag": [], "/forearm/imu": []}
        for step in stream.steps():
            for topic, piece in step.pieces.items():
                got[topic].append((piece.t, piece["magnetic_field"] if topic.endswith("mag") else None))
    mag = whole.topic("/forearm/mag")
    assert np.array_equal(np.concatenate([t for t, _ in got["/forearm/mag"]]), mag.t[places])
    assert np.array_equal(np.concatenate([v for _, v in got["/forearm/mag"]]), mag["magnetic_field"][places])
    assert np.array_equal(np.concatenate([t for t, _ in got["/forearm/imu"]]), whole.topic("/forearm/imu").t)


def test_rail_tracker_asks_what_rail_axes_answers():
    rng = np.random.default_rng(11)
    outcomes = set()
    for _ in range(600):
        n = int(rng.integers(3, 80))
        v = rng.integers(-5, 6, size=(n, 3)).astype(float) * 0.01  # quantized: a step of 0.01
        for _ in range(int(rng.integers(0, 3))):  # runs and spikes, at a rail (+-50 = 5000 steps) or not
            axis, start, length = int(rng.integers(0, 3)), int(rng.integers(0, n)), int(rng.integers(1, 5))
            v[start:start + length, axis] = rng.choice([50.0, -50.0, 0.05, -0.05])
        tracker = RailTracker()
        for part in np.split(v, np.sort(rng.integers(0, n, size=int(rng.integers(0, 6))))):
            tracker.push(part)
        whole = bool(rail_axes(v).any())
        assert tracker.clipped() == whole
        outcomes.add(whole)
    assert outcomes == {True, False}


def test_a_quantized_peak_is_no_rail():
    step = 0.001
    v = np.round(np.random.default_rng(3).normal(0, 0.01, (400, 3)) / step) * step
    v[[10, 40, 70], 0] = 0.5  # the peak three times, apart
    v[100:103, 1] = 0.536  # a slow peak held three samples, 536 steps from zero
    v[200:204, 2] = -32.768  # held at 32768 steps: clipped
    flags = rail_axes(v)
    assert not flags[:, 0].any() and not flags[:, 1].any() and flags[:, 2].sum() == 4


def test_merge_order_is_the_stable_sort_by_group_and_time_or_none_where_none_is_needed():
    rng = np.random.default_rng(5)

    class Plan:
        pass

    for _ in range(500):
        counts = [int(rng.integers(0, 7)) for _ in range(int(rng.integers(1, 5)))]
        times, groups = [], []
        for n in counts:
            x = rng.integers(0, 10, n)
            times.append(np.sort(x) if rng.random() < 0.8 else x)
            groups.append(np.full(n, rng.integers(-1, 3)))
        plan = Plan()
        plan.log_time = np.concatenate(times).astype(np.int64)
        group = np.concatenate(groups).astype(np.int64)
        order = _merge_order(plan, group, counts)
        expected = np.lexsort((plan.log_time, group))
        if order is not None:
            assert np.array_equal(order, expected)
            continue
        # None: the messages need no reordering: each group one run, in time order; the runs put
        # in group order are the sort
        starts = np.flatnonzero(np.r_[True, group[1:] != group[:-1]]) if len(group) else np.array([], int)
        ends = np.r_[starts[1:], len(group)]
        assert len(starts) == len(np.unique(group))
        assert all((np.diff(plan.log_time[a:b]) >= 0).all() for a, b in zip(starts, ends))
        runs = sorted(zip(group[starts], starts, ends))
        assert np.array_equal(np.concatenate([np.arange(a, b) for _, a, b in runs] or [np.array([], int)]), expected)


def test_the_copy_behind_writes_the_bytes_a_copy_in_line_writes(arm, tmp_path):
    _, small, _ = arm
    rec = read_mcap(small, (), keep_chunks=True)
    behind, in_line = tmp_path / "behind.mcap", tmp_path / "in_line.mcap"

    class Unseekable:  # a stream the writer cannot copy behind (it writes in line)
        def __init__(self, f):
            self.f = f

        def write(self, b):
            return self.f.write(b)

        def flush(self):
            self.f.flush()

        def fileno(self):
            return self.f.fileno()

        def seekable(self):
            return False

        def tell(self):
            return self.f.tell()

    for path, wrap in ((behind, lambda f: f), (in_line, Unseekable)):
        with open(path, "wb") as f:
            w = McapWriter(wrap(f))
            w.copy_recording(rec)
            w.write_topic("/extra", "geometry_msgs/msg/QuaternionStamped",
                          {"t": np.arange(10), "quaternion": np.tile([1.0, 0, 0, 0], (10, 1))})
            w.finish()
    assert behind.read_bytes() == in_line.read_bytes()


def test_memory_holds_blocks_not_the_recording(arm, monkeypatch):
    """The feeds hold a few chunks' samples at a time, however long the recording."""
    _, small, _ = arm
    monkeypatch.setattr(bank, "BLOCK_SAMPLES", 257)
    src = open_indexed(small)
    src.sha256()
    feeds = {seg: bank.segment_feed(src, seg, None) for seg in sorted(src.rec.segments)}
    total = src.count("/upper_arm/imu")
    most = 0
    for blocks in bank.read_blocks(src, feeds):
        most = max(most, max(f.pending for f in feeds.values()))
        assert all(b is None or len(b.t_s) < total // 4 for b in blocks.values())
    assert most < total // 4
