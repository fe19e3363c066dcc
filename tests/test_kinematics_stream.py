"""kinematics in blocks: the same arm, to the bit, however the recording is cut.

kinematics reads a fused file in passes over its blocks (pipeline/kinematics): the truth here is
the same stage given the recording in few, large blocks (the accuracy tests check that one
against the simulator's truth), and each streamed piece of the core against itself fed at once.
"""

from __future__ import annotations

import numpy as np
import pytest

from armtrack.formats.mcap.reader import read_mcap
from armtrack.formats.mcap.writer import McapWriter, WriterSettings
from armtrack.kinematics.axis_fit import FitWindows
from armtrack.kinematics.gyro_heading import GyroHeading, quaternion_with_gyro_heading
from armtrack.kinematics.joint_center import CenterSamples
from armtrack.kinematics.joint_filter import (JointFilterSettings, JointFilterStream, JointModel, JointRows,
                                             adapt_samples, field_interval, mean_rate, relative_orientation)
from armtrack.pipeline.kinematics import kinematics_file
from armtrack.quaternion import quaternion_normalize
from conftest import rechunk, simulate_to


def _cuts(rng, n, k=40):
    """Block boundaries: the first samples one by one, then k random ones."""
    inner = np.sort(rng.choice(np.arange(4, n), size=k, replace=False))
    return np.unique(np.r_[0, 1, 2, 3, inner, n])


def test_the_joint_filter_in_blocks_is_the_joint_filter_at_once():
    rng = np.random.default_rng(21)
    n = 6000
    t = np.cumsum(rng.uniform(0.009, 0.011, n))
    w1, w2 = rng.normal(0, 0.8, (n, 3)), rng.normal(0, 0.8, (n, 3))
    up1 = rng.normal(0, 0.2, (n, 3)) + [0, 0, 1]
    up2 = rng.normal(0, 0.2, (n, 3)) + [0, 0.3, 1]
    m1, m2 = rng.normal(0, 0.1, (n, 3)) + [1, 0, -1], rng.normal(0, 0.1, (n, 3)) + [0.9, 0.2, -1]
    ok = rng.random(n) < 0.4  # a trusted field at some samples
    model = JointModel("elbow", np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), 0.05)
    q0 = quaternion_normalize(np.array([1.0, 0.1, -0.2, 0.3]))
    settings = JointFilterSettings(block_s=3.0, lag_s=1.5)
    whole = relative_orientation(t, w1, w2, up1, up2, model, q0, settings, field1=m1, field2=m2, field_ok=ok)
    rows = JointRows.of(t, w1, w2, up1, up2, m1, m2, ok)
    cuts = _cuts(rng, n)
    stream = JointFilterStream(model, q0, settings, True, rate_hz=mean_rate(n, t[0], t[-1]),
                               start=rows.take(0, adapt_samples(t)), field_interval=field_interval(t, rows.ok))
    parts = [stream.push(rows.take(a, b)) for a, b in zip(cuts[:-1], cuts[1:])] + [stream.finish()]
    q = np.concatenate([p[0] for p in parts])
    flags = np.concatenate([p[4] for p in parts])
    assert len(q) == n
    np.testing.assert_array_equal(q, whole.q)
    np.testing.assert_array_equal(flags, whole.flags)
    assert (flags & 4).any()  # the field took part (the kernel's FLAG_MAG)


def fit_samples(t_s, w1, w2) -> np.ndarray:
    """The places of the samples a fit uses: FitWindows fed the whole recording at once."""
    windows = FitWindows()
    windows.push(np.asarray(t_s, float), w1, w2, index=np.arange(len(t_s)))
    chosen = windows.samples()
    return chosen["index"] if chosen else np.zeros(0, np.int64)


def test_fit_windows_in_blocks_pick_what_the_whole_recording_picks():
    rng = np.random.default_rng(8)
    for _ in range(20):
        n = int(rng.integers(500, 60000))
        t = np.cumsum(rng.uniform(0.004, 0.02, n))
        w1 = rng.normal(0, 0.15, (n, 3)) * (rng.random((n, 1)) < rng.random())
        w2 = rng.normal(0, 0.1, (n, 3))
        whole = fit_samples(t, w1, w2)
        windows = FitWindows()
        cuts = _cuts(rng, n)
        for a, b in zip(cuts[:-1], cuts[1:]):
            windows.push(t[a:b], w1[a:b], w2[a:b], index=np.arange(a, b))
        got = windows.samples()
        np.testing.assert_array_equal(got["index"] if got else np.zeros(0, np.int64), whole)


def test_the_gyro_heading_in_blocks_is_the_gyro_heading_at_once():
    rng = np.random.default_rng(2)
    n = 5000
    t = np.cumsum(rng.uniform(0.004, 0.006, n))
    q = quaternion_normalize(np.cumsum(rng.normal(0, 0.01, (n, 4)), axis=0) + [1, 0, 0, 0])
    w = rng.normal(0, 1, (n, 3))
    for average in (True, False):
        whole = quaternion_with_gyro_heading(t, q, w, average)
        heading = GyroHeading(average)
        cuts = _cuts(rng, n)
        parts = np.concatenate([heading.push(t[a:b], q[a:b], w[a:b]) for a, b in zip(cuts[:-1], cuts[1:])])
        np.testing.assert_array_equal(parts, whole)


@pytest.mark.parametrize("soft_tissue", [False, True])
def test_the_centre_s_samples_in_blocks_are_those_of_the_whole_recording(soft_tissue):
    rng = np.random.default_rng(4)
    n = 70_000  # more than MAX_FIT_SAMPLES * CANDIDATE_FACTOR: every stride-th sample is a candidate
    t = np.arange(n) * 0.005
    slow = np.sin(0.7 * t)[:, None] * [1.2, 0.5, 0.2]  # an arm's swing, and a strap's wobble on it
    w1, w2 = slow + rng.normal(0, 0.6, (n, 3)), 0.8 * slow + rng.normal(0, 0.6, (n, 3))
    f1, f2 = rng.normal(0, 2, (n, 3)), rng.normal(0, 2, (n, 3))
    q = quaternion_normalize(rng.normal(0, 1, (n, 4)))
    whole = CenterSamples(n, 0.005, soft_tissue)
    whole.push(t, q, w1, f1, w2, f2, final=True)
    blocks = CenterSamples(n, 0.005, soft_tissue)
    cuts = _cuts(rng, n)
    for a, b in zip(cuts[:-1], cuts[1:]):
        blocks.push(t[a:b], q[a:b], w1[a:b], f1[a:b], w2[a:b], f2[a:b])
    blocks.finish()
    x, y = whole.samples(), blocks.samples()
    assert 1000 < len(x["q"]) <= 6000
    for key in x:
        np.testing.assert_array_equal(y[key], x[key], err_msg=key)


@pytest.fixture(scope="module")
def fused_chain(tmp_path_factory):
    """A 9-axis elbow on straps at 100 Hz, fused without lever arms, in small chunks (many blocks)
    and as it was written (a few)."""
    from click.testing import CliRunner

    from armtrack.cli.main import cli

    d = tmp_path_factory.mktemp("kinstream")
    sim, cal = simulate_to(d, "--motion", "joint", "--duration", "120", "--rate", "100", "--profile", "modern",
                           "--seed", "23", "--joint", "elbow", "--mounts", "random", "--geometry", "unknown",
                           "--wobble", "6", "--local-disturbances", "0.05")
    fused = d / "fused.mcap"
    r = CliRunner().invoke(cli, ["fuse", str(sim), "--cal", str(cal), "--compensation", "off", "-q", "-o",
                                 str(fused)])
    assert r.exit_code == 0, r.output
    small = d / "small.mcap"
    rechunk(fused, small)
    return d, fused, small


def _arm_topics(path):
    rec = read_mcap(path, None)
    return rec, {t: d for t, d in rec.topics.items() if t.startswith(("/arm/", "/tf")) or t.endswith(
        ("/position", "/constrained"))}


@pytest.mark.parametrize("align", ["motion", "none"])
def test_kinematics_in_many_blocks_equals_kinematics_in_few(fused_chain, tmp_path, align):
    d, fused, small = fused_chain
    few, many = tmp_path / "few.mcap", tmp_path / "many.mcap"
    options = dict(align_pose=align, elbow_constraint=True)
    report_few = kinematics_file(str(fused), str(few), **options)
    report_many = kinematics_file(str(small), str(many), **options)
    assert report_many.to_text() == report_few.to_text()
    rec_few, a = _arm_topics(few)
    rec_many, b = _arm_topics(many)
    assert sorted(a) == sorted(b) and len(a) >= 10
    for topic in a:
        assert np.array_equal(a[topic].t, b[topic].t), topic
        for name, col in a[topic].columns.items():
            np.testing.assert_array_equal(b[topic][name], col, err_msg=f"{topic} {name}")
    assert rec_few.metadata_records("armtrack.joint") == rec_many.metadata_records("armtrack.joint")
    # the small-chunk file streamed: its chunks hold far fewer samples than the recording
    assert rec_many.chunk_count > 50
    # the passes' spill files are gone
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".armtrack-spill")]


def test_kinematics_of_the_recording_read_whole_is_the_streamed_one(fused_chain, tmp_path):
    """stdin has no index: the same stage, given the recording as one block."""
    d, fused, _ = fused_chain
    streamed, whole = tmp_path / "s.mcap", tmp_path / "w.mcap"
    kinematics_file(str(fused), str(streamed), align_pose="motion", elbow_constraint=True)
    with open(fused, "rb") as f:
        kinematics_file(f, str(whole), align_pose="motion", elbow_constraint=True)
    _, a = _arm_topics(streamed)
    _, b = _arm_topics(whole)
    for topic in a:
        for name, col in a[topic].columns.items():
            np.testing.assert_array_equal(b[topic][name], col, err_msg=f"{topic} {name}")


def test_a_last_chunk_that_spans_the_recording_keeps_the_arm_in_time_order(tmp_path):
    """A fused file's last flush puts each topic's tail beside a message at its start (the log):
    that chunk starts first and is read before the middle ones. The arm still comes in time
    order, every stamp once (it once came with a jump back, and the last stamp twice)."""
    from armtrack.arm import ArmGeometry
    from armtrack.formats.mcap.log_records import log_record

    rng = np.random.default_rng(31)
    n = 2010
    t = 1_000_000_000 + np.arange(n, dtype=np.int64) * 5_000_000
    q = {seg: quaternion_normalize(rng.normal(0, 0.05, (n, 4)) + [1.0, 0, 0, 0]) for seg in ("upper_arm", "forearm")}
    src = tmp_path / "fused.mcap"
    with open(src, "wb") as f:
        w = McapWriter(f, WriterSettings(chunk_size=8 * 1024))
        for a, b in ((0, 1000), (1000, 2000), (2000, n)):
            for seg in q:
                w.write_topic(f"/{seg}/orientation", "geometry_msgs/msg/QuaternionStamped",
                              {"t": t[a:b], "quaternion": q[seg][a:b]}, frame_id="world")
            if b == n:  # the tail beside a message at the start: one chunk of small topics
                w.write_messages("/armtrack/log", "rcl_interfaces/msg/Log", [log_record(int(t[0]), "a note", "test")],
                                 t[:1])
                w.add_attachment("arm.json", ArmGeometry().to_json().encode())
                w.finish()
            else:
                w.flush()
    chunks = read_mcap(src, (), keep_chunks=True).kept_chunks
    assert sorted(c.ref.start_time for c in chunks)[:2] == [t[0], t[0]]  # the last chunk starts at the start
    out = tmp_path / "k.mcap"
    kinematics_file(str(src), str(out), align_pose="none")
    elbow = read_mcap(out, ["/arm/elbow"]).topic("/arm/elbow")
    np.testing.assert_array_equal(elbow.t, t)
