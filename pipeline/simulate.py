"""Writing a simulated recording as MCAP: the file side of ``armtrack simulate``.

Sensor topics are what capture would write (``/<segment>/imu``, ``/<segment>/mag``); truth
topics carry what no device reports (``/truth/...``); the true sensor errors travel as the
attachment ``truth_calibration.json`` in the form ``armtrack calibrate`` writes, and the arm
geometry as ``arm.json``. The same settings give a byte-identical file.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from armtrack.arm import JOINTS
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


def write_simulation(sim: Simulation, output) -> dict[str, int]:
    """Write the simulation to ``output`` (path or ``-``); returns messages per topic."""
    counts: dict[str, int] = {}
    truth = sim.truth
    with atomic_output(output) as f:
        w = McapWriter(f)

        def topic(name, type_name, columns, **kw):
            w.write_topic(name, type_name, columns, **kw)
            counts[name] = len(next(iter(columns.values())))

        for segment, rec in sim.recordings.items():
            topic(f"/{segment}/imu", "sensor_msgs/msg/Imu",
                  {"t": rec.t_ns, "angular_velocity": rec.gyro, "linear_acceleration": rec.accel,
                   "orientation_covariance": no_orientation_covariance(len(rec.t_ns))}, frame_id=segment)
            topic(f"/{segment}/mag", "sensor_msgs/msg/MagneticField",
                  {"t": rec.mag_t_ns, "magnetic_field": rec.mag}, frame_id=segment)
            if rec.saturated.any():
                topic(f"/{segment}/imu/saturated", "armtrack_msgs/msg/BoolStamped",
                      {"t": rec.t_ns, "data": rec.saturated}, frame_id=segment)
            s = truth.sensors[segment]
            topic(f"/truth/{segment}/orientation", "geometry_msgs/msg/QuaternionStamped",
                  {"t": truth.t_ns, "quaternion": s.orientation}, frame_id="world")
            topic(f"/truth/{segment}/angular_velocity", "geometry_msgs/msg/Vector3Stamped",
                  {"t": truth.t_ns, "vector": s.angular_velocity}, frame_id=segment)
        topic("/truth/arm/elbow", "geometry_msgs/msg/PointStamped",
              {"t": truth.t_ns, "point": truth.elbow}, frame_id="world")
        topic("/truth/arm/wrist", "geometry_msgs/msg/PointStamped",
              {"t": truth.t_ns, "point": truth.wrist}, frame_id="world")
        # the joints kinematics writes, computed from the true segment orientations the same way;
        # the chain's five are the motion's own angles, and their rates exact (the derived
        # shoulder angles have no exact rate here: NaN)
        angles = joint_angles(truth.upper_rotation, truth.forearm_rotation, sim.settings.geometry.heading)
        position = angles.angles.copy()
        position[:, : len(JOINTS)] = truth.joint_angles
        velocity = np.full_like(position, np.nan)
        velocity[:, : len(JOINTS)] = truth.joint_rates
        topic("/truth/arm/joint_angles", "sensor_msgs/msg/JointState",
              {"t": truth.t_ns, "position": position, "velocity": velocity,
               "effort": np.zeros((len(truth.t_ns), 0))}, strings={"name": list(JOINT_NAMES)}, frame_id="")
        if sim.disturbance is not None:
            topic("/truth/magnetic_disturbance", "geometry_msgs/msg/Vector3Stamped",
                  {"t": sim.mag_t_ns, "vector": sim.disturbance}, frame_id="world")
        w.add_attachment(CALIBRATION_ATTACHMENT, json.dumps(sim.calibration_truth, indent=2).encode())
        w.add_attachment(ARM_ATTACHMENT, sim.settings.geometry.to_json().encode())
        settings = dataclasses.asdict(sim.settings)
        w.add_metadata(PROVENANCE, provenance("simulate", settings, {}, dated=False))
        w.finish()
    return counts
