"""Floors on the twelve BROAD dev trials (../shared/data/broad; Laidig et al., Data 6(7):72, 2021).

Mean total RMSE (deg, the benchmark's metric over the movement samples) of the free-IMU settings,
per class and per trial, a little above what bench/bench_broad.py measured when written (issue
26: forward 2.09, smoother 1.68; VQF 2.93, offlineVQF 2.52 in the same run; then with impacts
left out of the tilt, forward 2.08 and smoother 1.67, the tapping class 4.02 / 3.56; then with
the heading's tilt coupling, forward 2.03, its undisturbed class 1.63); and the smoother no
worse than the forward filter by more than 0.05 deg on any trial.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from armtrack.fusion import FusionSettings, estimate_orientation
from armtrack.metrics import evaluate_orientation
from conftest import BROAD_DIR

TRIALS = sorted(BROAD_DIR.glob("*.csv.gz"))
#: class -> (forward, smoother) mean total RMSE floors, deg
FLOORS = {"undisturbed": (1.70, 1.40), "tapping/vibration": (4.1, 3.65), "magnet": (1.8, 1.35), "all": (2.08, 1.72)}


def _class(name: str) -> str:
    n = int(name[:2])
    return "undisturbed" if n <= 23 else "tapping/vibration" if n <= 27 else "magnet"


def _total(path, smoother: bool) -> float:
    d = pd.read_csv(path)
    t = d["t"].to_numpy(float)
    col = lambda *c: np.ascontiguousarray(d[list(c)].to_numpy(float))  # noqa: E731
    r = estimate_orientation(t, col("gyr_x", "gyr_y", "gyr_z"), col("acc_x", "acc_y", "acc_z"),
                             col("mag_x", "mag_y", "mag_z") * 1e-6, settings=FusionSettings.free_imu(),
                             smoother=smoother)
    t_ns = np.rint(t * 1e9).astype(np.int64)
    return evaluate_orientation(t_ns, r.q, t_ns, col("gt_qw", "gt_qx", "gt_qy", "gt_qz"),
                                mask=d["movement"].to_numpy() > 0.5).total_rmse_deg


@pytest.mark.slow
@pytest.mark.skipif(len(TRIALS) < 12, reason="the twelve BROAD trials (../shared/data/broad) are not here")
def test_broad_dev_set_floor():
    totals = {p.name[:2]: (_total(p, False), _total(p, True)) for p in TRIALS}
    for c, (fwd, smo) in FLOORS.items():
        ts = [t for t in totals if c == "all" or _class(t) == c]
        f, s = (float(np.mean([totals[t][i] for t in ts])) for i in (0, 1))
        assert f <= fwd and s <= smo, (c, f, s)
    worse = {t: round(s - f, 3) for t, (f, s) in totals.items() if s > f + 0.05}
    assert not worse, worse
