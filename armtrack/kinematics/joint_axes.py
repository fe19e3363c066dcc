"""A joint's axes in each sensor's frame, found from the motion alone (no pose, any mounts).

Inputs: both sensors' fused orientations q_W<-S (6-axis is enough: their headings may differ
and drift) and bias-corrected rates, at the same times. Two joints (DESIGN.md):

- **hinge** (1 DOF, :mod:`.hinge_fit`): one axis, j1 in S1 and j2 in S2, with R_W<-S1 j1 =
  R_W<-S2 j2 for the true relative heading. Three steps, each seeding the next:
  1. the inclination alone (heading-free): the axis's vertical component is the same seen from
     either sensor, up1 . j1 = up2 . j2 at every sample (up_i = R_i^T e_z), so [j1; j2] is the
     null vector of the n x 6 matrix [up1, -up2] (its smallest singular vector). The next
     singular value says whether the motion tilted the chain enough to find it;
  2. the whole orientation, over 2 s windows in each of which the relative heading is a
     constant found in closed form: R1 j1 = Rz(delta_w) R2 j2 (least squares, robust);
  3. the gyros (Seel et al. 2012): the rates' components across the axis are one vector seen
     from two frames, |w1 x j1| = |w2 x j2|, free of both filters' tilt errors (robust least
     squares from step 2). This halves the axis error on simulated chains (0.7 / 0.3 deg
     against 1.2 / 0.7 deg from the orientations).
- **elbow** (2 DOF, Laidig et al. 2017, :mod:`.elbow_fit`): the flexion axis j1 fixed in S1, the pronation axis j2
  fixed in S2, at a constant angle alpha: (R1 j1) . Rz(delta_w) (R2 j2) = cos(alpha), per
  window. One equation a sample: a coarse search over both axes (delta_w on a grid per window),
  then least squares over both axes, alpha and every window's delta_w.

What the fits share (the windows, at most 60 of a recording, so that their cost does not grow
with it; the axes' uncertainty) is in :mod:`.axis_fit`. Which joint (``kind="auto"``): the hinge's misfit (rms of R1 j1 - Rz(delta_w) R2 j2, rad)
against :data:`HINGE_MISFIT`: a forearm that turns about its own axis leaves a hinge by tens of
degrees, soft tissue by a few. The elbow is fitted only then, and kept only if the pronation
turned enough to find its axis and its two axes came out at least :data:`MIN_AXES_APART` apart.

The signs: j1 and j2 are the same physical axis for a hinge, so their signs go together; which
way is positive is decided later, by the alignment (positive flexion, :mod:`.alignment`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtrack.errors import InsufficientMotionError
from armtrack.kinematics.axis_fit import FitWindows, angular_range, windows
from armtrack.kinematics.elbow_fit import fit_elbow
from armtrack.kinematics.hinge_fit import fit_hinge, hinge_flexion
from armtrack.quaternion import matrix_from_quaternion
from armtrack.units import DEG

KINDS = ("auto", "hinge", "elbow")
#: the hinge's misfit (rad, rms) below which a joint is a hinge
HINGE_MISFIT = 10.0 * DEG
#: the least range (rad, 5th to 95th percentile) of the joint's own motion that finds its axis
MIN_JOINT_RANGE = 20.0 * DEG
#: the inclination's second singular value, per sample, below which the chain did not tilt enough
#: (the arm hanging while the elbow bends and turns: 0.04; the joint motion: 0.19-0.25)
MIN_TILT_SPREAD = 0.08
#: the least evidence of an elbow's axes (:func:`_axis_uncertainty`): the arm hanging while the
#: elbow bends and turns gives 0.0025, the joint motion 0.07-0.08 (with soft tissue too)
MIN_AXIS_EVIDENCE = 0.01
#: an elbow's flexion and pronation axes are about 90 deg apart (the carrying angle tilts them
#: by 10-20): a fit that puts them closer than this has found one axis twice
MIN_AXES_APART = 60.0 * DEG
#: the least range of the pronation (rad) that finds an elbow's second axis
MIN_PRONATION_RANGE = 20.0 * DEG


@dataclass(frozen=True)
class JointAxes:
    """kind: ``hinge`` or ``elbow``; axis_upper: j1 (3,), the flexion axis in S1; axis_forearm:
    j2 (3,) in S2 (hinge: the flexion axis; elbow: the pronation axis); cos_alpha: elbow, the
    cosine of the angle between them (0 for a hinge); misfit: rad, rms of the joint model's
    residual (what soft tissue and a not-quite-ideal joint leave); hinge_misfit: rad, the
    hinge's; joint_range: rad, the flexion's range (5th-95th percentile); pronation_range: rad
    (elbow); samples: how many samples the fit used; tilt_spread: the inclination's evidence
    (second singular value per sample, 0 to 1)."""

    kind: str
    axis_upper: np.ndarray
    axis_forearm: np.ndarray
    cos_alpha: float
    misfit: float
    hinge_misfit: float
    joint_range: float
    pronation_range: float
    samples: int
    tilt_spread: float
    axis_sigma: float

    def summary(self) -> str:
        """One line for the user, units included."""
        if self.kind == "hinge":
            dof = f"hinge (1 DOF), misfit {np.degrees(self.misfit):.1f} deg"
        else:
            dof = (f"elbow (2 DOF), axes {np.degrees(np.arccos(np.clip(self.cos_alpha, -1, 1))):.1f} deg apart, "
                   f"pronation range {np.degrees(self.pronation_range):.0f} deg, misfit {np.degrees(self.misfit):.1f} deg "
                   f"(as a hinge {np.degrees(self.hinge_misfit):.1f} deg)")
        return (f"joint: {dof}; axes +-{np.degrees(self.axis_sigma):.1f} deg; flexion range "
                f"{np.degrees(self.joint_range):.0f} deg, {self.samples} samples fitted")


def estimate_joint_axes(t_s: np.ndarray, q1: np.ndarray, q2: np.ndarray, w1: np.ndarray, w2: np.ndarray,
                        kind: str = "auto") -> JointAxes:
    """The joint's axes from q_W<-S1, q_W<-S2 (n, 4) and rates w1, w2 (n, 3) rad/s at times t_s (n,) s.

    kind: ``auto`` (decide from the motion), ``hinge`` or ``elbow``. Raises
    :class:`~armtrack.errors.InsufficientMotionError` naming the motion that is missing.
    """
    windows_ = FitWindows()
    windows_.push(np.asarray(t_s, float), w1, w2, q1=q1, q2=q2)
    return joint_axes_from(windows_, kind)


def joint_axes_from(fit: FitWindows, kind: str = "auto") -> JointAxes:
    """The joint's axes from the windows a recording filled (:class:`~armtrack.kinematics.axis_fit.FitWindows`,
    with columns ``q1`` and ``q2``), as :func:`estimate_joint_axes` finds them."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}")
    x = fit.samples()
    n = len(x["t"]) if x else 0
    if n < 200:
        raise InsufficientMotionError(
            f"the sensors hardly moved ({n} moving samples): record the joint bending and stretching "
            "while the whole arm turns and tilts, for about 30 s")
    ts, r1, r2 = x["t"], matrix_from_quaternion(x["q1"]), matrix_from_quaternion(x["q2"])
    ws1, ws2 = x["w1"], x["w2"]
    j1, j2, hinge_misfit, spread, hinge_sigma = fit_hinge(ts, r1, r2, ws1, ws2)
    joint_range = angular_range(hinge_flexion(r1, r2, windows(ts), j1, j2))
    if joint_range < MIN_JOINT_RANGE:
        raise InsufficientMotionError(
            f"the joint hardly bent (its angle ranged over {np.degrees(joint_range):.0f} deg): bend and stretch it "
            f"fully (at least {np.degrees(MIN_JOINT_RANGE):.0f} deg) a few times while the arm moves")
    if spread < MIN_TILT_SPREAD:
        raise _untilted(f"evidence {spread:.3f}, needs {MIN_TILT_SPREAD}")
    hinge = JointAxes("hinge", j1, j2, 0.0, hinge_misfit, hinge_misfit, joint_range, 0.0, n, spread, hinge_sigma)
    if kind == "hinge" or (kind == "auto" and hinge_misfit <= HINGE_MISFIT):
        return hinge
    e1, e2, cos_alpha, misfit, pronation, flexion, sigma, evidence = fit_elbow(ts, r1, r2, j1)
    apart = np.arccos(np.clip(abs(cos_alpha), 0.0, 1.0))
    if kind == "auto" and (pronation < MIN_PRONATION_RANGE or apart < MIN_AXES_APART):
        return hinge
    if apart < MIN_AXES_APART:
        raise InsufficientMotionError(
            f"the elbow's two axes came out {np.degrees(apart):.0f} deg apart (an elbow's are about 90): the motion "
            "did not separate flexion from pronation; bend the elbow with the palm up, then with the palm down, "
            "and turn the palm with the elbow bent")
    if pronation < MIN_PRONATION_RANGE:
        raise InsufficientMotionError(
            f"the forearm hardly turned about its own axis (pronation ranged over {np.degrees(pronation):.0f} deg): "
            "turn the palm up and down a few times while bending the elbow")
    if evidence < MIN_AXIS_EVIDENCE:
        raise _untilted(f"the elbow's axes are determined to {evidence:.4f} of a residual per rad, "
                        f"needs {MIN_AXIS_EVIDENCE}")
    return JointAxes("elbow", e1, e2, cos_alpha, misfit, hinge_misfit, flexion, pronation, n, spread, sigma)


def _untilted(evidence: str) -> InsufficientMotionError:
    return InsufficientMotionError(
        f"the arm never tilted the joint's axis enough ({evidence}) to find it without a magnetometer: raise "
        "the arm forward and sideways and turn it while bending the joint, for about 30 s")
