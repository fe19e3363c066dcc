"""Writing a simulated recording as MCAP: the file side of ``armtrack simulate``.

Sensor topics are what capture would write (``/<segment>/imu``, ``/<segment>/mag``); truth
topics carry what no device reports (``/truth/...``); the true sensor errors travel as the
attachment ``truth_calibration.json`` in the form ``armtrack calibrate`` writes, and the arm
geometry as ``arm.json`` (or, when the geometry is to be unknown to the later stages, as
``truth_arm.json``). The chain's truth (joint kind, mounts, wobble) is also the metadata record
``armtrack.simulate``. The same settings give a byte-identical file.
"""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np

from armtrack.arm import JOINTS
from armtrack.units import MICROTESLA, STANDARD_GRAVITY
from armtrack.errors import ArmtrackError
from armtrack.kinematics.joint_angles import JOINT_NAMES, joint_angles
from armtrack.formats.output import atomic_output
from armtrack.formats.mcap.provenance import PROVENANCE, provenance
from armtrack.formats.mcap.schemas import no_orientation_covariance
from armtrack.formats.mcap.writer import McapWriter
from armtrack.simulation.simulator import Simulation

#: sensor_msgs/Imu has no flag field, so saturated samples are marked in
#: /<segment>/imu/saturated (armtrack_msgs/BoolStamped), written when any sample saturated.
CALIBRATION_ATTACHMENT = "truth_calibration.json"
ARM_ATTACHMENT = "arm.json"
#: the true geometry when the recording is to look as if nobody measured it (no arm.json)
TRUTH_ARM_ATTACHMENT = "truth_arm.json"
#: the chain's truth: joint kind, mean mounts, wobble, and where the geometry is
SIMULATE_RECORD = "armtrack.simulate"


def simulation_topics(sim: Simulation) -> list[tuple[str | None, str, str, dict, dict]]:
    """Every topic of the recording: (the segment whose sensor module it belongs to, or None for
    the arm's, topic, type, columns, write_topic's keywords)."""
    out = []
    truth = sim.truth
    for segment, rec in sim.recordings.items():
        out.append((segment, f"/{segment}/imu", "sensor_msgs/msg/Imu",
                    {"t": rec.t_ns, "angular_velocity": rec.gyro, "linear_acceleration": rec.accel,
                     "orientation_covariance": no_orientation_covariance(len(rec.t_ns))}, {"frame_id": segment}))
        if rec.mag is not None:
            out.append((segment, f"/{segment}/mag", "sensor_msgs/msg/MagneticField",
                        {"t": rec.mag_t_ns, "magnetic_field": rec.mag}, {"frame_id": segment}))
        if rec.saturated.any():
            out.append((segment, f"/{segment}/imu/saturated", "armtrack_msgs/msg/BoolStamped",
                        {"t": rec.t_ns, "data": rec.saturated}, {"frame_id": segment}))
        s = truth.sensors[segment]
        out.append((segment, f"/truth/{segment}/orientation", "geometry_msgs/msg/QuaternionStamped",
                    {"t": truth.t_ns, "quaternion": s.orientation}, {"frame_id": "world"}))
        out.append((segment, f"/truth/{segment}/angular_velocity", "geometry_msgs/msg/Vector3Stamped",
                    {"t": truth.t_ns, "vector": s.angular_velocity}, {"frame_id": segment}))
        if s.mount is not None:
            out.append((segment, f"/truth/{segment}/mount", "geometry_msgs/msg/QuaternionStamped",
                        {"t": truth.t_ns, "quaternion": s.mount}, {"frame_id": segment}))
        if sim.sensor_disturbance is not None:
            out.append((segment, f"/truth/{segment}/magnetic_disturbance", "geometry_msgs/msg/Vector3Stamped",
                        {"t": sim.mag_t_ns, "vector": sim.sensor_disturbance[segment]}, {"frame_id": "world"}))
    out.append((None, "/truth/arm/elbow", "geometry_msgs/msg/PointStamped",
                {"t": truth.t_ns, "point": truth.elbow}, {"frame_id": "world"}))
    out.append((None, "/truth/arm/wrist", "geometry_msgs/msg/PointStamped",
                {"t": truth.t_ns, "point": truth.wrist}, {"frame_id": "world"}))
    # the joints kinematics writes, computed from the true segment orientations the same way;
    # the chain's five are the motion's own angles, and their rates exact (the derived
    # shoulder angles have no exact rate here: NaN)
    angles = joint_angles(truth.upper_rotation, truth.forearm_rotation, sim.geometry.heading)
    position = angles.angles.copy()
    position[:, : len(JOINTS)] = truth.joint_angles
    velocity = np.full_like(position, np.nan)
    velocity[:, : len(JOINTS)] = truth.joint_rates
    out.append((None, "/truth/arm/joint_angles", "sensor_msgs/msg/JointState",
                {"t": truth.t_ns, "position": position, "velocity": velocity,
                 "effort": np.zeros((len(truth.t_ns), 0))}, {"strings": {"name": list(JOINT_NAMES)}, "frame_id": ""}))
    if sim.disturbance is not None:
        out.append((None, "/truth/magnetic_disturbance", "geometry_msgs/msg/Vector3Stamped",
                    {"t": sim.mag_t_ns, "vector": sim.disturbance}, {"frame_id": "world"}))
    return out


def write_simulation(sim: Simulation, output, extra_metadata: dict | None = None) -> dict[str, int]:
    """Write the simulation to ``output`` (path or ``-``); returns messages per topic."""
    counts: dict[str, int] = {}
    with atomic_output(output) as f:
        w = McapWriter(f)
        for _, name, type_name, columns, kw in simulation_topics(sim):
            w.write_topic(name, type_name, columns, **kw)
            counts[name] = len(columns["t"])
        _finish(w, sim, extra_metadata)
    return counts


def _finish(w: McapWriter, sim: Simulation, extra_metadata: dict | None, clock: dict | None = None) -> None:
    w.add_attachment(CALIBRATION_ATTACHMENT, json.dumps(sim.calibration_truth, indent=2).encode())
    w.add_attachment(arm_attachment(sim), sim.geometry.to_json().encode())
    settings = dataclasses.asdict(sim.settings)
    w.add_metadata(PROVENANCE, provenance("simulate", {**settings, **(extra_metadata or {})}, {}, dated=False))
    w.add_metadata(SIMULATE_RECORD, chain_record(sim))
    if clock is not None:
        w.add_metadata(CLOCK_RECORD, {k: str(v) for k, v in clock.items()})
    w.finish()


def arm_attachment(sim: Simulation) -> str:
    """The attachment that holds the true geometry: arm.json, or truth_arm.json when unknown."""
    return ARM_ATTACHMENT if sim.settings.geometry_known else TRUTH_ARM_ATTACHMENT


def chain_record(sim: Simulation) -> dict[str, str]:
    """The record ``armtrack.simulate``: what an evaluator needs of the chain, as strings (JSON
    values): the joint kind, each sensor's mean mount q_seg<-S and whether it wobbles (then
    ``/truth/<segment>/mount`` holds it at every sample), the attachment with the geometry."""
    g, st = sim.geometry, sim.settings
    record = {
        "joint": g.joint,
        "mounts": st.mounts or "geometry",
        "wobble_deg": json.dumps(round(float(np.degrees(st.wobble_rad)), 9)),
        "geometry": "known" if st.geometry_known else "unknown",
        "geometry_attachment": arm_attachment(sim),
        "magnetometer": json.dumps(not st.six_axis),
        "disturbances_per_s": json.dumps(st.disturbance_rate_per_s),
        "local_disturbances_per_s": json.dumps(st.local_disturbance_rate_per_s),
        "magnets_per_s": json.dumps(st.magnet_rate_per_s),
        "attached_magnets_per_s": json.dumps(st.attached_magnet_rate_per_s),
        "field_gradient_uT_per_m": json.dumps(round(st.field_gradient / MICROTESLA, 9)),
        "impacts_per_s": json.dumps(st.impact_rate_per_s),
        "vibration_per_s": json.dumps(st.vibration_rate_per_s),
    }
    for seg, mount in (("upper_arm", g.upper_mount), ("forearm", g.forearm_mount)):
        record[f"{seg}.mount"] = json.dumps(list(mount))
        record[f"{seg}.mount_topic"] = f"/truth/{seg}/mount" if seg in sim.wobbles else ""
    return record


#: the true clock of a file of ``simulate --split-clocks``: offset_s, drift_ppm (t_file = offset + t (1 + drift))
CLOCK_RECORD = "armtrack.simulate.clock"
#: the module the arm's own truth (elbow, wrist, joints, disturbance) goes with in split files
ARM_TRUTH_WITH = "upper_arm"


def write_split_simulation(sim: Simulation, folder: str, clocks: dict[str, tuple[float, float]],
                           extra_metadata: dict | None = None) -> dict[str, str]:
    """One file per segment, ``folder/<segment>.mcap``, each on its own clock: for segment s,
    ``t_file = offset_s + t (1 + drift_s)`` (clocks: segment -> (offset s, drift ppm); others 0, 0).
    The arm's truth goes with the upper arm's file. Returns segment -> path."""
    from armtrack.timesync.clock import ClockMap

    os.makedirs(folder, exist_ok=True)
    paths = {}
    topics = simulation_topics(sim)
    for segment in sim.recordings:
        offset, drift = clocks.get(segment, (0.0, 0.0))
        clock = ClockMap(offset, drift, 0)
        path = os.path.join(folder, f"{segment}.mcap")
        with atomic_output(path) as f:
            w = McapWriter(f)
            for owner, name, type_name, columns, kw in topics:
                if owner == segment or (owner is None and segment == ARM_TRUTH_WITH):
                    mapped = clock.to_file(columns["t"])
                    if len(mapped) and mapped[0] < 0:
                        raise ArmtrackError(f"--clock {segment}: an offset of {offset} s stamps before the clock's zero; "
                                            f"give the other sensor the later clock instead")
                    w.write_topic(name, type_name, {**columns, "t": mapped}, **kw)
            _finish(w, sim, extra_metadata, {"offset_s": offset, "drift_ppm": drift})
        paths[segment] = path
    return paths


#: sync taps: the two modules knocked together; a Gaussian pulse of this size (g, or 80 % of the
#: accelerometer's headroom if less) and width (s), along x, opposite on the two modules
TAP_G = 5.0
TAP_SIGMA_S = 0.004
#: the taps of --sync-taps: this long after the start and before the end, s
TAP_MARGIN_S = 0.5


def add_taps(sim: Simulation, times_s: list[float], accel_range: float) -> None:
    """Knock the modules together at ``times_s`` (true time): a spike in both accelerometers."""
    amplitude = min(TAP_G * STANDARD_GRAVITY, 0.8 * (accel_range - STANDARD_GRAVITY))
    for i, rec in enumerate(sim.recordings.values()):
        t = rec.t_ns / 1e9
        pulse = sum(np.exp(-0.5 * ((t - tap) / TAP_SIGMA_S) ** 2) for tap in times_s)
        rec.accel[:, 0] += (1 if i % 2 == 0 else -1) * amplitude * pulse
