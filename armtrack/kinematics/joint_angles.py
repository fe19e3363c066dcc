"""Joint angles from segment orientations (a right arm), vectorized over samples.

Input: R_W<-U and R_W<-F (n, 3, 3), segment frames of DESIGN.md (y along the segment, from the
proximal joint; x the elbow's flexion axis), and the subject's heading (rad about world z).
The body frame is the world turned by the heading: x to the subject's right, y forward, z up.

:data:`JOINT_NAMES`, in this order (all radians in ``/arm/joint_angles``, degrees in reports):

0-4, the model's own chain (``armtrack.arm.JOINTS``): R1 = Rz(heading) Rz(a) Rx(b) Ry(c) and
R2 = R1 Rx(d) Ry(e), so these invert what the simulator composes:

- ``shoulder_horizontal`` a, ``shoulder_elevation`` b (0 horizontal forward, -90 deg hanging),
  ``shoulder_rotation`` c: a Z-X-Y decomposition of the upper arm in the body frame;
- ``elbow_flexion`` d (0 straight, positive bending) and ``forearm_pronation`` e: an X-Y
  decomposition of R1^T R2.

5-7, the shoulder per ISB (Wu et al. 2005), humerus relative to thorax, Y-X-Y:
``shoulder_isb_plane_of_elevation`` (0 abduction, 90 deg forward flexion),
``shoulder_isb_elevation`` (0 hanging, reported positive when raised; ISB's rotation about the
floating X axis is the negative of it), ``shoulder_isb_axial_rotation``. Thorax axes: X forward,
Y up, Z right; humerus axes: Y from elbow to shoulder, Z the flexion axis (x of U), X = Y x Z.

8-9, ``shoulder_flexion`` and ``shoulder_abduction``: the ISB elevation split into its forward
(sagittal) and sideways (frontal) parts, elevation * sin(plane) and elevation * cos(plane). So a
forward raise of 90 deg is flexion 90, abduction 0; a sideways raise the other way round; both are
0 hanging, and stay continuous there (a projection of the arm's direction onto each plane would
not be defined with the arm horizontal).

Gimbal lock: the chain's a and c are one rotation about the vertical when the arm points straight
down or up (cos b = 0), and ISB's plane of elevation and axial rotation are one when the elevation
is 0 or 180 deg (the arm hanging). Within :data:`GIMBAL_LOCK_DEG` of those poses the first angle
of the pair keeps its last value from outside the lock (0 before any), the other takes the whole
rotation, and the sample is flagged (:attr:`JointAngles.chain_locked`, ``isb_locked``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtrack.matrices import batch_times_matrix, matrix_times_batch

JOINT_NAMES = (
    "shoulder_horizontal", "shoulder_elevation", "shoulder_rotation", "elbow_flexion", "forearm_pronation",
    "shoulder_isb_plane_of_elevation", "shoulder_isb_elevation", "shoulder_isb_axial_rotation",
    "shoulder_flexion", "shoulder_abduction",
)
#: angle from a singular pose within which a pair of angles is treated as locked, deg
GIMBAL_LOCK_DEG = 5.0


@dataclass(frozen=True)
class JointAngles:
    """angles (n, 10) rad in :data:`JOINT_NAMES` order; chain_locked / isb_locked (n,) bool;
    elbow_violation (n,) rad: how far the forearm's axis leaves the elbow's flexion plane (0 for a
    perfect 2-degree-of-freedom elbow)."""

    angles: np.ndarray
    chain_locked: np.ndarray
    isb_locked: np.ndarray
    elbow_violation: np.ndarray


def _rz(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _hold_last_valid(values: np.ndarray, invalid: np.ndarray, default: float = 0.0) -> np.ndarray:
    """``values`` with each invalid entry replaced by the last valid one before it (``default`` if none)."""
    idx = np.where(~invalid, np.arange(len(values)), -1)
    np.maximum.accumulate(idx, out=idx)
    return np.where(idx >= 0, values[np.maximum(idx, 0)], default)


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2 * np.pi) - np.pi


def chain_angles(r_upper_body: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(a, b, c) (n, 3) of R = Rz(a) Rx(b) Ry(c) for upper-arm orientations in the body frame, and the lock flags."""
    r = r_upper_body
    b = np.arcsin(np.clip(r[:, 2, 1], -1.0, 1.0))
    locked = np.cos(b) < np.sin(np.radians(GIMBAL_LOCK_DEG))
    a = _hold_last_valid(np.arctan2(-r[:, 0, 1], r[:, 1, 1]), locked)
    # c from the rest once a is fixed: row 0 of Rz(a)^T R is row 0 of Rx(b) Ry(c) = (cos c, 0, sin c),
    # defined in the lock too
    row = np.cos(a)[:, None] * r[:, 0, :] + np.sin(a)[:, None] * r[:, 1, :]
    c = np.arctan2(row[:, 2], row[:, 0])
    return np.stack([a, b, c], axis=1), locked


def elbow_angles(r_upper: np.ndarray, r_forearm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(flexion, pronation) (n, 2) of R1^T R2 = Rx(d) Ry(e), and the constraint violation (n,) rad."""
    def rel(i: int, k: int) -> np.ndarray:  # (R1^T R2)[i, k], only the five the angles need
        return np.einsum("nj,nj->n", r_upper[:, :, i], r_forearm[:, :, k])

    # Rx(d) Ry(e) has rows (cos e, 0, sin e), (., cos d, .), (., sin d, .)
    d = np.arctan2(rel(2, 1), rel(1, 1))
    e = np.arctan2(rel(0, 2), rel(0, 0))
    violation = np.arcsin(np.clip(rel(0, 1), -1.0, 1.0))
    return np.stack([d, e], axis=1), violation


# thorax axes (X forward, Y up, Z right) and humerus axes (X = z_U, Y = -y_U, Z = x_U) as columns
_THORAX = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # body coords of X_t, Y_t, Z_t
_HUMERUS = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])  # U coords of X_h, Y_h, Z_h


def isb_shoulder(r_upper_body: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ISB Y-X-Y shoulder angles (n, 3): plane of elevation, elevation (>= 0), axial rotation; lock flags."""
    r = batch_times_matrix(matrix_times_batch(_THORAX.T, r_upper_body), _HUMERUS)  # R_thorax<-humerus
    elevation = np.arccos(np.clip(r[:, 1, 1], -1.0, 1.0))  # = -beta of Ry(a) Rx(beta) Ry(g)
    locked = np.sin(elevation) < np.sin(np.radians(GIMBAL_LOCK_DEG))
    plane = _hold_last_valid(np.arctan2(-r[:, 0, 1], -r[:, 2, 1]), locked)
    # row 0 of Ry(plane)^T R is row 0 of Rx(-elevation) Ry(axial) = (cos axial, 0, sin axial); in the
    # lock R = Ry(plane + axial), so the held plane leaves the whole rotation to the axial angle
    cp, sp = np.cos(plane), np.sin(plane)
    m0 = cp[:, None] * r[:, 0, :] - sp[:, None] * r[:, 2, :]
    axial = np.arctan2(m0[:, 2], m0[:, 0])
    return np.stack([plane, elevation, axial], axis=1), locked


def clinical_shoulder(isb: np.ndarray) -> np.ndarray:
    """(flexion, abduction) (n, 2) from the ISB angles (n, 3): the elevation's forward and sideways parts."""
    plane, elevation = isb[:, 0], isb[:, 1]
    return np.stack([elevation * np.sin(plane), elevation * np.cos(plane)], axis=1)


def joint_angles(r_upper: np.ndarray, r_forearm: np.ndarray, heading: float = 0.0) -> JointAngles:
    """All of :data:`JOINT_NAMES` from R_W<-U, R_W<-F (n, 3, 3) and the subject's heading (rad)."""
    body = matrix_times_batch(_rz(-heading), r_upper)
    chain, chain_locked = chain_angles(body)
    elbow, violation = elbow_angles(r_upper, r_forearm)
    isb, isb_locked = isb_shoulder(body)
    clinical = clinical_shoulder(isb)
    return JointAngles(np.concatenate([chain, elbow, isb, clinical], axis=1), chain_locked, isb_locked, violation)
