"""The two-link arm from the sensors' orientations (paper section 2, eqs. 3-4).

The shoulder is fixed at the world origin. With M_U = R_U<-S1 and M_F = R_F<-S2 the sensors'
mounting rotations (``ArmGeometry.upper_mount`` / ``forearm_mount``, found by
:mod:`armtrack.kinematics.alignment`), the segments are R_W<-U = R_W<-S1 M_U^T and R_W<-F = R_W<-S2 M_F^T,
and::

    elbow = R_W<-U [0, l1, 0]                        (eq. 3)
    wrist = elbow + R_W<-F [0, l2, 0]                (eq. 4)
    sensor 1 = R_W<-U r1,  sensor 2 = elbow + R_W<-F r2

The body frame is the world turned by the subject's heading (x right, y forward, z up), so that
positions read the same whichever way the subject faces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtrack.arm import ArmGeometry
from armtrack.kinematics.joint_angles import JointAngles, joint_angles
from armtrack.matrices import batch_times_vector
from armtrack.quaternion import matrix_from_quaternion, quaternion_conjugate, quaternion_multiply


@dataclass(frozen=True)
class ArmKinematics:
    """Everything at the upper arm's sample times t_s (n,): segment rotations (n, 3, 3) and
    q_upper, q_forearm the same as unit quaternions (n, 4), w >= 0; positions (n, 3) m in the
    world and the body frame; the joint angles."""

    t_s: np.ndarray
    r_upper: np.ndarray
    r_forearm: np.ndarray
    elbow: np.ndarray
    wrist: np.ndarray
    upper_sensor: np.ndarray
    forearm_sensor: np.ndarray
    elbow_body: np.ndarray
    wrist_body: np.ndarray
    joints: JointAngles
    heading: float
    q_upper: np.ndarray
    q_forearm: np.ndarray


def rotation_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def arm_kinematics(t_s: np.ndarray, q_upper_sensor: np.ndarray, q_forearm_sensor: np.ndarray,
                   geometry: ArmGeometry, heading: float | None = None) -> ArmKinematics:
    """Positions and joint angles; both orientations at the times t_s
    (:func:`armtrack.quaternion.quaternion_interpolate` brings them there).

    heading: the subject's heading, rad; None uses ``geometry.heading``.
    """
    h = geometry.heading if heading is None else float(heading)
    q_u = segment_quaternion(q_upper_sensor, geometry.upper_mount)
    q_f = segment_quaternion(q_forearm_sensor, geometry.forearm_mount)
    r_u, r_f = matrix_from_quaternion(q_u), matrix_from_quaternion(q_f)
    elbow = batch_times_vector(r_u, [0.0, geometry.upper_arm_length, 0.0])
    wrist = elbow + batch_times_vector(r_f, [0.0, geometry.forearm_length, 0.0])
    s1 = batch_times_vector(r_u, geometry.upper_sensor)
    s2 = elbow + batch_times_vector(r_f, geometry.forearm_sensor)
    to_body = rotation_z(-h)
    return ArmKinematics(np.asarray(t_s, float), r_u, r_f, elbow, wrist, s1, s2, elbow @ to_body.T,
                         wrist @ to_body.T, joint_angles(r_u, r_f, h), h, q_u, q_f)


def segment_quaternion(q_sensor: np.ndarray, mount) -> np.ndarray:
    """q_W<-Seg = q_W<-S (x) mount* (n, 4), w >= 0, the mount q_Seg<-S."""
    q = quaternion_multiply(q_sensor, quaternion_conjugate(np.asarray(mount, float)))
    return q * np.where(q[:, :1] < 0, -1.0, 1.0)
