"""The simulated classes of disturbance (issue 26): impacts, vibration and magnets near the sensor
have exact truth, and armtrack's forward filter and smoother keep a floor on each class.

Floors: bench/bench_sim_classes.py's cases (the forearm of ``simulate --motion joint --profile
modern --rate 285.714``, 60 s, seeds 1-4; gyro raw, accelerometer and magnetometer truly
calibrated), median total RMSE, deg, over the samples after the first 5 s. Measured
(docs/fusion.md, after the start term became a density and the initial attitude's variance
followed its window, FusionSettings.start_tilt_tau_s): forward / smoother undisturbed 0.98 /
0.63, tapping/vibration 1.13 / 0.63, magnet 2.86 / 1.30; VQF 0.99, 1.09, 3.47 and offlineVQF
0.54, 0.56, 2.05 (before it: forward 1.08, 1.30, 3.36, smoother 0.67, 0.73, 1.39; before the
heading's tilt coupling: forward 1.40, 1.74, 4.21; before issue 26's start terms: forward 1.67,
2.07, 4.99, smoother 0.70, 0.78, 1.38). The floors leave about 20 % above those.
"""

from __future__ import annotations

import functools
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from armtrack.quaternion import matrix_from_quaternion
from armtrack.simulation.impacts import IMPACT_PEAK_MS2, IMPACT_RING_HZ, IMPACT_RING_RATE, ImpactPulse
from armtrack.simulation.magnets import ATTACHED_FIELD, ATTACHED_RAMP_S, MAGNET_PEAK_FIELD, Dipole
from armtrack.simulation.simulator import Environment, SimulationSettings, simulate
from armtrack.units import MICROTESLA

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from bench_sim_classes import CLASSES, simulated_case, started_in_motion  # noqa: E402

#: class -> (forward, smoother) median total RMSE floors, deg; and the ratio floors against
#: VQF / offlineVQF of the same cases (measured 0.98 / 1.15, 1.03 / 1.12, 0.82 / 0.64)
FLOORS = {"undisturbed": (1.17, 0.75), "tapping/vibration": (1.35, 0.75), "magnet": (3.45, 1.56)}
RATIO_FLOORS = {"undisturbed": (1.18, 1.38), "tapping/vibration": (1.24, 1.35), "magnet": (1.0, 0.77)}
SEEDS = (1, 2, 3, 4)


def _shaken(rate_hz: float, **kw):
    base = dict(motion="joint", duration_s=6.0, rate_hz=rate_hz, mag_rate_hz=100.0, profile="modern", seed=2,
                sensor_errors=False)
    return simulate(SimulationSettings(**base, **kw)), simulate(SimulationSettings(**base))


@pytest.mark.parametrize("kw", [{"impact_rate_per_s": 3.0}, {"vibration_rate_per_s": 1.0}], ids=["impacts", "vibration"])
def test_shakes_are_real_motion_with_exact_truth(kw):
    """Finite differences of the truth at 20 kHz: the position's second derivative is the specific
    force, the orientation's steps are the rate; the ideal sensors read the truth to half an LSB."""
    sim, _ = _shaken(20000.0, **kw)
    g = Environment().g_world
    assert any(sim.shakes.values())
    for seg, st in sim.truth.sensors.items():
        h = 1 / 20000.0
        r = matrix_from_quaternion(st.orientation)
        a = (st.position[2:] - 2 * st.position[1:-1] + st.position[:-2]) / h**2
        f = np.einsum("nji,nj->ni", r[1:-1], a - g)
        assert np.abs(f - st.specific_force[1:-1]).max() < 0.1  # m/s^2, of spikes up to 150
        step = np.einsum("nji,njk->nik", r[:-1], r[1:])  # R_k^T R_k+1 = Exp(w dt) to O(dt^3)
        rotvec = 0.5 * np.stack([step[:, 2, 1] - step[:, 1, 2], step[:, 0, 2] - step[:, 2, 0],
                                 step[:, 1, 0] - step[:, 0, 1]], 1)
        mid = 0.5 * (st.angular_velocity[1:] + st.angular_velocity[:-1])
        assert np.degrees(np.abs(rotvec / h - mid).max()) < 0.2  # deg/s, of rates up to 400
        rec = sim.recordings[seg]
        assert not rec.saturated.any()
        assert np.abs(rec.accel - st.specific_force).max() <= 0.5 * 32 * 9.81 / 2**16 + 1e-9
        assert np.abs(rec.gyro - st.angular_velocity).max() <= 0.5 * np.radians(4000) / 2**16 + 1e-9


def test_impacts_spike_the_accelerometer_and_turn_the_sensor_only_while_they_last():
    sim, calm = _shaken(1000.0, impact_rate_per_s=2.0)
    t = sim.truth.t_ns / 1e9
    for seg, st in sim.truth.sensors.items():
        inside = np.zeros(len(t), bool)
        for s in sim.shakes[seg]:
            inside |= (t >= s.start) & (t <= s.start + s.shape.duration)
        ref = calm.truth.sensors[seg]
        # outside the taps nothing changed, to the bit; inside, the spike and a fraction of a degree
        assert np.array_equal(st.orientation[~inside], ref.orientation[~inside])
        assert np.array_equal(st.specific_force[~inside], ref.specific_force[~inside])
        dq = np.abs(np.einsum("ni,ni->n", st.orientation, ref.orientation))
        ring = IMPACT_RING_RATE[1] / (2 * np.pi * IMPACT_RING_HZ[0])  # the largest ringing angle, rad
        assert 2 * np.arccos(np.minimum(dq, 1)).max() <= ring * 1.01
        jolt = np.linalg.norm(st.specific_force - ref.specific_force, axis=1).max()
        assert jolt <= IMPACT_PEAK_MS2[1] * 1.2  # the peak, plus the ringing's relative terms


def test_impact_pulse_peaks_as_drawn():
    pulse = ImpactPulse(peak=100.0, lobe=0.004, ring_hz=100.0, ring_rate=np.radians(150.0), ring_s=0.03)
    tau = np.linspace(-0.01, 0.05, 200001)
    q, qd, qdd = pulse.evaluate(tau)
    assert np.abs(qdd[:, 1]).max() == pytest.approx(100.0, rel=1e-6)
    assert np.abs(qd[:, 0]).max() == pytest.approx(np.radians(150.0), rel=0.05)
    # at rest before and after, and back where it started
    end = tau >= pulse.duration
    assert not q[tau < 0].any() and not q[end].any() and not qd[end].any()
    np.testing.assert_allclose(np.trapezoid(qdd[:, 1], tau), 0.0, atol=1e-9)


def test_dipole_field():
    d = Dipole(np.zeros(3), np.array([0.0, 0.0, 2.0]))  # A m^2
    r = 0.05
    b = d.field(np.array([[0, 0, r], [r, 0, 0]]))
    np.testing.assert_allclose(b[0], [0, 0, 2 * 1e-7 * 2.0 / r**3], rtol=1e-12)  # on the axis: mu0 / 4pi 2 m / r^3
    np.testing.assert_allclose(b[1], [0, 0, -1e-7 * 2.0 / r**3], rtol=1e-12, atol=1e-18)  # beside it: -m / r^3


def test_magnets_reach_the_magnetometers_exactly():
    st = dict(motion="joint", duration_s=60.0, rate_hz=100.0, profile="modern", seed=5, sensor_errors=False)
    sim = simulate(SimulationSettings(**st, magnet_rate_per_s=0.05, attached_magnet_rate_per_s=0.03))
    assert sim.magnets and any(sim.attached.values())
    env = Environment()
    t = sim.truth.t_ns / 1e9
    peaks = []
    for seg, rec in sim.recordings.items():
        s_ = sim.truth.sensors[seg]  # the IMU's and the magnetometer's times are the same here
        r = matrix_from_quaternion(s_.orientation)
        field = np.einsum("nji,nj->ni", r, env.m_world + sim.sensor_disturbance[seg])
        ok = ~rec.mag_saturated
        assert np.abs(rec.mag[ok] - field[ok]).max() <= 0.15 * MICROTESLA  # AK09916: 0.15 uT per LSB
        room = sum(m.field(s_.position) for m in sim.magnets)  # the dipoles at the sensor's position
        peaks.append(np.linalg.norm(room, axis=1).max(0))
        stuck = np.einsum("nji,nj->ni", r, sim.sensor_disturbance[seg] - room)  # the rest, sensor frame
        assert np.linalg.norm(stuck, axis=1).max() <= ATTACHED_FIELD[1] * len(sim.attached[seg]) * (1 + 1e-9)
        alone = np.ones(len(t), bool)
        for a in sim.attached[seg]:  # where one magnet alone is on, fully: its field, fixed in the sensor frame
            plateau = (t >= a.start + ATTACHED_RAMP_S) & (t <= a.start + a.duration - ATTACHED_RAMP_S)
            others = [b for b in sim.attached[seg] if b is not a]
            for b in others:
                plateau &= (t < b.start) | (t > b.start + b.duration)
            np.testing.assert_allclose(stuck[plateau], np.broadcast_to(a.field, stuck[plateau].shape), atol=1e-12)
            alone &= (t < a.start) | (t > a.start + a.duration)
        assert not stuck[alone].any()  # and nothing when none is
    lo, hi = MAGNET_PEAK_FIELD
    assert lo * 0.999 <= max(peaks) <= hi * 1.001 * len(sim.magnets)


def test_a_negative_rate_is_refused(tmp_path):
    out = tmp_path / "x.mcap"
    r = subprocess.run(["armtrack", "simulate", "--duration", "6", "--impacts", "-1", "-o", str(out)],
                       capture_output=True, text=True)
    assert r.returncode != 0 and r.stderr.startswith("Error: the impact rate must be >= 0 and finite") and not out.exists()


@functools.cache
def _class_totals(kind: str) -> dict[str, list[float]]:
    from armtrack.fusion import FusionSettings, estimate_orientation
    from bench_broad import score

    out = {"forward": [], "smoother": []}
    for seed in SEEDS:
        tr = simulated_case(kind, seed, 60.0)
        for name in out:
            q = estimate_orientation(tr["t_s"], tr["gyr"], tr["acc"], tr["mag"] * MICROTESLA,
                                     settings=FusionSettings.free_imu(), smoother=name == "smoother").q
            out[name].append(score(q, tr)["total"])
    return out


@pytest.mark.slow
@pytest.mark.parametrize("kind", list(CLASSES))
def test_floor_per_simulated_class(kind):
    totals = _class_totals(kind)
    fwd, smo = (float(np.median(totals[k])) for k in ("forward", "smoother"))
    assert fwd <= FLOORS[kind][0] and smo <= FLOORS[kind][1], (kind, fwd, smo)
    if kind != "magnet":  # near magnets the smoother is far worse than the filter on seed 2 (see the docs)
        worse = [round(s - f, 2) for f, s in zip(totals["forward"], totals["smoother"]) if s > f + 0.05]
        assert not worse, worse


@pytest.mark.slow
@pytest.mark.parametrize("kind", list(CLASSES))
def test_floor_against_vqf_per_simulated_class(kind):
    vqf = pytest.importorskip("vqf")
    from bench_broad import score

    ours = _class_totals(kind)
    theirs = {"forward": [], "smoother": []}
    for seed in SEEDS:
        tr = simulated_case(kind, seed, 60.0)
        theirs["forward"].append(score(vqf.VQF(tr["Ts"]).updateBatch(tr["gyr"], tr["acc"], tr["mag"])["quat9D"], tr)["total"])
        theirs["smoother"].append(score(vqf.offlineVQF(tr["gyr"], tr["acc"], tr["mag"], tr["Ts"])["quat9D"], tr)["total"])
    for k, bound in zip(("forward", "smoother"), RATIO_FLOORS[kind]):
        ratio = np.median(ours[k]) / np.median(theirs[k])
        assert ratio <= bound, (kind, k, ratio)


@pytest.mark.slow
def test_a_magnet_at_the_start_in_a_room_gives_way():
    """The magnet class's seed 8 in a room of 5 uT/m (bench_sim_classes.py --room-gradient 5):
    a magnet on the forearm over the first seconds gave the forward filter a reference the room's
    field never matched again, 17.15 deg against VQF's 4.50; taken as new after 5 s, 7.57
    (docs/fusion.md, "A reference nobody vouched for")."""
    from bench_broad import score

    from armtrack.fusion import FusionSettings, estimate_orientation

    tr = simulated_case("magnet", 8, 60.0, 5 * MICROTESLA)
    q = estimate_orientation(tr["t_s"], tr["gyr"], tr["acc"], tr["mag"] * MICROTESLA, settings=FusionSettings.free_imu()).q
    assert score(q, tr)["total"] < 9.0


#: deg/s per axis added to the modern profile's raw gyro (0.2 deg/s 1-sigma): a consumer gyro's
#: bias at its worst, 3.5 deg/s in norm
LARGE_BIAS_DEG_S = (-2.0, 2.0, -2.0)


def _with_bias(tr: dict, bias_deg_s) -> tuple[dict, np.ndarray]:
    """The case with a constant bias added to its raw gyro, and that bias (rad/s)."""
    extra = np.radians(np.asarray(bias_deg_s, float))
    return dict(tr, gyr=tr["gyr"] + extra), extra


@pytest.mark.parametrize("seed", [1, 2])
def test_a_large_gyro_bias_is_learned_in_motion(seed):
    """The motion starts after 1.5 s of rest, too short for the rest detector: the bias must be
    learned from the tilt and heading in motion. Measured (undisturbed and tapping/vibration,
    seeds 1-8, 16 cases): |b_est - b_true| stays below 0.5 deg/s from 22.4 s on at the latest
    (main before issue 26's start: 21.4 s); here from 25 s on."""
    from armtrack.fusion import FusionSettings, estimate_orientation

    tr = simulated_case("undisturbed", seed, 60.0)
    biased, extra = _with_bias(tr, LARGE_BIAS_DEG_S)
    r = estimate_orientation(biased["t_s"], biased["gyr"], biased["acc"], biased["mag"] * MICROTESLA,
                             settings=FusionSettings.free_imu())
    sim_bias = _true_bias(seed)
    err = np.degrees(np.linalg.norm(r.bias - (sim_bias + extra), axis=1))
    t = tr["t_s"] - tr["t_s"][0]
    assert err[0] > 3.0  # it starts 3.5 deg/s off
    assert err[t >= 25.0].max() < 0.5, err[t >= 25.0].max()


def _true_bias(seed: int) -> np.ndarray:
    """The raw gyro's turn-on bias of bench_sim_classes' undisturbed case (rad/s)."""
    from bench_sim_classes import RATE_HZ, SEGMENT

    sim = simulate(SimulationSettings(motion="joint", duration_s=60.0, rate_hz=RATE_HZ, mag_rate_hz=RATE_HZ,
                                      profile="modern", seed=seed))
    return np.asarray(sim.calibration_truth["segments"][SEGMENT]["gyroscope"]["bias"], float)


def test_a_start_in_motion_keeps_the_lowpass_tilt_out_of_the_bias():
    """Undisturbed seeds 1-4, forward filter: the largest bias error (deg/s, any time), median over
    the seeds, measured 1.47 with the start's tilt noise and turning low-pass
    (start_tilt_sigma_per_eps, acc_lowpass_turns_at_start) and 2.45 without them (seed 3: 1.68
    against 3.37, the axis whose bias is 0.00). Before the heading's residual took its tilt
    coupling (heading_tilt_coupling) they were 1.19 and 1.68: the coupled residual moves the
    bias further in the first seconds, while the orientation's error over these cases went
    1.40 -> 1.08 deg (median)."""
    from dataclasses import replace

    from armtrack.fusion import FusionSettings, estimate_orientation

    peaks = {True: [], False: []}
    for seed in SEEDS:
        tr = simulated_case("undisturbed", seed, 60.0)
        b_true = _true_bias(seed)
        for on in peaks:
            s = FusionSettings.free_imu()
            s = s if on else replace(s, start_tilt_sigma_per_eps=0.0, acc_lowpass_turns_at_start=False)
            r = estimate_orientation(tr["t_s"], tr["gyr"], tr["acc"], tr["mag"] * MICROTESLA, settings=s)
            peaks[on].append(np.degrees(np.abs(r.bias - b_true).max()))
    with_term, without = float(np.median(peaks[True])), float(np.median(peaks[False]))
    assert with_term < 1.65 and with_term < without - 0.5, (peaks, with_term, without)


def test_the_start_in_blocks_gives_the_one_pass_result():
    """The start's tilt noise and turning low-pass follow the covariance, which the stream
    carries: cut anywhere, the forward filter gives the one-pass result to the bit (free_imu,
    where they act)."""
    from armtrack.fusion import FusionSettings, estimate_orientation
    from armtrack.fusion.stream import ForwardFilter, concatenate_results

    tr = simulated_case("undisturbed", 3, 20.0)
    args = (tr["t_s"], tr["gyr"], tr["acc"], tr["mag"] * MICROTESLA)
    s = FusionSettings.free_imu()
    whole = estimate_orientation(*args, settings=s)
    n = len(tr["t_s"])
    cuts = np.r_[0, np.sort(np.random.default_rng(26).choice(np.arange(1, n), 40, replace=False)), n]
    f = ForwardFilter(s, has_mag=True)
    parts = [f.push(*(x[a:b] for x in args)) for a, b in zip(cuts[:-1], cuts[1:])]
    streamed = concatenate_results(parts + [f.finish()])
    for name in ("q", "bias", "innovation", "nis", "flags", "attitude_var"):
        assert np.array_equal(getattr(whole, name), getattr(streamed, name), equal_nan=True), name


#: cut (s) -> floor on the forward filter's median total RMSE over SEEDS, deg, undisturbed.
#: Measured: 1.6 s (the first sample 0.1 s into the first movement) 8.5 (12.0 before the start
#: term was a density and the first attitude's variance its window's; main before issue 26's
#: start: 118.6), 3.0 s 1.19 (1.40; 14.9); VQF 1.2-1.3 on both. With the field not judged while the
#: tilt is unknown (DIP_GATE_SIGMAS): 1.6 s 8.14 (seeds 1 and 3 lose 3.9 and 4.4 deg, 4 gains 4.6);
#: with the first attitude in motion from the gyro-aligned mean of 2 s (first_attitude): 1.6 s 1.90
#: (seeds 1-4: 2.99 / 1.12 / 2.42 / 1.39), 3.0 s 1.18 (its seed 4 4.59 -> 6.76)
IN_MOTION_FLOORS = {1.6: 3.0, 3.0: 1.45}


@pytest.mark.parametrize("cut_s", list(IN_MOTION_FLOORS))
def test_a_recording_that_starts_in_motion(cut_s):
    from armtrack.fusion import FusionSettings, estimate_orientation
    from bench_broad import score

    totals = []
    for seed in SEEDS:
        tr = started_in_motion(simulated_case("undisturbed", seed, 60.0), cut_s)
        q = estimate_orientation(tr["t_s"], tr["gyr"], tr["acc"], tr["mag"] * MICROTESLA,
                                 settings=FusionSettings.free_imu()).q
        totals.append(score(q, tr)["total"])
    assert np.median(totals) <= IN_MOTION_FLOORS[cut_s], totals


def test_a_field_seen_through_a_tilt_not_yet_known_is_not_judged():
    """Started 0.1 s into the motion, the first attitude is tilted by tens of degrees: the field's
    dip seen through it is no disturbance, and the heading it gave is unknown. Judged as it came,
    the field was held out for 5-10 s as disturbed (median of seeds 1-8 4.30 deg, seed 6 16.6)."""
    from armtrack.fusion import FusionSettings, estimate_orientation
    from bench_broad import score

    totals = []
    for seed in range(1, 9):
        tr = started_in_motion(simulated_case("undisturbed", seed, 60.0), 1.6)
        q = estimate_orientation(tr["t_s"], tr["gyr"], tr["acc"], tr["mag"] * MICROTESLA,
                                 settings=FusionSettings.free_imu()).q
        totals.append(score(q, tr)["total"])
    assert np.median(totals) <= 2.5, totals
    assert totals[5] <= 4.0, totals  # seed 6: 1.98
