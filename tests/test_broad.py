"""The BROAD preset against the benchmark's own CSV files (real data), and the bundled sample."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from armtrack.formats.tables.csv_import import BROAD, import_csv
from armtrack.formats.mcap.reader import read_mcap
from conftest import BROAD_DIR, SAMPLE

TRIAL = BROAD_DIR / "02_undisturbed_slow_rotation_B.csv.gz"


@pytest.mark.slow
@pytest.mark.skipif(not TRIAL.exists(), reason="the BROAD trials (../shared/data/broad) are not here")
def test_full_trial_imports_exactly(tmp_path):
    out = tmp_path / "trial02.mcap"
    report = import_csv(str(TRIAL), BROAD, "forearm", out)
    table = pd.read_csv(TRIAL)
    assert report.samples == len(table)
    rec = read_mcap(out, None)
    imu, mag = rec.topic("/forearm/imu"), rec.topic("/forearm/mag")
    np.testing.assert_array_equal(imu.t, np.rint(table["t"].to_numpy() * 1e9).astype(np.int64))
    np.testing.assert_array_equal(imu["angular_velocity"], table[["gyr_x", "gyr_y", "gyr_z"]].to_numpy())
    np.testing.assert_array_equal(imu["linear_acceleration"], table[["acc_x", "acc_y", "acc_z"]].to_numpy())
    np.testing.assert_array_equal(mag["magnetic_field"], table[["mag_x", "mag_y", "mag_z"]].to_numpy() * 1e-6)
    ok = table[["gt_qw", "gt_qx", "gt_qy", "gt_qz"]].notna().all(axis=1).to_numpy()
    truth = rec.topic("/truth/forearm/orientation")
    assert len(truth) == ok.sum()
    q = table.loc[ok, ["gt_qw", "gt_qx", "gt_qy", "gt_qz"]].to_numpy()
    np.testing.assert_allclose(truth["quaternion"], q / np.linalg.norm(q, axis=1)[:, None], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(rec.topic("/truth/forearm/movement")["data"], table["movement"].to_numpy() > 0.5)


def test_sample_log_is_physically_plausible():
    """The bundled excerpt: real gravity and field magnitudes, and the reference maps gravity up."""
    rec = read_mcap(SAMPLE, None)
    imu = rec.topic("/forearm/imu")
    assert len(imu) == 21429 and imu.strings["frame_id"] == "forearm"
    rest = ~rec.topic("/truth/forearm/movement")["data"]
    g = np.linalg.norm(imu["linear_acceleration"][rest], axis=1)
    assert abs(np.median(g) - 9.81) < 0.05
    b = np.linalg.norm(rec.topic("/forearm/mag")["magnetic_field"], axis=1)
    assert 30e-6 < np.median(b) < 60e-6  # raw (uncalibrated) field, tesla
    # the optical reference rotates the resting specific force onto +z (ENU up)
    truth = rec.topic("/truth/forearm/orientation")
    idx = np.searchsorted(imu.t, truth.t)
    sel = rest[idx]
    w, x, y, z = truth["quaternion"][sel].T
    a = imu["linear_acceleration"][idx[sel]]
    # third row of the rotation matrix of q: the world z component of R a
    up = 2 * (x * z - w * y) * a[:, 0] + 2 * (y * z + w * x) * a[:, 1] + (1 - 2 * (x * x + y * y)) * a[:, 2]
    assert abs(np.median(up) - 9.81) < 0.1
