"""The smoother in blocks gives what the whole-recording smoother gave, whatever the blocks.

The reference is the whole-recording smoother as it was before (tests/smoother_reference.py:
numpy over the whole recording, its own copies of the field's judgement). Each case cuts the
recording into pushes and the store into blocks of other sizes, tiny ones among them, and
holds every output to it within 1e-9 (they agree to the bit).
"""

from __future__ import annotations

import os

import numpy as np
import pytest

import smoother_reference as reference
from armtrack.arm import ArmGeometry
from armtrack.errors import ArmtrackError
from armtrack.fusion import FusionSettings, estimate_orientation
from armtrack.fusion.arm import SegmentInput, fuse_arm, interpolate_rows
from armtrack.fusion.arm_smoother import SmoothedArmStream, SmoothedSegmentStream
from armtrack.fusion.arm_stream import StreamOutput, samples, sensor_lever_arms
from armtrack.fusion.block_store import MemoryStore
from armtrack.fusion.kernel import FLAG_MAG_USED, FLAG_RESET
from armtrack.fusion.result import concatenate_results
from armtrack.fusion.smoother_stream import BlockSmoother, bytes_per_sample
from armtrack.pipeline.engine.spill import DiskStore
from armtrack.simulation.simulator import SimulationSettings, simulate

FIELDS = ("q", "bias", "epsilon", "innovation", "nis", "flags", "attitude_var")


class LoggingStore(MemoryStore):
    """A memory store that remembers which streams were written (which passes ran)."""

    def __init__(self):
        super().__init__()
        self.names: set[str] = set()

    def append(self, stream, block):
        self.names.add(stream.rsplit("/", 1)[-1])
        super().append(stream, block)


def assert_same(got, want, what=""):
    for f in FIELDS:
        a, b = getattr(got, f), getattr(want, f)
        assert a.shape == b.shape, (what, f)
        if f == "flags":
            assert np.array_equal(a, b), (what, f)
        else:
            # relative too: an NIS of hundreds (a disturbed field) carries the delay's last bits
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9, equal_nan=True, err_msg=f"{what} {f}")


def cuts(n, rng, count):
    """Push boundaries: ``count`` random cuts of n samples."""
    inner = np.sort(rng.choice(np.arange(1, n), min(count, n - 1), replace=False))
    return list(zip(np.r_[0, inner], np.r_[inner, n]))


@pytest.fixture(scope="module")
def disturbed_forearm():
    """40 s of fast motion at 200 Hz with magnetic disturbances, a 2.5 s gap at sample 3000,
    clipped gyro stretches flagged."""
    sim = simulate(SimulationSettings(motion="fast", duration_s=40, seed=5, rate_hz=200.0,
                                      disturbance_rate_per_s=0.1, disturbance_s=2.0))
    r = sim.recordings["forearm"]
    t = r.t_ns / 1e9
    t[3000:] += 2.5
    rail = 0.8 * np.abs(r.gyro).max(axis=0)
    sat = np.abs(r.gyro) >= rail
    gyro = np.clip(r.gyro, -rail, rail)
    return t, gyro, r.accel, interpolate_rows(r.t_ns, r.mag_t_ns, r.mag), sat


def _smoothed(settings, t, gyro, acc, mag, blocks, block_samples, store=None, **kw):
    store = store if store is not None else MemoryStore()
    s = BlockSmoother(settings, has_mag=mag is not None, store=store, block_samples=block_samples,
                      acc_world_offset="acc_world_offset" in kw, q0=kw.pop("q0", None))
    for a, b in blocks:
        s.push(t[a:b], gyro[a:b], acc[a:b], None if mag is None else mag[a:b], **{k: v[a:b] for k, v in kw.items()})
    return concatenate_results([result for _, result in s.finish()])


@pytest.mark.parametrize("with_mag", [True, False])
def test_blocks_of_any_size_give_the_whole_recording_smoother(disturbed_forearm, with_mag):
    t, gyro, acc, mag, sat = disturbed_forearm
    mag = mag if with_mag else None
    s = FusionSettings()
    want = reference.smooth(t, gyro, acc, mag, settings=s, gyro_saturated=sat)
    assert want.flags[3000] & FLAG_RESET and sat.any()
    assert_same(estimate_orientation(t, gyro, acc, mag, settings=s, gyro_saturated=sat, smoother=True), want, "whole")
    rng = np.random.default_rng(11)
    # the first block ends inside the initial window (0.2 s = 40 samples) and inside the reference
    # field's 2 s; blocks and pushes end at the gap, one sample before and after it
    for block_samples, blocks in ((13, [(0, 2999), (2999, 3001), (3001, len(t))]),
                                  (50, [(0, 3000), (3000, 3001), (3001, len(t))]), (399, cuts(len(t), rng, 5)),
                                  (3000, [(0, len(t))])):
        store = LoggingStore()
        got = _smoothed(s, t, gyro, acc, mag, blocks, block_samples, store=store, gyro_saturated=sat)
        assert_same(got, want, f"{block_samples} {blocks[:3]}")
        assert not store._streams  # every stream given back
        if with_mag:
            assert "forward2" in store.names  # the disturbances made the second forward pass run
    # the tiniest blocks, pushes of a sample or a few, on the first 16 s (the gap among them)
    n = 3200
    want = reference.smooth(t[:n], gyro[:n], acc[:n], None if mag is None else mag[:n], settings=s,
                            gyro_saturated=sat[:n])
    got = _smoothed(s, t[:n], gyro[:n], acc[:n], None if mag is None else mag[:n], cuts(n, rng, 1200), 2,
                    gyro_saturated=sat[:n])
    assert_same(got, want, "blocks of 2")


def test_the_second_pass_runs_only_where_a_disturbed_field_was_used():
    """Without a disturbance (ideal sensors) the forward pass's own field is kept, as over the
    whole recording."""
    sim = simulate(SimulationSettings(motion="slow", duration_s=20, seed=3, rate_hz=100.0, mag_rate_hz=100.0,
                                      sensor_errors=False))
    r = sim.recordings["upper_arm"]
    t, mag = r.t_ns / 1e9, interpolate_rows(r.t_ns, r.mag_t_ns, r.mag)
    s = FusionSettings()
    want = reference.smooth(t, r.gyro, r.accel, mag, settings=s)
    store = LoggingStore()
    assert_same(_smoothed(s, t, r.gyro, r.accel, mag, cuts(len(t), np.random.default_rng(1), 9), 64, store=store),
                want)
    assert "forward" in store.names and "forward2" not in store.names
    assert (want.flags & FLAG_MAG_USED).any()


def test_a_world_offset_an_initial_attitude_and_masks(disturbed_forearm):
    """acc_world_offset, acc_ok, mag_ok as fuse gives them, and q0 (the recording one piece, its
    gap not cut)."""
    t, gyro, acc, mag, sat = disturbed_forearm
    rng = np.random.default_rng(4)
    kw = dict(acc_world_offset=rng.normal(0, 0.3, (len(t), 3)), acc_ok=rng.random(len(t)) > 0.05,
              mag_ok=rng.random(len(t)) > 0.5)
    s = FusionSettings(mag_delay_s=0.004)
    for q0 in (None, np.array([0.9, 0.1, -0.3, 0.2]) / np.linalg.norm([0.9, 0.1, -0.3, 0.2])):
        want = reference.smooth(t, gyro, acc, mag, settings=s, q0=q0, **kw)
        got = _smoothed(s, t, gyro, acc, mag, cuts(len(t), rng, 40), 333, q0=q0, **kw)
        assert_same(got, want, f"q0 {q0 is not None}")


def test_the_delay_from_blocks_on_real_data():
    """The BROAD excerpt's magnetometer reads 11 ms late: the delay, the reference field and the
    disturbed samples judged in blocks, as over the whole recording."""
    from armtrack.formats.mcap.reader import read_mcap
    from armtrack.fusion import magnetic
    from conftest import SAMPLE

    rec = read_mcap(SAMPLE, ["/forearm/imu", "/forearm/mag"])
    imu, mag = rec.topic("/forearm/imu"), rec.topic("/forearm/mag")
    t, gyro, acc, m = imu.t / 1e9, imu["angular_velocity"], imu["linear_acceleration"], mag["magnetic_field"]
    delay = reference.estimate_delay(t, gyro, m)
    assert 0.010 < delay < 0.013
    dt = float(np.median(np.diff(t)))
    got = []
    for count in (1, 3, 700):
        parts = cuts(len(t), np.random.default_rng(count), count - 1) if count > 1 else [(0, len(t))]
        got.append(magnetic.delay_of_blocks(lambda: ((gyro[a:b], m[a:b]) for a, b in parts), len(t), dt))
    assert got[0] == got[1] == got[2]  # to the bit, however the recording is cut
    assert abs(got[0] - delay) < 1e-12  # the reference's sums are numpy's pairwise ones, armtrack's in order
    s = FusionSettings.free_imu()
    want = reference.smooth(t, gyro, acc, m, settings=s)
    got = _smoothed(s, t, gyro, acc, m, cuts(len(t), np.random.default_rng(2), 30), 1000)
    assert_same(got, want, "broad")


def _arm_inputs(seed=2, forearm_mag=True, duration_s=30.0):
    sim = simulate(SimulationSettings(motion="fast", duration_s=duration_s, seed=seed, rate_hz=200.0,
                                      disturbance_rate_per_s=0.1, disturbance_s=2.0))
    inputs = {}
    for seg in ("upper_arm", "forearm"):
        r = sim.recordings[seg]
        mag = interpolate_rows(r.t_ns, r.mag_t_ns, r.mag) if (seg == "upper_arm" or forearm_mag) else None
        inputs[seg] = SegmentInput(r.t_ns / 1e9, r.gyro, r.accel, mag, gyro_saturated=np.abs(r.gyro) > 6.0)
    return inputs


def _arm_in_blocks(arm, inputs, rng, count):
    """Push both segments cut at different times, as two topics' chunks come; the outputs by segment."""
    u, f = inputs["upper_arm"], inputs["forearm"]
    for (ua, ub), (fa, fb) in zip(cuts(len(u.t_s), rng, count), cuts(len(f.t_s), rng, count)):
        arm.push(samples(u.t_s[ua:ub], u.gyro[ua:ub], u.acc[ua:ub], None if u.mag is None else u.mag[ua:ub],
                         gyro_saturated=u.gyro_saturated[ua:ub]),
                 samples(f.t_s[fa:fb], f.gyro[fa:fb], f.acc[fa:fb], None if f.mag is None else f.mag[fa:fb],
                         gyro_saturated=f.gyro_saturated[fa:fb]))
    outs = {"upper_arm": [], "forearm": []}
    order = []
    for seg, out in arm.finish():
        outs[seg].append(out)
        order.append(seg)
    assert order == sorted(order, key=lambda s: s != "upper_arm")  # the upper arm's blocks first, in order
    return {seg: StreamOutput.join(o) for seg, o in outs.items()}


@pytest.mark.parametrize("trim, duration_s, store, block_samples, count",
                         [(False, 30.0, "disk", 1000, 7), (False, 30.0, "disk", 37, 40), (False, 8.0, "memory", 3, 60),
                          (True, 30.0, "disk", 64, 9)])
def test_the_compensated_arm_in_blocks_gives_the_whole_recording_smoother(tmp_path, trim, duration_s, store,
                                                                          block_samples, count):
    """Upper arm smoothed, then the forearm compensated with the smoothed upper arm's attitude and
    rates at its own times (derivative, elbow's term), as fuse_arm(smoother=True) did; ``trim``:
    the forearm recorded from 1 s before the upper arm to 2 s after it."""
    inputs = _arm_inputs(duration_s=duration_s)
    if trim:
        u = inputs["upper_arm"]
        inputs["upper_arm"] = SegmentInput(*(getattr(u, k)[200:-400] for k in ("t_s", "gyro", "acc", "mag")),
                                           gyro_saturated=u.gyro_saturated[200:-400])
    geometry = ArmGeometry()
    s = FusionSettings(gyro_sampling="instant")
    want = dict(zip(("upper_arm", "forearm"), reference.smooth_arm(inputs["upper_arm"], inputs["forearm"], geometry, s)))
    whole = dict(zip(("upper_arm", "forearm"), fuse_arm(inputs["upper_arm"], inputs["forearm"], geometry, s,
                                                        smoother=True)))
    with DiskStore(tmp_path) if store == "disk" else MemoryStore() as held:
        arm = SmoothedArmStream(geometry, s, upper_mag=True, forearm_mag=True, store=held, block_samples=block_samples)
        got = _arm_in_blocks(arm, inputs, np.random.default_rng(3), count)
        if store == "disk":
            assert os.listdir(held.path) == []  # each stream's file removed once read back
            most = SmoothedArmStream.bytes_per_sample(True, True) * max(len(x.t_s) for x in inputs.values())
            # what it says it keeps (less what waits for a whole block when the upper arm ends)
            assert 0.85 * most <= held.peak <= most, (held.peak, most)
    for seg, (res, eps, comp) in want.items():
        for out in (whole[seg], got[seg]):
            assert_same(out.result, res, seg)
            # the two paths' rounding: the forearm's smoothed attitude differs by up to 2.4e-10 (1.3e-12
            # before its first attitude was the gyro-aligned mean of 2 s), and its compensated
            # specific force, which turns the elbow's acceleration with that attitude, by 3.6e-9
            # m/s^2 (1.1e-11 before)
            np.testing.assert_allclose(out.compensated, comp, rtol=0, atol=1e-8)
            np.testing.assert_allclose(out.epsilon_raw, eps, rtol=0, atol=1e-8)
        np.testing.assert_array_equal(got[seg].rows["acc"], inputs[seg].acc)
    assert os.listdir(tmp_path) == []  # the spill folder gone


def test_an_arm_without_a_common_heading_smooths_the_forearm_as_the_baseline():
    inputs = _arm_inputs(seed=4, forearm_mag=False)
    geometry = ArmGeometry()
    s = FusionSettings()
    up_r = reference.smooth_segment(inputs["upper_arm"], s, r=sensor_lever_arms(geometry)[0])[0]
    fo_r = reference.smooth_segment(inputs["forearm"], s.uncompensated())[0]
    arm = SmoothedArmStream(geometry, s, upper_mag=True, forearm_mag=False, store=MemoryStore(), block_samples=500)
    got = _arm_in_blocks(arm, inputs, np.random.default_rng(5), 11)
    assert_same(got["upper_arm"].result, up_r, "upper")
    assert_same(got["forearm"].result, fo_r, "forearm")


def test_a_segment_with_its_lever_arm_and_the_elbow_term():
    x = _arm_inputs(seed=6)["forearm"]
    rng = np.random.default_rng(6)
    elbow = rng.normal(0, 0.5, (len(x.t_s), 3))
    r = np.array([0.01, 0.2, 0.03])
    s = FusionSettings()
    want, eps, comp = reference.smooth_segment(x, s, r=r, elbow_world=elbow)
    seg = SmoothedSegmentStream(s, store=MemoryStore(), r=r, has_mag=True, has_elbow=True, block_samples=97)
    for a, b in cuts(len(x.t_s), rng, 23):
        seg.push(samples(x.t_s[a:b], x.gyro[a:b], x.acc[a:b], x.mag[a:b], gyro_saturated=x.gyro_saturated[a:b],
                         elbow=elbow[a:b]))
    got = StreamOutput.join(list(seg.finish()))
    assert_same(got.result, want)
    np.testing.assert_allclose(got.compensated, comp, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.epsilon_raw, eps, rtol=0, atol=1e-9)


def test_what_a_user_can_get_wrong_is_named():
    s = FusionSettings()
    t = np.arange(100) * 0.01
    gyro, acc = np.zeros((100, 3)), np.tile([0, 0, 9.81], (100, 1))
    sm = BlockSmoother(s, has_mag=False, store=MemoryStore())
    sm.push(t[:50], gyro[:50], acc[:50])
    with pytest.raises(ArmtrackError, match="increase strictly"):
        sm.push(t[:50], gyro[:50], acc[:50])
    with pytest.raises(ArmtrackError, match="field samples with every block"):
        sm.push(t[50:], gyro[50:], acc[50:], np.ones((50, 3)))
    with pytest.raises(ArmtrackError, match="kept columns"):
        sm.push(t[50:], gyro[50:], acc[50:], raw=acc[50:])
    with pytest.raises(ArmtrackError, match="no input column gyroscope"):
        sm.finish(rows=("t", "gyroscope"))
    sm = BlockSmoother(s, has_mag=False, store=MemoryStore())
    sm.push(t, gyro, acc)
    assert sum(len(r) for _, r in sm.finish()) == 100
    with pytest.raises(ArmtrackError, match="has finished"):
        sm.push(t[50:], gyro[50:], acc[50:])
    with pytest.raises(ArmtrackError, match="given once"):
        sm.finish()
    with pytest.raises(ValueError, match="its own key"):
        shared = MemoryStore()
        for _ in range(2):
            one = BlockSmoother(s, has_mag=False, store=shared, key="imu")
            one.push(t, gyro, acc)
            one.finish()
    one = BlockSmoother(s, has_mag=False, store=MemoryStore())
    one.push(t[:1], gyro[:1], acc[:1])
    with pytest.raises(ArmtrackError, match="at least 2 samples"):
        one.finish()


def test_memory_stays_a_block_whatever_the_length(tmp_path):
    """The smoother's own allocations, beyond its input, do not grow with the recording: with its
    blocks on disk a recording four times as long smooths in the same peak of traced memory,
    within 25 %, a few blocks' worth; with its blocks in memory the peak grows with it."""
    import tracemalloc

    sim = simulate(SimulationSettings(motion="session", duration_s=60, seed=7, rate_hz=200.0))
    r = sim.recordings["upper_arm"]
    t0, mag0 = r.t_ns / 1e9, interpolate_rows(r.t_ns, r.mag_t_ns, r.mag)
    span = t0[-1] - t0[0] + (t0[1] - t0[0])
    s = FusionSettings()
    block = 2048

    def peak(repeats: int, store) -> int:
        with store:
            sm = BlockSmoother(s, has_mag=True, store=store, block_samples=block)
            tracemalloc.start()
            for k in range(repeats):  # the minute again and again, time running on
                for a in range(0, len(t0), 3000):
                    sm.push(t0[a:a + 3000] + span * k, r.gyro[a:a + 3000], r.accel[a:a + 3000], mag0[a:a + 3000])
            n = sum(len(res) for _, res in sm.finish())
            _, high = tracemalloc.get_traced_memory()
            tracemalloc.stop()
        assert n == repeats * len(t0)
        return high

    peak(1, DiskStore(tmp_path))  # what a first run loads once
    short, long = peak(1, DiskStore(tmp_path)), peak(4, DiskStore(tmp_path))
    assert long < 1.25 * short, (short, long)
    assert long < 10 * block * bytes_per_sample(True), long
    assert peak(4, MemoryStore()) > 2 * peak(1, MemoryStore())


def test_medians_in_passes_are_numpys(monkeypatch):
    """Exact, to the bit, also where the values tie, cluster within a few ulps, or one lies far
    out; with few values collected at a time, so that every pass is used."""
    from armtrack.fusion import selection

    rng = np.random.default_rng(8)
    for trial in range(120):
        n = int(rng.integers(1, 2500))
        v = [rng.normal(0, 1, n), np.round(rng.normal(0, 3, n)), 0.005 + rng.integers(-2, 3, n) * 1e-15,
             np.full(n, 7.25), np.r_[rng.normal(5e-5, 1e-6, n), 1.0], -np.abs(rng.normal(0, 1, n))][trial % 6]
        blocks = np.array_split(v, int(rng.integers(1, 9)))
        monkeypatch.setattr(selection, "COLLECT", int(rng.integers(1, 40)))
        assert selection.median_of_blocks(lambda: iter(blocks)) == np.median(v), trial
    assert np.isnan(selection.median_of_blocks(lambda: iter([np.zeros(0)])))


def test_disturbed_intervals_in_blocks_are_the_whole_recordings():
    """Runs of every length beyond the band, seeded or not, margins and islands of several
    sizes, samples seconds apart, NaN fields; cut into blocks of every size, empty ones too."""
    from armtrack.fusion import magnetic

    rng = np.random.default_rng(9)
    judged = 0
    for trial in range(300):
        n = int(rng.integers(1, 500))
        t = np.cumsum(rng.uniform(0.005, 0.05 if trial % 3 else 0.6, n))
        ratio = rng.uniform(0, 0.6, n)
        for _ in range(int(rng.integers(0, 8))):
            a = int(rng.integers(0, n))
            run = ratio[a:a + int(rng.integers(1, 40))]  # a view: a run of samples near and beyond the gates
            run[:] = rng.uniform(0.4, 1.5, len(run))
        if trial % 7 == 0:
            ratio[rng.integers(0, n, 3)] = np.nan
        norm_dev, dip_dev = ratio * 0.15, rng.uniform(0, 0.05, n)
        gates = (0.15, 0.17, 0.5, float(rng.choice([0.0, 0.1, 0.5])), float(rng.choice([0.0, 0.3, 2.0])))
        want = reference.disturbed(t, norm_dev, dip_dev, *gates)
        finder = magnetic.DisturbedIntervals(*gates)
        edges = np.r_[0, np.sort(rng.integers(0, n + 1, int(rng.integers(0, min(n, 30) + 1)))), n]
        for a, b in zip(edges[:-1], edges[1:]):
            finder.push(t[a:b], norm_dev[a:b], dip_dev[a:b])
        assert np.array_equal(magnetic.in_intervals(t, finder.finish()), want), trial
        assert np.array_equal(magnetic.disturbed(t, norm_dev, dip_dev, *gates), want), trial
        judged += want.any() and not want.all()
    assert judged > 150  # most cases hold disturbed and undisturbed samples
