"""The forward filter fed in blocks gives what it gives fed at once, to the bit."""

from __future__ import annotations

import numpy as np
import pytest

from armtrack.fusion import FusionSettings, estimate_orientation
from armtrack.fusion.arm import interpolate_rows
from armtrack.fusion.kernel import FLAG_RESET
from armtrack.fusion.stream import ForwardFilter, concatenate_results
from armtrack.simulation.simulator import SimulationSettings, simulate

FIELDS = ("q", "bias", "epsilon", "innovation", "nis", "flags", "attitude_var")


@pytest.fixture(scope="module")
def forearm():
    sim = simulate(SimulationSettings(motion="fast", duration_s=40, seed=5, rate_hz=200.0))
    r = sim.recordings["forearm"]
    t = r.t_ns / 1e9
    return t, r.gyro, r.accel, interpolate_rows(r.t_ns, r.mag_t_ns, r.mag)


def _blocks(n, rng, count):
    cuts = np.sort(rng.choice(np.arange(1, n), count, replace=False))
    return list(zip(np.r_[0, cuts], np.r_[cuts, n]))


def _streamed(settings, t, gyro, acc, mag, blocks, **kw):
    f = ForwardFilter(settings, has_mag=mag is not None, acc_world_offset="acc_world_offset" in kw)
    parts = []
    for a, b in blocks:
        extra = {k: v[a:b] for k, v in kw.items()}
        parts.append(f.push(t[a:b], gyro[a:b], acc[a:b], None if mag is None else mag[a:b], **extra))
    parts.append(f.finish())
    return concatenate_results(parts)


@pytest.mark.parametrize("with_mag", [True, False])
@pytest.mark.parametrize("count", [1, 7, 300])
def test_blocks_of_any_size_give_the_one_pass_result(forearm, with_mag, count):
    t, gyro, acc, mag = forearm
    mag = mag if with_mag else None
    s = FusionSettings()
    whole = estimate_orientation(t, gyro, acc, mag, settings=s)
    streamed = _streamed(s, t, gyro, acc, mag, _blocks(len(t), np.random.default_rng(count), count))
    for f in FIELDS:
        assert np.array_equal(getattr(whole, f), getattr(streamed, f), equal_nan=True), f


def test_gaps_start_new_pieces_in_blocks_too(forearm):
    t, gyro, acc, mag = forearm
    t = t.copy()
    t[3000:] += 2.5  # a gap of 2.5 s: a new piece
    t[6001:] += 1.5  # and one a sample after a block might end
    rng = np.random.default_rng(9)
    offset = rng.normal(0, 0.3, (len(t), 3))
    ok = rng.random(len(t)) > 0.1
    s = FusionSettings()
    whole = estimate_orientation(t, gyro, acc, mag, settings=s, acc_world_offset=offset, acc_ok=ok)
    assert whole.flags[3000] & FLAG_RESET and whole.flags[6001] & FLAG_RESET
    for blocks in ([(0, 3000), (3000, 6001), (6001, len(t))], [(0, 2999), (2999, 3001), (3001, 6002), (6002, len(t))],
                   _blocks(len(t), rng, 50)):
        streamed = _streamed(s, t, gyro, acc, mag, blocks, acc_world_offset=offset, acc_ok=ok)
        for f in FIELDS:
            assert np.array_equal(getattr(whole, f), getattr(streamed, f), equal_nan=True), (blocks[:3], f)


def test_it_waits_for_a_pieces_start_and_says_how_much(forearm):
    t, gyro, acc, mag = forearm
    f = ForwardFilter(FusionSettings(), has_mag=True)
    got = f.push(t[:100], gyro[:100], acc[:100], mag[:100])
    assert len(got.q) == 0 and f.waiting == 100  # 0.5 s: not yet the 2 s a start needs
    got = f.push(t[100:1000], gyro[100:1000], acc[100:1000], mag[100:1000])
    assert len(got.q) == 1000 - 4 and f.waiting == 4  # the delay estimate looks 4 samples ahead
    assert len(f.finish().q) == 4


def test_the_compensated_arm_in_blocks_gives_the_one_pass_result():
    from armtrack.arm import ArmGeometry
    from armtrack.fusion.arm import SegmentInput, fuse_arm
    from armtrack.fusion.arm_stream import ArmStream, StreamOutput, samples

    sim = simulate(SimulationSettings(motion="fast", duration_s=30, seed=2, rate_hz=200.0))
    geometry = ArmGeometry()
    inputs = {}
    for seg in ("upper_arm", "forearm"):
        r = sim.recordings[seg]
        t = r.t_ns / 1e9
        inputs[seg] = SegmentInput(t, r.gyro, r.accel, interpolate_rows(r.t_ns, r.mag_t_ns, r.mag))
    s = FusionSettings()
    up, fore = fuse_arm(inputs["upper_arm"], inputs["forearm"], geometry, s)
    rng = np.random.default_rng(3)
    for count in (3, 40):
        stream = ArmStream(geometry, s, upper_mag=True, forearm_mag=True)
        # the two segments cut at different times, as the chunks of two topics are
        cuts = {seg: _blocks(len(inputs[seg].t_s), rng, count) for seg in inputs}
        outs = {"upper_arm": [], "forearm": []}
        for (ua, ub), (fa, fb) in zip(cuts["upper_arm"], cuts["forearm"]):
            u, f = (inputs[k] for k in ("upper_arm", "forearm"))
            ou, of = stream.push(samples(u.t_s[ua:ub], u.gyro[ua:ub], u.acc[ua:ub], u.mag[ua:ub]),
                                 samples(f.t_s[fa:fb], f.gyro[fa:fb], f.acc[fa:fb], f.mag[fa:fb]))
            outs["upper_arm"].append(ou)
            outs["forearm"].append(of)
        ou, of = stream.finish()
        outs["upper_arm"].append(ou)
        outs["forearm"].append(of)
        for seg, whole in (("upper_arm", up), ("forearm", fore)):
            got = StreamOutput.join(outs[seg])
            assert len(got) == len(inputs[seg].t_s)
            for f in FIELDS:
                assert np.array_equal(getattr(whole.result, f), getattr(got.result, f), equal_nan=True), (seg, f)
            assert np.array_equal(whole.compensated, got.compensated), seg
            assert np.array_equal(whole.epsilon_raw, got.epsilon_raw), seg
