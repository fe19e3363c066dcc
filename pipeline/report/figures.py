"""The report's figures, one PNG each, drawn with matplotlib on the Agg backend (never a window).

Figure names: ``epsilon_<segment>`` (the paper's Figs. 6a/7a), ``attitude_<segment>`` (Figs.
6b-c/7b-c: course, pitch and roll from the raw and the compensated acceleration),
``orientation_error_<segment>``, ``joint_errors``, ``position_error``, ``trajectories``,
``calibration_<segment>``. The series come thinned, as drawn (:func:`armtrack.pipeline.report.data.thinned`).
"""

from __future__ import annotations

import io
import threading

import numpy as np

from armtrack.metrics import orientation_error
from armtrack.fusion.observation import attitude_from_vectors, course_pitch_roll, course_pitch_roll_of_quaternions
from armtrack.pipeline.report.data import ReportData, SegmentSeries
from armtrack.pipeline.report.drawing import FigureJob, draw_figures
from armtrack.units import G

DPI = 110
JOINTS_SHOWN = ("elbow_flexion", "forearm_pronation", "shoulder_isb_elevation", "shoulder_flexion", "shoulder_abduction")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, bbox_inches="tight")
    _pyplot().close(fig)
    return buf.getvalue()


def _legend(label: str, x: np.ndarray, unit: str, scale: float = 1.0) -> str:
    x = x[np.isfinite(x)] / scale
    return f"{label} (peak {np.abs(x).max():.3f} {unit}, RMS {np.sqrt(np.mean(x**2)):.3f} {unit})"


def _time_figure(t: np.ndarray, curves, unit: str, ylabel: str, title: str, height: float = 3.2) -> bytes:
    """One panel of curves over time; curves: (label, values, colour or None), legends with peak and RMS."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9, height))
    for label, values, color in curves:
        ax.plot(t, values, lw=0.7, color=color, label=_legend(label, values, unit))
    ax.set(xlabel="time (s)", ylabel=ylabel, title=title)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8 if len(curves) < 4 else 7)
    return _png(fig)


def epsilon_figure(s: SegmentSeries) -> bytes:
    curves = [("raw", s.epsilon_raw / G, "tab:red")]
    if s.epsilon_compensated is not None:
        curves.append(("compensated", s.epsilon_compensated / G, "tab:blue"))
    figure = "6a" if s.name == "upper_arm" else "7a"
    return _time_figure(s.t_s, curves, "g", "epsilon = |a| - g (g)",
                        f"{s.name}: motion acceleration left in the accelerometer (paper Fig. {figure})")


def attitude_figure(s: SegmentSeries) -> bytes:
    plt = _pyplot()
    series = [("from raw acceleration", course_pitch_roll(attitude_from_vectors(s.specific_force, None if s.mag is None else s.mag)), "tab:red")]
    if s.compensated is not None:
        series.append(("from compensated acceleration",
                       course_pitch_roll(attitude_from_vectors(s.compensated, None if s.mag is None else s.mag)), "tab:blue"))
    if s.truth is not None:
        series.append(("truth", course_pitch_roll_of_quaternions(s.truth), "black"))
    elif s.fused is not None:
        series.append(("fused", course_pitch_roll_of_quaternions(s.fused), "black"))
    fig, axes = plt.subplots(3, 1, figsize=(9, 6.5), sharex=True)
    for i, name in enumerate(("course", "pitch", "roll")):
        for label, values, color in series:
            axes[i].plot(*broken_at_wraps(s.t_s, np.degrees(values[:, i])), lw=0.7 if color != "black" else 1.0,
                         color=color, label=label, ls="-" if color != "black" else "--")
        axes[i].set_ylabel(f"{name} (deg)")
        axes[i].grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title(f"{s.name}: the attitude the accelerometer implies (paper Figs. "
                      f"{'6b-c' if s.name == 'upper_arm' else '7b-c'}); course needs the magnetometer")
    axes[-1].set_xlabel("time (s)")
    return _png(fig)


def broken_at_wraps(t: np.ndarray, deg: np.ndarray, limit: float = 180.0) -> tuple[np.ndarray, np.ndarray]:
    """An angle's curve with a gap (NaN) where it wraps from +limit to -limit, so that the plot
    draws no line across the whole axis at each wrap."""
    jumps = np.flatnonzero(np.abs(np.diff(deg)) > limit) + 1
    return np.insert(np.asarray(t, float), jumps, np.nan), np.insert(np.asarray(deg, float), jumps, np.nan)


def orientation_error_figure(s: SegmentSeries) -> bytes:
    curves = [(label, np.degrees(orientation_error(q, s.references.get(key, s.truth))[0]), color)
              for key, label, q, color in (
                  ("fused", "compensated" if s.compensated is not None else "fused", s.fused, "tab:blue"),
                  ("uncompensated", "uncompensated", s.uncompensated, "tab:red"),
                  ("device", "the device's own fusion", s.device, "tab:gray")) if q is not None]
    return _time_figure(s.t_s, curves, "deg", "orientation error (deg)", f"{s.name}: fused orientation against the truth")


def joint_error_figure(arm: dict) -> bytes:
    names = arm["joint_names"]
    curves = [(name, np.degrees((arm["joints"][:, names.index(name)] - arm["true_joints"][:, names.index(name)]
                                 + np.pi) % (2 * np.pi) - np.pi), None) for name in JOINTS_SHOWN if name in names]
    return _time_figure(arm["t_s"], curves, "deg", "joint angle error (deg)", "joint angles against the truth", 3.5)


def position_error_figure(arm: dict) -> bytes:
    curves = [(name, np.linalg.norm(arm[name] - arm[f"true_{name}"], axis=1) * 100, color)
              for name, color in (("wrist", "tab:purple"), ("elbow", "tab:green"))]
    return _time_figure(arm["t_s"], curves, "cm", "position error (cm)", "elbow and wrist positions against the truth")


def trajectory_figure(arm: dict) -> bytes:
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.8))
    views = (("front (x east, z up)", 0, 2), ("side (y north, z up)", 1, 2), ("top (x east, y north)", 0, 1))
    for ax, (title, i, j) in zip(axes, views):
        for name, color in (("elbow", "tab:green"), ("wrist", "tab:purple")):
            ax.plot(arm[name][:, i], arm[name][:, j], lw=0.6, color=color, label=name)
            if f"true_{name}" in arm:
                ax.plot(arm[f"true_{name}"][:, i], arm[f"true_{name}"][:, j], lw=0.6, color="black", ls=":",
                        label=f"{name}, truth")
        ax.plot([0], [0], "ko", ms=4)
        ax.set(title=title, xlabel="m", ylabel="m")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="lower left")
    fig.suptitle("elbow and wrist trajectories (shoulder at the origin, world frame)")
    return _png(fig)


def calibration_figure(seg: str, raw: dict, block: dict) -> bytes:
    plt = _pyplot()
    from armtrack.calibration.cal_json import apply_sensor

    fig = plt.figure(figsize=(13, 4.4))
    fig.subplots_adjust(wspace=0.35)
    if raw.get("mag") is not None and "magnetometer" in block:
        m = raw["mag"][np.isfinite(raw["mag"]).all(axis=1)]
        before = m - m.mean(axis=0)
        before /= np.median(np.linalg.norm(before, axis=1))
        after = apply_sensor(m, block["magnetometer"], "magnetometer")
        after /= np.median(np.linalg.norm(after, axis=1))
        for pos, (values, title) in enumerate(((before, "magnetometer before (centred on the mean)"),
                                               (after, "after hard and soft iron"))):
            ax = fig.add_subplot(1, 3, pos + 1, projection="3d")
            ax.scatter(values[:, 0], values[:, 1], values[:, 2], s=1, alpha=0.4)
            ax.set_title(title, fontsize=9)
            ax.set_box_aspect((1, 1, 1))
    ax = fig.add_subplot(1, 3, 3)
    t, gyro = raw["t_s"], raw["gyro"]
    if "gyroscope" in block or "accelerometer" in block:
        gyro = apply_sensor(gyro, block.get("gyroscope"), "gyroscope")
    ax.plot(t, np.degrees(np.linalg.norm(gyro, axis=1)), lw=0.6)
    for a, b in raw["static_s"]:
        ax.axvspan(a, b, color="tab:green", alpha=0.25, lw=0)
    ax.set(xlabel="time (s)", ylabel="|rate| (deg/s)", title=f"{len(raw['static_s'])} static intervals found (green)")
    ax.set_yscale("symlog", linthresh=1.0)
    ax.grid(alpha=0.3)
    fig.suptitle(f"{seg}: calibration")
    return _png(fig)


def figure_jobs(data: ReportData) -> list[FigureJob]:
    """Every figure the data supports, to be drawn (:func:`draw_figures`)."""
    jobs: list[FigureJob] = []
    for seg, s in data.segments.items():
        jobs.append(FigureJob(f"epsilon_{seg}", epsilon_figure, (s,)))
        if s.specific_force is not None:
            jobs.append(FigureJob(f"attitude_{seg}", attitude_figure, (s,), cost=2))
        if s.truth is not None and s.fused is not None:
            jobs.append(FigureJob(f"orientation_error_{seg}", orientation_error_figure, (s,)))
    arm = data.arm
    if arm is not None:
        if "true_joints" in arm:
            jobs.append(FigureJob("joint_errors", joint_error_figure, (arm,)))
        if "true_wrist" in arm:
            jobs.append(FigureJob("position_error", position_error_figure, (arm,)))
        jobs.append(FigureJob("trajectories", trajectory_figure, (arm,), cost=4))
    if data.calibration is not None:
        for seg, block in data.calibration["segments"].items():
            if seg in data.raw and block:
                jobs.append(FigureJob(f"calibration_{seg}", calibration_figure, (seg, data.raw[seg], block), cost=3))
    return jobs


def all_figures(data: ReportData) -> dict[str, bytes]:
    """Every figure the data supports, by name."""
    _pyplot()  # once, before a fork: the copy that draws some of them finds it loaded
    return draw_figures(figure_jobs(data))


def load_in_background() -> threading.Thread:
    """matplotlib loaded on another thread (about 0.5 s), while the pass over the recording
    leaves time free; join it before drawing."""
    thread = threading.Thread(target=_pyplot, name="armtrack-matplotlib", daemon=True)
    thread.start()
    return thread
