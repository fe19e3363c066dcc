"""What kinematics writes, a block at a time: positions, joint angles, the transform tree and the
arm's marker (topics as :mod:`armtrack.pipeline.kinematics.run` lists them), and the tables
``--csv``, ``--sto`` and ``--trc`` ask for."""

from __future__ import annotations

import io

import numpy as np

from armtrack.arm import ArmGeometry
from armtrack.formats.output import atomic_output
from armtrack.formats.tables.opensim import write_sto, write_trc
from armtrack.kinematics.joint_angles import JOINT_NAMES
from armtrack.kinematics.positions import ArmKinematics, rotation_z
from armtrack.quaternion import quaternion_conjugate, quaternion_from_matrix, quaternion_multiply

EXPORTS = ("csv", "sto", "trc")
#: new messages the writer holds before it writes them as chunks
FLUSH_MESSAGES = 200_000


class ArmWriter:
    """The arm's topics into the McapWriter ``w``, a block of kinematics at a time (``/tf_static``
    with the first); ``keep``: keep the columns the tables need (they are written at the end)."""

    def __init__(self, w, geometry: ArmGeometry, *, keep: bool):
        self.w, self.geometry = w, geometry
        self.kept: list[dict[str, np.ndarray]] | None = [] if keep else None
        self.first = True
        self.held = 0
        self.samples = 0

    def write(self, t_ns: np.ndarray, kin: ArmKinematics, constrained: np.ndarray | None) -> None:
        w, n = self.w, len(t_ns)
        point = "geometry_msgs/msg/PointStamped"
        for topic, values, frame in (("/arm/elbow", kin.elbow, "world"), ("/arm/wrist", kin.wrist, "world"),
                                     ("/arm/body/elbow", kin.elbow_body, "body"),
                                     ("/arm/body/wrist", kin.wrist_body, "body"),
                                     ("/upper_arm/position", kin.upper_sensor, "world"),
                                     ("/forearm/position", kin.forearm_sensor, "world")):
            w.write_topic(topic, point, {"t": t_ns, "point": values}, frame_id=frame)
        w.write_topic("/arm/joint_angles", "sensor_msgs/msg/JointState",
                      {"t": t_ns, "position": kin.joints.angles, "velocity": np.zeros((n, 0)),
                       "effort": np.zeros((n, 0))}, strings={"name": list(JOINT_NAMES)})
        w.write_topic("/arm/shoulder_gimbal_lock", "armtrack_msgs/msg/BoolStamped",
                      {"t": t_ns, "data": kin.joints.isb_locked}, frame_id="")
        (columns, strings), (static, static_strings) = _transforms(t_ns, kin, self.geometry)
        w.write_topic("/tf", "tf2_msgs/msg/TFMessage", columns, strings=strings, log_time=t_ns)
        if self.first:
            w.write_topic("/tf_static", "tf2_msgs/msg/TFMessage", static, strings=static_strings, log_time=t_ns[:1])
            self.first = False
        w.write_topic("/arm/markers", "visualization_msgs/msg/Marker", _arm_marker(t_ns, kin), frame_id="world",
                      strings={"ns": "arm", "points": 3})
        if constrained is not None:
            w.write_topic("/forearm/orientation/constrained", "geometry_msgs/msg/QuaternionStamped",
                          {"t": t_ns, "quaternion": constrained}, frame_id="world")
        if self.kept is not None:
            self.kept.append({"t_s": kin.t_s, "elbow": kin.elbow, "wrist": kin.wrist, "elbow_body": kin.elbow_body,
                              "wrist_body": kin.wrist_body, "angles": kin.joints.angles,
                              "locked": kin.joints.isb_locked})
        self.samples += n
        self.held += 12 * n
        if self.held >= FLUSH_MESSAGES:
            w.flush_behind()
            self.held = 0

    def tables(self) -> dict[str, np.ndarray]:
        """The columns kept for the tables, whole."""
        return {k: np.concatenate([p[k] for p in self.kept]) for k in self.kept[0]}


def write_exports(kin: dict[str, np.ndarray], exports: dict[str, str | None]) -> None:
    """CSV (positions in m, angles in deg), OpenSim .sto (angles) and .trc (shoulder, elbow, wrist),
    from the columns :class:`ArmWriter` kept (``t_s``, ``elbow``, ``wrist``, ``elbow_body``,
    ``wrist_body``, ``angles`` rad, ``locked``)."""
    t = kin["t_s"] - kin["t_s"][0]
    degrees = np.degrees(kin["angles"])
    if exports.get("csv"):
        names = ["t_s"] + [f"{p}_{a}_m" for p in ("elbow", "wrist", "elbow_body", "wrist_body") for a in "xyz"]
        names += [f"{j}_deg" for j in JOINT_NAMES] + ["shoulder_gimbal_lock"]
        table = np.column_stack([t, kin["elbow"], kin["wrist"], kin["elbow_body"], kin["wrist_body"], degrees,
                                 kin["locked"].astype(float)])
        buf = io.StringIO()
        np.savetxt(buf, table, delimiter=",", fmt="%.6f", header=",".join(names), comments="")
        with atomic_output(exports["csv"]) as f:
            f.write(buf.getvalue().encode())
    if exports.get("sto"):
        write_sto(exports["sto"], t, list(JOINT_NAMES), degrees, in_degrees=True, name="armtrack kinematics")
    if exports.get("trc"):
        write_trc(exports["trc"], t, {"shoulder": np.zeros_like(kin["elbow"]), "elbow": kin["elbow"],
                                      "wrist": kin["wrist"]}, opensim_axes=True)


def _transform_columns(t_ns: np.ndarray, chain) -> tuple[dict, dict]:
    """TFMessage columns and strings for ``chain``, (parent, child, translation (n, 3), rotation (n, 4))."""
    columns, strings = {}, {}
    for i, (parent, child, translation, rotation) in enumerate(chain):
        p = f"transforms[{i}]"
        columns[f"{p}.header.stamp"] = t_ns
        columns[f"{p}.transform.translation"] = np.ascontiguousarray(translation, float)
        columns[f"{p}.transform.rotation"] = np.ascontiguousarray(rotation, float)
        strings[f"{p}.header.frame_id"] = parent
        strings[f"{p}.child_frame_id"] = child
    return columns, strings


def _transforms(t_ns: np.ndarray, kin: ArmKinematics, g: ArmGeometry) -> tuple[tuple[dict, dict], tuple[dict, dict]]:
    """The transform tree as ROS keeps it: what moves on /tf, a TFMessage per sample (shoulder ->
    upper_arm -> forearm), and what does not on /tf_static, one TFMessage at the start (world ->
    body, world -> shoulder, forearm -> hand, and the sensors on their segments)."""
    n = len(t_ns)
    upper = kin.q_upper
    rel = quaternion_multiply(quaternion_conjugate(upper), kin.q_forearm)
    rel *= np.where(rel[:, :1] < 0, -1.0, 1.0)
    moving = [
        ("shoulder", "upper_arm", np.zeros((n, 3)), upper),
        ("upper_arm", "forearm", np.tile([0.0, g.upper_arm_length, 0.0], (n, 1)), rel),
    ]
    identity, zero = np.array([[1.0, 0.0, 0.0, 0.0]]), np.zeros((1, 3))
    fixed = [
        ("world", "body", zero, quaternion_from_matrix(rotation_z(kin.heading))[None, :]),
        ("world", "shoulder", zero, identity),
        ("forearm", "hand", np.array([[0.0, g.forearm_length, 0.0]]), identity),
        ("upper_arm", "upper_arm_imu", np.array([g.upper_sensor]), np.array([g.upper_mount])),
        ("forearm", "forearm_imu", np.array([g.forearm_sensor]), np.array([g.forearm_mount])),
    ]
    return _transform_columns(t_ns, moving), _transform_columns(t_ns[:1], fixed)


def _arm_marker(t_ns: np.ndarray, kin: ArmKinematics) -> dict:
    """The arm as a line strip shoulder -> elbow -> wrist (visualization_msgs/Marker, 2 cm wide)."""
    n = len(t_ns)
    return {
        "t": t_ns, "type": np.full(n, 4, np.int32),  # LINE_STRIP
        "pose.orientation": np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)), "scale": np.tile([0.02, 0.0, 0.0], (n, 1)),
        "color.r": np.full(n, 0.1, np.float32), "color.g": np.full(n, 0.5, np.float32),
        "color.b": np.full(n, 0.9, np.float32), "color.a": np.ones(n, np.float32),
        "points[0]": np.zeros((n, 3)), "points[1]": kin.elbow, "points[2]": kin.wrist,
    }
