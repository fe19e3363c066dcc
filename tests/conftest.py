"""Shared fixtures: small recordings written with armtrack's writer, and a CLI runner."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from armtrack.formats.mcap.writer import McapWriter, WriterSettings

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "sample_logs" / "broad_09_excerpt.mcap"
BROAD_DIR = REPO.parent / "shared" / "data" / "broad"


def write_two_imus(path, n=2000, rate_hz=200.0, seed=0, settings=None, start_ns=1_000_000_000):
    """Two IMUs (imu + mag topics each) at a fixed rate, seeded; returns the columns written."""
    rng = np.random.default_rng(seed)
    t = start_ns + np.rint(np.arange(n) * 1e9 / rate_hz).astype(np.int64)
    written = {}
    with open(path, "wb") as f:
        w = McapWriter(f, settings or WriterSettings(chunk_size=64 * 1024))
        for seg in ("upper_arm", "forearm"):
            imu = {
                "t": t,
                "angular_velocity": rng.normal(0, 0.5, (n, 3)),
                "linear_acceleration": rng.normal(0, 0.3, (n, 3)) + [0, 0, 9.81],
            }
            mag = {"t": t + 1_000_000, "magnetic_field": rng.normal(0, 5e-6, (n, 3)) + [0, 2e-5, -4e-5]}
            w.write_topic(f"/{seg}/imu", "sensor_msgs/msg/Imu", imu, frame_id=seg)
            w.write_topic(f"/{seg}/mag", "sensor_msgs/msg/MagneticField", mag, frame_id=seg)
            written[f"/{seg}/imu"] = imu
            written[f"/{seg}/mag"] = mag
        w.add_metadata("armtrack.capture", {"device": "test", "rate_hz": str(rate_hz)})
        w.add_attachment("arm.json", b'{"upper_arm_length": 0.3}')
        w.finish()
    return written


class NonSeekable(io.RawIOBase):
    """A pipe-like stream (no seek, no tell), as stdin is."""

    def __init__(self, data: bytes):
        self._b = io.BytesIO(data)

    def readable(self):
        return True

    def seekable(self):
        return False

    def readinto(self, b):
        chunk = self._b.read(len(b))
        b[: len(chunk)] = chunk
        return len(chunk)


def rechunk(src, dst, chunk_size=16 * 1024):
    """The same recording in small chunks (so that a short file streams in many steps)."""
    from armtrack.formats.mcap.reader import read_mcap

    rec = read_mcap(src, (), raw=True)
    with open(dst, "wb") as f:
        w = McapWriter(f, WriterSettings(chunk_size=chunk_size))
        w.copy_recording(rec)
        w.finish()


def simulate_to(folder, *args: str):
    """``armtrack simulate ARGS -q -o folder/sim.mcap``, and its truth calibration as folder/cal.json:
    (the recording's path, the calibration's)."""
    from armtrack.cli.main import cli
    from armtrack.formats.mcap.reader import read_mcap

    sim, cal = Path(folder) / "sim.mcap", Path(folder) / "cal.json"
    r = CliRunner().invoke(cli, ["simulate", *args, "-q", "-o", str(sim)])
    assert r.exit_code == 0, r.output
    cal.write_bytes(read_mcap(sim, ()).attachment("truth_calibration.json").data)
    return sim, cal


@pytest.fixture
def recording(tmp_path):
    path = tmp_path / "two_imus.mcap"
    written = write_two_imus(path)
    return path, written


@pytest.fixture
def runner():
    return CliRunner()


@pytest.fixture
def cli():
    from armtrack.cli.main import cli as group

    return group
