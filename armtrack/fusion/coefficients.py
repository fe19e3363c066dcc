"""The kernel's coefficients (:class:`~armtrack.fusion.ekf_steps.Coefficients`), derived from the
settings, the reference field and the nominal sample interval: settings stay what the user
chose, coefficients are what the recursion uses, and the state lives in the kernel alone."""

from __future__ import annotations

import numpy as np

from armtrack.fusion import magnetic
from armtrack.fusion.ekf_steps import Coefficients
from armtrack.fusion.settings import DEG, FusionSettings

#: the reference of a filter without magnetometer
NO_FIELD = magnetic.FieldReference(1.0, 0.0)


def coefficients(s: FusionSettings, ref: magnetic.FieldReference, online: bool, dt: float,
                 smoother: bool = False) -> Coefficients:
    """s: the settings; ref: the reference field (its norm in the magnetometer's unit, dip);
    online: the field checker learns its reference and accepts new fields (the forward filter)
    or keeps it fixed (offline); dt: the nominal sample interval, s; smoother: with the
    smoother's heading noise."""
    white_tilt = _white(s.tilt_tau_s, dt)
    return Coefficients(
        gyro_var=s.gyro_noise_density**2, bias_rw_var=s.bias_random_walk**2,
        scale_var=s.gyro_scale_sigma**2 * _white(s.gyro_scale_tau_s, dt),
        inv_bias_tau=0.0 if not np.isfinite(s.bias_tau_s) else 1.0 / s.bias_tau_s,
        sat_rate_var=s.saturated_rate_sigma**2 * _white(s.saturated_rate_tau_s, dt),
        rest_var=s.gyro_noise_density**2 / dt,  # one sample's white noise
        rest_window_s=s.rest_window_s, rest_tau=s.rest_window_s / 3, rest_rate=s.rest_rate,
        rest_rate_spread=max(s.rest_rate_spread, 3 * np.sqrt(3.0 / dt) * s.gyro_noise_density),
        rest_acc_spread=s.rest_acc_spread, rest_mean=s.rest_mean,
        tilt_var=s.tilt_sigma**2 * white_tilt, tilt_var_per_eps=s.tilt_sigma_per_eps**2 * white_tilt,
        tilt_var_per_rate=_lowpass_error_per_rate(s) ** 2 * white_tilt,
        start_tilt_var_per_eps=s.start_tilt_sigma_per_eps**2 * _white(s.start_tilt_tau_s, dt),
        inv_init_bias_var=1.0 / (3.0 * s.init_bias_sigma**2) if s.init_bias_sigma > 0 else 0.0,
        acc_lp_tau=s.acc_lowpass_tau_s,
        acc_lp_strapdown=s.acc_lowpass_frame == "strapdown", lp_turns_at_start=s.acc_lowpass_turns_at_start,
        impact_jerk=s.impact_jerk, impact_s=s.impact_s,
        gravity=s.gravity, heading_var=(s.heading_sigma * (s.smoother_heading_factor if smoother else 1.0)) ** 2,
        heading_bias=s.heading_steers_bias, heading_tilt=s.heading_tilt_coupling and not smoother, heading_gate=s.heading_gate, heading_gate_s=s.heading_gate_s, field_norm=ref.norm, sin_dip=np.sin(ref.dip), norm_tol=s.field_norm_tol,
        earth_norm_lo=s.earth_field[0] if s.earth_field else 0.0,
        earth_norm_hi=s.earth_field[1] if s.earth_field else np.inf,
        dip_tol=s.dip_tol_deg * DEG, online=online, mag_settle_s=s.mag_settle_s,
        mag_settle_max_s=s.mag_settle_max_s,
        ref_tau=s.field_ref_tau_s, new_field_s=s.new_field_s, new_field_first_s=s.new_field_first_s, new_field_rate=s.new_field_rate_deg_s * DEG,
        reinit_dt=s.reinit_gap_s, average_samples=s.gyro_sampling == "average",
    )


def initial_covariance(s: FusionSettings, acc=None) -> np.ndarray:
    """P0 (6, 6), rad^2 and (rad/s)^2: the initial attitude's and gyro bias's errors, uncorrelated
    (``init_attitude_sigma_deg``, ``init_bias_sigma``).

    acc: the specific force (m, 3), m/s^2, of the window the initial attitude was taken from, or
    None (an attitude the caller gave). Taken in motion, that attitude is tilted by the motion's
    acceleration in the window, about |epsilon| / g rad (``start_tilt_sigma_per_eps``, the same
    figure the tilt's noise takes while the bias is unknown): its mean square adds to the
    attitude's variance, so that the filter does not hold on to an attitude 45 deg off as if it
    were within 10 deg. At rest |epsilon| is the accelerometer's noise, and nothing changes."""
    P0 = np.diag([(s.init_attitude_sigma_deg * DEG) ** 2] * 3 + [s.init_bias_sigma**2] * 3)
    if acc is not None and len(acc) and s.start_tilt_sigma_per_eps > 0:
        eps = np.linalg.norm(np.asarray(acc, float), axis=1) - s.gravity
        P0[:3, :3] += np.eye(3) * s.start_tilt_sigma_per_eps**2 * float(np.mean(eps * eps))
    return P0


def _white(tau_s: float, dt: float) -> float:
    """The factor that makes a variance correlated over tau_s (s) its white equivalent per sample
    of interval dt (s): 2 tau / dt (the low-frequency density of a first-order Markov process,
    2 sigma^2 tau, over dt); 1 for tau 0 (the variance is each sample's already)."""
    return 2.0 * tau_s / dt if tau_s > 0 else 1.0


def _lowpass_error_per_rate(s: FusionSettings) -> float:
    """rad per rad/s: the tilt error of the specific force's low-pass per unit of the sensor's rate.

    The low-pass of the motion's acceleration is (v - LP(v)) / tau: what of the sensor's velocity
    v has not yet averaged out, over the time constant. A sensor motion_lever_m from the joint
    that turns it moves at about |w| r, so the low-pass errs by about |w| r / (tau g) rad."""
    if s.motion_lever_m <= 0 or s.acc_lowpass_tau_s <= 0:
        return 0.0
    return s.motion_lever_m / (s.acc_lowpass_tau_s * s.gravity)
