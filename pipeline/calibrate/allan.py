"""``armtrack calibrate allan``: the gyroscope's Allan deviation from a still recording, as a plot."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtrack.errors import ArmtrackError
from armtrack.formats.output import atomic_output
from armtrack.pipeline.engine.stage_io import read_input
from armtrack.calibration.allan import AllanDeviation, allan_deviation
from armtrack.calibration.static_intervals import static_intervals

AXES = "xyz"


@dataclass
class AllanReport:
    segment: str
    seconds: float
    allan: AllanDeviation

    def to_text(self) -> str:
        arw = np.degrees(self.allan.angle_random_walk) * 60  # deg/sqrt(h)
        bi = np.degrees(self.allan.bias_instability) * 3600  # deg/h
        return (f"{self.segment} gyroscope, {self.seconds:.0f} s still: angle random walk "
                f"[{', '.join(f'{v:.3f}' for v in arw)}] deg/sqrt(h), bias instability "
                f"[{', '.join(f'{v:.1f}' for v in bi)}] deg/h (x, y, z)")


def allan_file(source, segment: str | None, output, whole: bool = False, segment_map=()) -> AllanReport:
    """Allan deviation of ``segment``'s gyro over its longest still interval (or the whole file).

    segment_map: ``--segment`` values (:mod:`armtrack.pipeline.engine.segments`).
    """
    rec = read_input(source, lambda t: t.endswith("/imu") and not t.startswith("/truth/"), segment_map)
    segments = sorted(rec.segments)
    if segment is None:
        segment = segments[0]
    if segment not in segments:
        raise ArmtrackError(f"{rec.source} has no /{segment}/imu (it has {', '.join(segments)}); choose with --segment")
    imu = rec.topic(f"/{segment}/imu")
    t, gyro = imu.t / 1e9, imu["angular_velocity"]
    if not whole:
        iv = static_intervals(t, gyro, imu["linear_acceleration"])
        if not len(iv):
            raise ArmtrackError(f"/{segment}/imu has no still interval: record the sensor lying still, or pass --whole")
        k = int(np.argmax(iv.stop - iv.start))
        t, gyro = t[iv.start[k]:iv.stop[k]], gyro[iv.start[k]:iv.stop[k]]
    if len(t) < 2:
        raise ArmtrackError(f"/{segment}/imu has too few samples for an Allan deviation")
    dt = float(np.median(np.diff(t)))
    allan = allan_deviation(gyro, dt)
    report = AllanReport(segment, float(t[-1] - t[0]), allan)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=120)
    for i in range(3):
        ax.loglog(allan.tau, np.degrees(allan.adev[:, i]) * 3600, label=f"{AXES[i]}")
    ax.set_xlabel("averaging time tau (s)")
    ax.set_ylabel("Allan deviation (deg/h)")
    ax.set_title(f"{segment} gyroscope, {report.seconds:.0f} s still")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(title="axis")
    with atomic_output(output) as f:
        fig.savefig(f, format="png")
    plt.close(fig)
    return report
