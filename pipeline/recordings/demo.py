"""``armtrack demo``: the whole pipeline on a simulated paper-like session, ending in a report.

simulate (the paper's hardware, a session with a compact calibration, then fast and slow arm
motion) -> calibrate fit and apply -> fuse --compensation both -> kinematics -> report. Then two
sensors on two clocks: a short pair of files, one per module, each on its own clock and tapped
together at the start and the end (``simulate --split-clocks --sync-taps``) -> ``merge --sync
tap``, the clock it recovers beside the true one. Every step is the library call its command
makes; the files stay in the folder for a look afterwards.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from armtrack.errors import ArmtrackError
from armtrack.simulation.simulator import SimulationSettings, simulate
from armtrack.pipeline.calibrate.run import apply_file, fit_file
from armtrack.pipeline.fuse import fuse_file
from armtrack.pipeline.kinematics import kinematics_file
from armtrack.pipeline.report.write import ReportResult, report_file
from armtrack.pipeline.recordings.merge import MergeReport, merge_files
from armtrack.pipeline.recordings.simulate import TAP_MARGIN_S, add_taps, write_simulation, write_split_simulation

STEPS = ("simulate", "calibrate fit", "calibrate apply", "fuse", "kinematics", "report", "merge")
#: the forearm's clock in the two-clock part: offset s, drift ppm (the upper arm's is the reference)
TWO_CLOCKS = {"forearm": (3.7, 60.0)}


@dataclass
class DemoResult:
    directory: str
    report: ReportResult
    merge: MergeReport | None = None

    def to_text(self) -> str:
        s = self.report.summary["segments"]
        lines = [f"Report: {os.path.join(self.directory, 'report', 'index.html')}", "",
                 "The paper's headline (Zhang et al. 2010, Figs. 6-7) beside this run:",
                 f"{'':34}{'paper':>16}{'upper arm':>12}{'forearm':>12}"]

        def row(label, paper, key, fmt):
            values = [fmt.format(s[seg][key]) if key in s.get(seg, {}) else "-" for seg in ("upper_arm", "forearm")]
            lines.append(f"{label:34}{paper:>16}{values[0]:>12}{values[1]:>12}")

        row("peak |epsilon|, raw", "about 0.7 g", "epsilon_raw_peak_g", "{:.2f} g")
        row("peak |epsilon|, compensated", "<= 0.1 g", "epsilon_compensated_peak_g", "{:.3f} g")
        row("accelerometer attitude, raw", "20 / 50 deg", "observation_error_raw_peak_deg", "{:.1f} deg")
        row("accelerometer attitude, comp.", "-", "observation_error_compensated_peak_deg", "{:.1f} deg")
        row("fused orientation RMSE, comp.", "-", "orientation_compensated_rmse_deg", "{:.2f} deg")
        row("fused orientation RMSE, uncomp.", "-", "orientation_uncompensated_rmse_deg", "{:.2f} deg")
        positions = self.report.summary.get("positions", {})
        if "/arm/wrist" in positions:
            lines.append(f"{'wrist position RMSE':34}{'-':>16}{positions['/arm/wrist']['rmse_cm']:>10.2f} cm")
        if self.merge is not None:
            clock = self.merge.files[1].clock
            offset, drift = TWO_CLOCKS["forearm"]
            lines += ["", f"Two sensors, two clocks ({os.path.join(self.directory, 'two_clocks')}), merged on the taps:",
                      f"{'forearm clock offset':34}{'true':>16}{offset:>+11.6f} s, recovered {clock.offset_s:+.6f} s",
                      f"{'forearm clock drift':34}{'true':>16}{drift:>+9.2f} ppm, recovered {clock.drift_ppm:+.2f} ppm"]
        return "\n".join(lines)


def run_demo(directory: str = "armtrack-demo", *, seed: int = 1, duration_s: float = 60.0,
             progress=None) -> DemoResult:
    """Run every stage into ``directory`` (created if needed); ``progress(step)`` as it goes."""
    progress = progress or (lambda step: None)
    if os.path.exists(directory) and not os.path.isdir(directory):
        raise ArmtrackError(f"{directory} is a file: give a folder for the demo with -o")
    os.makedirs(directory, exist_ok=True)

    def path(name):
        return os.path.join(directory, name)

    progress("simulating a 96 s session of the paper's two sensor modules")
    write_simulation(simulate(SimulationSettings(motion="session", duration_s=duration_s, seed=seed)), path("raw.mcap"))
    progress("calibrating (gyro, accelerometer, magnetometer)")
    fit_file(path("raw.mcap"), path("cal.json"))
    apply_file(path("raw.mcap"), path("calibrated.mcap"), path("cal.json"))
    progress("fusing, with and without lever-arm compensation")
    fuse_file(path("calibrated.mcap"), path("fused.mcap"), compensation="both")
    progress("computing the arm's kinematics")
    kinematics_file(path("fused.mcap"), path("arm.mcap"))
    progress("drawing the report")
    report = report_file(path("arm.mcap"), path("report"))
    progress("two sensors on two clocks: simulating their files, merging them on the taps")
    pair = simulate(SimulationSettings(motion="swing", duration_s=30.0, seed=seed, profile="modern"))
    add_taps(pair, [TAP_MARGIN_S, pair.duration_s - TAP_MARGIN_S], _accel_range("modern"))
    files = write_split_simulation(pair, path("two_clocks"), TWO_CLOCKS)
    merged = merge_files([files["upper_arm"], files["forearm"]], path("two_clocks/merged.mcap"), sync="tap")
    return DemoResult(directory, report, merged)


def _accel_range(profile: str) -> float:
    from armtrack.device.profiles import PROFILES

    return PROFILES[profile].accel.range
