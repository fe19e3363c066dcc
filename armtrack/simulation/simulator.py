"""Exact two-IMU arm recordings with ground truth: the numbers behind ``armtrack simulate``.

The joint-angle motion (:mod:`.motion`) drives the arm (:mod:`armtrack.arm`); from the exact segment
rates the true sensor signals follow without any differencing:

- gyroscope: the sensor's body angular velocity;
- accelerometer: specific force f_S = R_S^T (a_W - g_W), with a_W the lever-arm terms of
  DESIGN.md: upper arm R1 (w1' x r1 + w1 x (w1 x r1)); forearm the elbow's acceleration
  R1 (w1' x r_e + w1 x (w1 x r_e)) plus R2 (w2' x r2 + w2 x (w2 x r2));
- magnetometer: m_S = R_S^T m_W.

A sensor's mount (q_seg<-S) is the geometry's, or aligned, or uniformly random, and it may wobble
about that mean mount (:mod:`.wobble`, soft tissue): then R_W<-S = R_W<-seg M(t), the gyro reads
M^T w_seg + w_M, and the specific force is taken at the same point of the segment. A hinge elbow
holds the pronation at 0 (:data:`armtrack.arm.JOINT_KINDS`).

The sensor error model (:mod:`.sensor_model`) then turns them into what a device reports.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from armtrack.arm import (
    JOINT_KINDS, JOINTS, PRONATION_JOINT_INDEX, ArmGeometry, SegmentMotion, compose, lever_acceleration,
    point_position, segment_motion,
)
from armtrack.errors import ArmtrackError
from armtrack.simulation.housing import Shake, shaken
from armtrack.simulation.impacts import draw_impacts
from armtrack.simulation.magnets import AttachedMagnet, Dipole, attached_magnets, room_magnets
from armtrack.simulation.motion import named_motion
from armtrack.simulation.room_field import field_change, gradient_tensor
from armtrack.simulation.vibration import draw_vibration
from armtrack.simulation.wobble import Wobble, draw_wobble
from armtrack.quaternion import (
    matrix_from_quaternion, quaternion_from_matrix, quaternion_from_rotation_vector, quaternion_multiply,
)
from armtrack.units import STANDARD_GRAVITY

SEGMENTS = ("upper_arm", "forearm")
#: where the sensors' mean mounts come from: None (the geometry's), "aligned" (sensor frame =
#: segment frame) or "random" (each uniformly random, drawn from the seed)
MOUNT_CHOICES = ("aligned", "random")


@dataclass(frozen=True)
class Environment:
    """gravity: m/s^2 (g_W = [0, 0, -gravity]); field: |B|, T; dip: inclination, rad
    (northern hemisphere: the field points down). Defaults: Berlin-like, 49.5 uT, 67 deg."""

    gravity: float = STANDARD_GRAVITY
    field: float = 49.5e-6
    dip: float = np.radians(67.0)

    @property
    def g_world(self) -> np.ndarray:
        return np.array([0.0, 0.0, -self.gravity])

    @property
    def m_world(self) -> np.ndarray:
        return self.field * np.array([0.0, np.cos(self.dip), -np.sin(self.dip)])


@dataclass
class SensorTruth:
    """What one IMU experiences, exactly, at its sample times (SI, sensor frame)."""

    t_ns: np.ndarray
    orientation: np.ndarray  # (n, 4) q_W<-S, scalar first
    angular_velocity: np.ndarray  # (n, 3) rad/s
    specific_force: np.ndarray  # (n, 3) m/s^2
    magnetic_field: np.ndarray  # (n, 3) T
    position: np.ndarray  # (n, 3) m, world
    mount: np.ndarray | None = None  # (n, 4) q_seg<-S when the mount wobbles


@dataclass
class ArmTruth:
    t_ns: np.ndarray
    joint_angles: np.ndarray  # (n, 5) rad, order armtrack.arm.JOINTS
    joint_rates: np.ndarray  # (n, 5) rad/s
    elbow: np.ndarray  # (n, 3) m, world
    wrist: np.ndarray  # (n, 3) m, world
    sensors: dict[str, SensorTruth] = field(default_factory=dict)
    upper_rotation: np.ndarray | None = None  # (n, 3, 3) R_W<-U, the segment (not the sensor)
    forearm_rotation: np.ndarray | None = None  # (n, 3, 3) R_W<-F


def sample_times(duration_s: float, rate_hz: float) -> np.ndarray:
    """int64 ns sample times 0, 1/rate, ... below duration (exact integer arithmetic)."""
    if not 0 < rate_hz < np.inf:  # NaN too
        raise ArmtrackError(f"rate must be positive and finite (Hz), got {rate_hz:g}")
    n = int(np.floor(duration_s * rate_hz + 1e-9))
    return np.rint(np.arange(n) * (1e9 / rate_hz)).astype(np.int64)


def arm_truth(motion, t_ns: np.ndarray, geometry: ArmGeometry, env: Environment,
              wobbles: dict[str, Wobble] | None = None, shakes: dict[str, list[Shake]] | None = None) -> ArmTruth:
    """The exact state of arm and sensors at the given times; ``wobbles``: segment -> the wobble
    of its sensor's mount (none: the mounts are rigid); ``shakes``: segment -> its module's impacts
    and vibration (:mod:`.housing`), real motion of the sensor on its mount. A hinge
    (``geometry.joint``) holds the motion's pronation at 0."""
    t = t_ns / 1e9
    if geometry.joint == "hinge":
        motion = motion.holding(PRONATION_JOINT_INDEX)
    q, qd, qdd = motion.evaluate(t)
    upper, fore = segment_motion(q, qd, qdd, geometry.heading)
    r_e = np.array([0.0, geometry.upper_arm_length, 0.0])
    elbow = point_position(upper, r_e)
    wrist = elbow + point_position(fore, np.array([0.0, geometry.forearm_length, 0.0]))
    a_elbow = lever_acceleration(upper, r_e)
    truth = ArmTruth(t_ns, q, qd, elbow, wrist, upper_rotation=upper.rotation, forearm_rotation=fore.rotation)
    r1, r2 = np.asarray(geometry.upper_sensor), np.asarray(geometry.forearm_sensor)
    parts = {
        "upper_arm": (upper, geometry.upper_mount, point_position(upper, r1), lever_acceleration(upper, r1)),
        "forearm": (fore, geometry.forearm_mount, elbow + point_position(fore, r2),
                    a_elbow + lever_acceleration(fore, r2)),
    }
    for name, (seg, mount, pos, acc) in parts.items():
        m = matrix_from_quaternion(np.asarray(mount, float))  # R_seg<-S
        wobble = (wobbles or {}).get(name)
        shake = (shakes or {}).get(name)
        mount_truth, relative = None, 0.0
        if wobble is None and not shake:
            r_ws = seg.rotation @ m
            w_s = seg.angular_velocity @ m  # M^T w, row-wise
        else:
            n = len(t)
            # M(t) with its own body rate
            moving = wobble.motion(t, m) if wobble is not None else SegmentMotion(
                np.broadcast_to(m, (n, 3, 3)).copy(), np.zeros((n, 3)), np.zeros((n, 3)))
            sensor = compose(seg, moving)
            if shake:
                sensor, p, relative = shaken(sensor, t, shake)
                pos = pos + np.einsum("nij,nj->ni", sensor.rotation, p)
            r_ws, w_s = sensor.rotation, sensor.angular_velocity
            if wobble is not None:  # q_seg<-S, the shakes' turns included
                mount_truth = quaternion_from_matrix(np.transpose(seg.rotation, (0, 2, 1)) @ r_ws if shake
                                                     else moving.rotation)
        r_sw = np.transpose(r_ws, (0, 2, 1))
        truth.sensors[name] = SensorTruth(
            t_ns=t_ns,
            orientation=quaternion_from_matrix(r_ws),
            angular_velocity=w_s,
            specific_force=np.einsum("nij,nj->ni", r_sw, acc - env.g_world) + relative,
            magnetic_field=np.einsum("nij,j->ni", r_sw, env.m_world),
            position=pos,
            mount=mount_truth,
        )
    return truth


def epsilon(specific_force: np.ndarray, gravity: float = STANDARD_GRAVITY) -> np.ndarray:
    """eq. 16: |a| - g, m/s^2."""
    return np.linalg.norm(specific_force, axis=-1) - gravity


def motion_for(name: str, duration_s: float, seed: int):
    return named_motion(name, duration_s, np.random.default_rng(seed))


# --- whole recordings ---------------------------------------------------------------------


@dataclass(frozen=True)
class SimulationSettings:
    """What to simulate.

    motion: a name of :data:`armtrack.simulation.motion.MOTIONS`, or several joined with ``+``.
    duration_s: seconds per named motion part (calibration has its own length).
    rate_hz: IMU (gyro + accelerometer) sample rate, Hz; None: the profile's.
    mag_rate_hz: magnetometer sample rate, Hz, not above the IMU's; None: the profile's, or the
        IMU's when that is lower.
    profile: device profile name (:data:`armtrack.device.profiles.PROFILES`).
    seed: seeds the motion and every sensor error and noise draw.
    sensor_errors: False gives ideal sensors (true signals, only quantized and clipped).
    dropout_rate_per_s, dropout_mean_s: lost-sample bursts per second and their mean length, s.
    jitter_s: standard deviation of the header stamps around the true sample times, s.
    disturbance_rate_per_s, disturbance_field, disturbance_s: magnetic disturbances (a steel
        object passing by): events per second, their peak field, T, and their mean length, s.
        Each adds a smooth raised-cosine bump of world field in a random direction, seen by
        both magnetometers; the disturbance field is written as truth.
    local_disturbance_rate_per_s: disturbances seen by one magnetometer only (a magnet or steel
        near one module), events per second; each event picks a sensor, its bump as above.
    impact_rate_per_s: taps on the modules, per second (:mod:`.impacts`), each on one module.
    vibration_rate_per_s: stretches of vibration, per second (:mod:`.vibration`), each of one module.
    magnet_rate_per_s: magnets fixed in the room, per second of recording, each placed near
        where a sensor passes (:mod:`.magnets`); both sensors see all of them.
    attached_magnet_rate_per_s: stretches with a magnet stuck to one module, per second.
    field_gradient: a room whose field changes with position (:mod:`.room_field`): a random
        symmetric, traceless gradient of this strength, T/m (its largest change per metre), the
        environment's field where the sensors start (halfway between their first positions).
        Part of the room's field, not a disturbance: it is in the true field, not in
        ``magnetic_disturbance``.
    joint: the elbow's kind (:data:`armtrack.arm.JOINT_KINDS`); None: the geometry's.
    mounts: the sensors' mean mounts: None (the geometry's), "aligned" or "random"
        (:data:`MOUNT_CHOICES`); ``mount`` then sets some of them: segment -> q_seg<-S (w, x, y, z).
    wobble_rad: soft tissue: each sensor's mount wobbles about its mean mount by up to this
        angle, rad (:mod:`armtrack.simulation.wobble`); 0: rigid mounts.
    six_axis: no magnetometers (gyroscope and accelerometer only).
    geometry_known: the true geometry travels as arm.json, which the later stages read; False:
        as truth_arm.json, a recording whose geometry nobody measured.
    """

    motion: str = "session"
    duration_s: float = 60.0
    rate_hz: float | None = None
    mag_rate_hz: float | None = None
    profile: str = "paper"
    seed: int = 0
    sensor_errors: bool = True
    dropout_rate_per_s: float = 0.0
    dropout_mean_s: float = 0.05
    jitter_s: float = 0.0
    disturbance_rate_per_s: float = 0.0
    disturbance_field: float = 20e-6
    disturbance_s: float = 3.0
    local_disturbance_rate_per_s: float = 0.0
    impact_rate_per_s: float = 0.0
    vibration_rate_per_s: float = 0.0
    magnet_rate_per_s: float = 0.0
    attached_magnet_rate_per_s: float = 0.0
    field_gradient: float = 0.0
    joint: str | None = None
    mounts: str | None = None
    mount: dict[str, tuple[float, float, float, float]] = field(default_factory=dict)
    wobble_rad: float = 0.0
    six_axis: bool = False
    geometry_known: bool = True
    geometry: ArmGeometry = field(default_factory=ArmGeometry)
    environment: Environment = field(default_factory=Environment)


@dataclass
class ImuRecording:
    """What one sensor module reports: IMU and magnetometer streams, SI, sensor frame (the
    magnetometer's None for a six-axis module)."""

    t_ns: np.ndarray  # header stamps of the IMU samples
    gyro: np.ndarray  # (n, 3) rad/s
    accel: np.ndarray  # (n, 3) m/s^2
    saturated: np.ndarray  # (n,) bool: gyro or accelerometer clipped
    mag_t_ns: np.ndarray | None
    mag: np.ndarray | None  # (m, 3) T
    mag_saturated: np.ndarray | None  # (m,) bool
    gyro_drift: np.ndarray | None = None  # (n, 3) rad/s, the gyro bias's drift from its turn-on value
    accel_drift: np.ndarray | None = None  # (n, 3) m/s^2, the same for the accelerometer


@dataclass
class Simulation:
    settings: SimulationSettings
    truth: ArmTruth  # at the IMU sample times
    recordings: dict[str, ImuRecording]
    calibration_truth: dict  # the errors' corrections, in calibrate's cal.json form
    mag_t_ns: np.ndarray | None = None  # true magnetometer sample times
    disturbance: np.ndarray | None = None  # (m, 3) T, world: the disturbance field at mag_t_ns
    geometry: ArmGeometry | None = None  # the true geometry: joint kind and mean mounts as simulated
    wobbles: dict[str, Wobble] = field(default_factory=dict)  # segment -> its mount's wobble
    #: segment -> (m, 3) T, world: all that disturbed that sensor's field (both kinds), at mag_t_ns;
    #: None without local disturbances
    sensor_disturbance: dict[str, np.ndarray] | None = None
    #: segment -> its module's impacts and vibration; the room's magnets; segment -> the magnets stuck to it
    shakes: dict[str, list[Shake]] = field(default_factory=dict)
    magnets: list[Dipole] = field(default_factory=list)
    attached: dict[str, list[AttachedMagnet]] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return float(self.truth.t_ns[-1] - self.truth.t_ns[0]) / 1e9 if len(self.truth.t_ns) else 0.0


def mount_from_xyz_angles(angles_rad) -> tuple[float, float, float, float]:
    """q_seg<-S of intrinsic x-y-z angles (3,), rad: R = Rx(a) Ry(b) Rz(c), each turn about an
    axis of the frame the turns before it left (the arm's own chain convention)."""
    q = np.array([1.0, 0.0, 0.0, 0.0])
    for axis, angle in zip(np.eye(3), np.asarray(angles_rad, float)):
        q = quaternion_multiply(q, quaternion_from_rotation_vector(axis * angle))
    return tuple(float(x) for x in q)


def _random_rotation(rng: np.random.Generator) -> tuple[float, float, float, float]:
    """A rotation uniform on SO(3): a normalized 4-D Gaussian (w >= 0)."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return tuple(float(x) for x in (q if q[0] >= 0 else -q))


def true_geometry(settings: SimulationSettings, rng: np.random.Generator) -> ArmGeometry:
    """The geometry as simulated: the settings' joint kind and mean mounts applied to theirs."""
    g = settings.geometry
    if settings.joint is not None and settings.joint not in JOINT_KINDS:
        raise ArmtrackError(f"unknown joint {settings.joint!r}; joints: {', '.join(JOINT_KINDS)}")
    if settings.mounts is not None and settings.mounts not in MOUNT_CHOICES:
        raise ArmtrackError(f"unknown mounts {settings.mounts!r}; choose {' or '.join(MOUNT_CHOICES)}")
    mounts = {"upper_arm": g.upper_mount, "forearm": g.forearm_mount}
    drawn = {seg: _random_rotation(rng) for seg in SEGMENTS}  # drawn always: each seed's own pair
    if settings.mounts == "aligned":
        mounts = dict.fromkeys(SEGMENTS, (1.0, 0.0, 0.0, 0.0))
    elif settings.mounts == "random":
        mounts = drawn
    for seg, q in settings.mount.items():
        if seg not in SEGMENTS:
            raise ArmtrackError(f"mount of {seg!r}: no such segment (the segments are {', '.join(SEGMENTS)})")
        mounts[seg] = tuple(float(x) for x in q)
    return replace(g, joint=settings.joint or g.joint, upper_mount=mounts["upper_arm"],
                   forearm_mount=mounts["forearm"])


def _rates(settings: SimulationSettings, device) -> tuple[float, float]:
    rate = device.gyro.rate_hz if settings.rate_hz is None else settings.rate_hz
    if settings.mag_rate_hz is None:
        return rate, min(device.mag.rate_hz, rate)
    if settings.mag_rate_hz > rate and not settings.six_axis:
        raise ArmtrackError(f"the magnetometer rate ({settings.mag_rate_hz:g} Hz) is above the IMU rate "
                            f"({rate:g} Hz): give a magnetometer rate of at most {rate:g} Hz")
    return rate, settings.mag_rate_hz


def _check_events(settings: SimulationSettings) -> None:
    """The events' rates and sizes: finite, and not below 0 (a negative rate would mean none, silently)."""
    for what, value, unit in (
            ("dropout rate", settings.dropout_rate_per_s, "events per second"),
            ("disturbance rate", settings.disturbance_rate_per_s, "events per second"),
            ("local disturbance rate", settings.local_disturbance_rate_per_s, "events per second"),
            ("impact rate", settings.impact_rate_per_s, "events per second"),
            ("vibration rate", settings.vibration_rate_per_s, "events per second"),
            ("magnet rate", settings.magnet_rate_per_s, "events per second"),
            ("attached magnet rate", settings.attached_magnet_rate_per_s, "events per second"),
            ("stamp jitter", settings.jitter_s, "s"),
            ("disturbance field", settings.disturbance_field, "T"),
            ("field gradient", settings.field_gradient, "T/m")):
        if not 0 <= value < np.inf:  # NaN too
            raise ArmtrackError(f"the {what} must be >= 0 and finite ({unit}), got {value:g}")
    for what, value in (("dropouts' mean length", settings.dropout_mean_s),
                        ("disturbances' mean length", settings.disturbance_s)):
        if not 0 < value < np.inf:
            raise ArmtrackError(f"the {what} must be positive and finite (s), got {value:g}")


def simulate(settings: SimulationSettings) -> Simulation:
    """Simulate the arm and both sensor modules; reproducible for a given seed."""
    from armtrack.device import profiles as devices
    from armtrack.simulation import sensor_model as sm

    device = devices.profile(settings.profile)
    rate, mag_rate = _rates(settings, device)
    _check_events(settings)
    # the streams of the settings before mounts, wobble, local disturbances, impacts, vibration,
    # magnets and the room's gradient come first, so that adding these leaves every other draw of
    # a seed as it was (a seed sequence's children are the same however many are spawned)
    seeds = np.random.SeedSequence(settings.seed).spawn(1 + 2 * len(SEGMENTS) + 8)
    (mount_seed, wobble_seed, local_seed, impact_seed, vibration_seed, magnet_seed, attached_seed,
     gradient_seed) = seeds[1 + 2 * len(SEGMENTS):]
    geometry = true_geometry(settings, np.random.default_rng(mount_seed))
    motion = named_motion(settings.motion, settings.duration_s, np.random.default_rng(seeds[0]))
    t_imu = sample_times(motion.duration, rate)
    t_mag = sample_times(motion.duration, mag_rate)
    if len(t_imu) < 2:
        raise ArmtrackError("the recording would hold fewer than 2 samples: raise --duration or --rate")
    wobbles = {}
    if settings.wobble_rad != 0:
        wobbles = {seg: draw_wobble(settings.wobble_rad, motion.duration, np.random.default_rng(s))
                   for seg, s in zip(SEGMENTS, wobble_seed.spawn(len(SEGMENTS)))}
    shakes = {}
    if settings.vibration_rate_per_s > 0 or settings.impact_rate_per_s > 0:
        vib = draw_vibration(settings.vibration_rate_per_s, motion.duration, SEGMENTS, np.random.default_rng(vibration_seed))
        imp = draw_impacts(settings.impact_rate_per_s, motion.duration, SEGMENTS, np.random.default_rng(impact_seed))
        shakes = {seg: vib[seg] + imp[seg] for seg in SEGMENTS}
    truth = arm_truth(motion, t_imu, geometry, settings.environment, wobbles, shakes)
    truth_mag = arm_truth(motion, t_mag, geometry, settings.environment, wobbles, shakes)
    disturbance = None
    seen = dict.fromkeys(SEGMENTS, 0.0)  # what disturbs each sensor's field, world
    if settings.disturbance_rate_per_s > 0:
        disturbance = disturbance_field(t_mag / 1e9, settings, np.random.default_rng(seeds[0].spawn(1)[0]))
        seen = dict.fromkeys(SEGMENTS, disturbance)
    sensor_disturbance, magnets, stuck = None, [], {}
    local = {seg: np.zeros((len(t_mag), 3)) for seg in SEGMENTS}
    if settings.local_disturbance_rate_per_s > 0:
        local = local_disturbance_fields(t_mag / 1e9, settings, np.random.default_rng(local_seed))
    if settings.magnet_rate_per_s > 0:
        paths = {seg: truth_mag.sensors[seg].position for seg in SEGMENTS}
        magnets = room_magnets(settings.magnet_rate_per_s, motion.duration, t_mag / 1e9, paths,
                               np.random.default_rng(magnet_seed))
        for seg in SEGMENTS:
            local[seg] = local[seg] + sum(d.field(paths[seg]) for d in magnets)
    if settings.attached_magnet_rate_per_s > 0:
        stuck = attached_magnets(settings.attached_magnet_rate_per_s, motion.duration, SEGMENTS,
                                 np.random.default_rng(attached_seed))
        for seg in SEGMENTS:
            if stuck[seg]:
                r_ws = matrix_from_quaternion(truth_mag.sensors[seg].orientation)
                on_sensor = sum(a.sensor_field(t_mag / 1e9) for a in stuck[seg])
                local[seg] = local[seg] + np.einsum("nij,nj->ni", r_ws, on_sensor)
    if (settings.local_disturbance_rate_per_s > 0 or settings.magnet_rate_per_s > 0
            or settings.attached_magnet_rate_per_s > 0):
        sensor_disturbance = seen = {seg: seen[seg] + local[seg] for seg in SEGMENTS}
    added = seen  # what each magnetometer reads beyond the Earth's field, world: the disturbances, ...
    if settings.field_gradient > 0:  # ... and the room's own field (not a disturbance: not in seen)
        grad = gradient_tensor(settings.field_gradient, np.random.default_rng(gradient_seed))
        origin = np.mean([truth_mag.sensors[seg].position[0] for seg in SEGMENTS], axis=0)
        added = {seg: seen[seg] + field_change(grad, truth_mag.sensors[seg].position, origin) for seg in SEGMENTS}
    if disturbance is not None or sensor_disturbance is not None or settings.field_gradient > 0:
        for seg, s_ in truth_mag.sensors.items():
            r_sw = np.transpose(matrix_from_quaternion(s_.orientation), (0, 2, 1))
            s_.magnetic_field = s_.magnetic_field + np.einsum("nij,nj->ni", r_sw, added[seg])
    recordings: dict[str, ImuRecording] = {}
    cal: dict = {"version": 1, "source": "simulation (true sensor errors)", "segments": {}}
    for k, segment in enumerate(SEGMENTS):
        err_rng = np.random.default_rng(seeds[1 + 2 * k])
        rng = np.random.default_rng(seeds[2 + 2 * k])
        specs = {"gyroscope": device.gyro, "accelerometer": device.accel, "magnetometer": device.mag}
        if settings.sensor_errors:
            errors = {name: sm.draw_errors(spec, err_rng) for name, spec in specs.items()}
        else:
            errors = {name: sm.no_errors(magnetometer=name == "magnetometer") for name in specs}
            specs = {name: _ideal(spec) for name, spec in specs.items()}
        # a six-axis module is measured like the others and its magnetometer dropped, so that
        # its gyro and accelerometer read as those of the nine-axis module of the same seed
        s, sm_ = truth.sensors[segment], truth_mag.sensors[segment]
        gyro = sm.measure(s.angular_velocity, t_imu / 1e9, specs["gyroscope"], errors["gyroscope"], rng)
        acc = sm.measure(s.specific_force, t_imu / 1e9, specs["accelerometer"], errors["accelerometer"], rng)
        mag = sm.measure(sm_.magnetic_field, t_mag / 1e9, specs["magnetometer"], errors["magnetometer"], rng)
        keep, keep_mag = np.ones(len(t_imu), bool), np.ones(len(t_mag), bool)
        if settings.dropout_rate_per_s > 0:
            keep = ~sm.dropouts(t_imu / 1e9, settings.dropout_rate_per_s, settings.dropout_mean_s, rng)
            keep_mag = ~sm.dropouts(t_mag / 1e9, settings.dropout_rate_per_s, settings.dropout_mean_s, rng)
        stamps, mag_stamps = t_imu, t_mag
        if settings.jitter_s > 0:
            # no stamp before the recording's zero (the first sample would else be stamped < 0)
            stamps = np.maximum(np.rint(sm.jitter(t_imu / 1e9, settings.jitter_s, rng) * 1e9).astype(np.int64), 0)
            mag_stamps = np.maximum(np.rint(sm.jitter(t_mag / 1e9, settings.jitter_s, rng) * 1e9).astype(np.int64), 0)
        recordings[segment] = ImuRecording(
            t_ns=stamps[keep], gyro=gyro.values[keep], accel=acc.values[keep],
            saturated=(gyro.saturated | acc.saturated)[keep],
            mag_t_ns=mag_stamps[keep_mag], mag=mag.values[keep_mag], mag_saturated=mag.saturated[keep_mag],
            gyro_drift=gyro.bias_drift[keep], accel_drift=acc.bias_drift[keep],
        )
        if settings.six_axis:
            recordings[segment].mag_t_ns = recordings[segment].mag = recordings[segment].mag_saturated = None
            del errors["magnetometer"]
        cal["segments"][segment] = {name: sm.calibration_truth(e) for name, e in errors.items()}
    return Simulation(settings, truth, recordings, cal, t_mag, disturbance, geometry, wobbles, sensor_disturbance,
                      shakes, magnets, stuck)


def _bumps(t_s: np.ndarray, rate_per_s: float, settings: SimulationSettings, rng: np.random.Generator):
    """Poisson events over the recording, each a raised-cosine bump of field: yields (n, 3) T
    per event, world, in a random direction (a few events: a loop over events, vectorized over
    samples)."""
    duration = float(t_s[-1] - t_s[0]) if len(t_s) else 0.0
    for _ in range(rng.poisson(rate_per_s * duration)):
        centre = rng.uniform(t_s[0], t_s[-1])
        half = 0.5 * rng.exponential(settings.disturbance_s) + 0.05
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        u = np.clip((t_s - centre) / half, -1.0, 1.0)
        yield settings.disturbance_field * (0.5 * (1 + np.cos(np.pi * u)))[:, None] * direction


def disturbance_field(t_s: np.ndarray, settings: SimulationSettings, rng: np.random.Generator) -> np.ndarray:
    """World-frame disturbance field (n, 3), T, seen by both sensors."""
    out = np.zeros((len(t_s), 3))
    for bump in _bumps(t_s, settings.disturbance_rate_per_s, settings, rng):
        out += bump
    return out


def local_disturbance_fields(t_s: np.ndarray, settings: SimulationSettings,
                             rng: np.random.Generator) -> dict[str, np.ndarray]:
    """segment -> (n, 3) T, world: disturbances each seen by one sensor only (each event picks
    its sensor), so that the two magnetometers disagree."""
    out = {seg: np.zeros((len(t_s), 3)) for seg in SEGMENTS}
    for bump in _bumps(t_s, settings.local_disturbance_rate_per_s, settings, rng):
        out[SEGMENTS[rng.integers(len(SEGMENTS))]] += bump
    return out


def _ideal(spec):
    """The spec of an ideal sensor: same range and resolution, no noise or drift."""
    return replace(spec, noise_density=0.0, bias_random_walk=0.0, bias_sigma=0.0, scale_sigma=0.0,
                   misalignment_sigma=0.0)


__all__ = [
    "JOINTS", "SEGMENTS", "MOUNT_CHOICES", "Environment", "SimulationSettings", "Simulation", "arm_truth",
    "epsilon", "mount_from_xyz_angles", "sample_times", "motion_for", "simulate", "true_geometry",
]
