"""The two-link arm (paper section 2): geometry, joint chain, and exact segment motion.

The shoulder is fixed at the world origin. Joint angles (rad), in chain order, each a rotation
about an axis of the frame it moves:

| joint | axis | what it does |
| --- | --- | --- |
| ``shoulder_horizontal`` | z of the body (heading) frame | swings the arm left/right |
| ``shoulder_elevation`` | x | raises the arm (0: horizontal forward, -pi/2: hanging) |
| ``shoulder_rotation`` | y of U (along the upper arm) | axial rotation |
| ``elbow_flexion`` | x of U | bends the elbow (0: straight) |
| ``forearm_pronation`` | y of F (along the forearm) | pronation / supination |

So R1 = Rz(heading) Rz(a) Rx(b) Ry(c) and R2 = R1 Rx(d) Ry(e), where R1 = R_W<-U, R2 = R_W<-F.
Angular velocity and acceleration come from the chain recursion, exactly (no differencing):
for R = A B with B = Rot(e, theta), the body rates are w = B^T w_A + e theta' and
w' = B^T w_A' - (e theta') x (B^T w_A) + e theta''.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass

import numpy as np

from armtrack.errors import ArmtrackError

JOINTS = ("shoulder_horizontal", "shoulder_elevation", "shoulder_rotation", "elbow_flexion", "forearm_pronation")
_AXES = np.eye(3)[[2, 0, 1, 0, 1]]  # z, x, y | x, y
ELBOW_JOINT_INDEX = 3
PRONATION_JOINT_INDEX = 4
#: the kinds of elbow joint: "elbow" (flexion about x of U, then pronation about y of F) or
#: "hinge" (flexion only: the pronation held at 0)
JOINT_KINDS = ("elbow", "hinge")


@dataclass(frozen=True)
class ArmGeometry:
    """Segment lengths and sensor placement (metres, frames U and F of DESIGN.md).

    upper_arm_length: l1, shoulder to elbow, m. forearm_length: l2, elbow to wrist, m.
    upper_sensor: r1, the upper-arm IMU position in U from the shoulder, (3,) m.
    forearm_sensor: r2, the forearm IMU position in F from the elbow, (3,) m.
    upper_mount, forearm_mount: sensor-to-segment rotations q_U<-S1, q_F<-S2, scalar first.
    heading: the subject's heading, rad, about world z (0: facing north, +y).
    joint: the elbow's kind, one of :data:`JOINT_KINDS`.
    flexion_axis: the flexion axis j1 in the upper-arm sensor's frame, (3,), and forearm_axis:
        j2 in the forearm sensor's (a hinge's flexion axis, an elbow's pronation axis), as
        ``kinematics --align motion`` found them; axes_angle: the angle between an elbow's two
        axes, rad. None: as the mounts put them (x of U; x or y of F, at 90 deg).
    """

    upper_arm_length: float = 0.30
    forearm_length: float = 0.26
    upper_sensor: tuple[float, float, float] = (0.0, 0.20, 0.0)  # 2/3 of l1
    forearm_sensor: tuple[float, float, float] = (0.0, 0.182, 0.0)  # 0.7 of l2
    upper_mount: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    forearm_mount: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    heading: float = 0.0
    joint: str = "elbow"
    flexion_axis: tuple[float, float, float] | None = None
    forearm_axis: tuple[float, float, float] | None = None
    axes_angle: float | None = None

    def __post_init__(self):
        if self.joint not in JOINT_KINDS:
            raise ArmtrackError(f"unknown joint {self.joint!r}; joints: {', '.join(JOINT_KINDS)}")
        axes = (self.flexion_axis, self.forearm_axis)
        if (axes[0] is None) != (axes[1] is None):
            raise ArmtrackError("arm.json: give both flexion_axis and forearm_axis, or neither")
        for name in ("flexion_axis", "forearm_axis"):
            v = getattr(self, name)
            if v is not None and (len(v) != 3 or not abs(np.linalg.norm(v) - 1) <= 1e-6):  # NaN fails too
                raise ArmtrackError(f"arm.json: {name} must be a unit vector (x, y, z) in its sensor's frame")
        if not (0 < self.upper_arm_length < 1 and 0 < self.forearm_length < 1):
            raise ArmtrackError("segment lengths must be between 0 and 1 m")
        for name in ("upper_mount", "forearm_mount"):
            if not abs(np.linalg.norm(getattr(self, name)) - 1) <= 1e-6:  # NaN fails too
                raise ArmtrackError(f"{name} must be a unit quaternion (w, x, y, z)")
        for name in ("upper_sensor", "forearm_sensor"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ArmtrackError(f"{name} must be a finite position (x, y, z) in m")
        if not np.isfinite(self.heading):
            raise ArmtrackError(f"the subject's heading must be a finite angle, got {self.heading:g}")

    @classmethod
    def with_lengths(cls, upper_arm_length: float, forearm_length: float, **kw) -> "ArmGeometry":
        """An arm of these lengths with the sensors placed as by default: 2/3 along the upper
        arm, 0.7 along the forearm (part-way, as in the paper's Fig. 5)."""
        return cls(upper_arm_length=upper_arm_length, forearm_length=forearm_length,
                   upper_sensor=(0.0, upper_arm_length * 2 / 3, 0.0),
                   forearm_sensor=(0.0, forearm_length * 0.7, 0.0), **kw)

    def to_json(self) -> str:
        d = {"version": 1, "units": "m, rad; quaternions scalar first (w, x, y, z)"}
        d.update({k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()})
        return json.dumps(d, indent=2)

    @classmethod
    def from_json(cls, text: str) -> "ArmGeometry":
        d = json.loads(text)
        if not isinstance(d, dict):
            raise ArmtrackError("arm.json must hold a JSON object")
        d.pop("version", None)
        d.pop("units", None)
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(d) - known)
        if unknown:
            raise ArmtrackError(f"arm.json: unknown keys {', '.join(unknown)}; known keys: {', '.join(sorted(known))}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


def _rot(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) about a fixed unit axis by angles (n,)."""
    c, s = np.cos(angle), np.sin(angle)
    x, y, z = axis
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + s[:, None, None] * k + (1 - c)[:, None, None] * (k @ k)


@dataclass
class SegmentMotion:
    """A segment's orientation R_W<-seg (n, 3, 3), body angular velocity (n, 3, rad/s) and
    body angular acceleration (n, 3, rad/s^2)."""

    rotation: np.ndarray
    angular_velocity: np.ndarray
    angular_acceleration: np.ndarray


def axis_rotation(axis, theta, rate, accel) -> SegmentMotion:
    """Rotation about a fixed unit axis (3,) by angles (n,), rad, with their rates and
    accelerations (n,): R = Rot(e, theta), w = e theta', w' = e theta''."""
    axis = np.asarray(axis, float)
    return SegmentMotion(_rot(axis, theta), axis[None, :] * rate[:, None], axis[None, :] * accel[:, None])


def compose(a: SegmentMotion, b: SegmentMotion) -> SegmentMotion:
    """The motion of R = R_a R_b, b's rates in b's own frame: w = R_b^T w_a + w_b and
    w' = R_b^T w_a' - w_b x (R_b^T w_a) + w_b' (exact, no differencing)."""
    bt = np.transpose(b.rotation, (0, 2, 1))
    w_prev = np.einsum("nij,nj->ni", bt, a.angular_velocity)
    a_prev = np.einsum("nij,nj->ni", bt, a.angular_acceleration)
    return SegmentMotion(
        rotation=a.rotation @ b.rotation,
        angular_velocity=w_prev + b.angular_velocity,
        angular_acceleration=a_prev - np.cross(b.angular_velocity, w_prev) + b.angular_acceleration,
    )


def _chain_step(m: SegmentMotion, axis, theta, rate, accel) -> SegmentMotion:
    return compose(m, axis_rotation(axis, theta, rate, accel))


def segment_motion(angles: np.ndarray, rates: np.ndarray, accels: np.ndarray, heading: float = 0.0):
    """Upper-arm and forearm motion from joint angles, rates and accelerations (n, 5)."""
    n = len(angles)
    base = SegmentMotion(
        rotation=np.broadcast_to(_rot(np.array([0.0, 0, 1]), np.array([heading]))[0], (n, 3, 3)).copy(),
        angular_velocity=np.zeros((n, 3)),
        angular_acceleration=np.zeros((n, 3)),
    )
    m = base
    for j in range(ELBOW_JOINT_INDEX):
        m = _chain_step(m, _AXES[j], angles[:, j], rates[:, j], accels[:, j])
    upper = m
    for j in range(ELBOW_JOINT_INDEX, len(JOINTS)):
        m = _chain_step(m, _AXES[j], angles[:, j], rates[:, j], accels[:, j])
    return upper, m


def lever_acceleration(m: SegmentMotion, r: np.ndarray) -> np.ndarray:
    """World acceleration of a point fixed at r (3,) in the segment: R (w' x r + w x (w x r)) (eq. 9)."""
    w, a = m.angular_velocity, m.angular_acceleration
    r = np.broadcast_to(np.asarray(r, float), w.shape)
    body = np.cross(a, r) + np.cross(w, np.cross(w, r))
    return np.einsum("nij,nj->ni", m.rotation, body)


def point_position(m: SegmentMotion, r: np.ndarray) -> np.ndarray:
    return np.einsum("nij,j->ni", m.rotation, np.asarray(r, float))
