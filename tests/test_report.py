"""armtrack report and demo: every figure, the summary against the library, the HTML page, batches and pipes."""

from __future__ import annotations

import base64
import csv
import io
import json
import os
import subprocess
import sys
from html.parser import HTMLParser

import numpy as np
import pytest

from armtrack.pipeline.evaluate import evaluate_file
from armtrack.formats.mcap.reader import read_mcap
from armtrack.metrics import observation_tilt_error
from conftest import SAMPLE

PNG = b"\x89PNG\r\n\x1a\n"
G = 9.80665


def _run(runner, cli, *args):
    r = runner.invoke(cli, [str(a) for a in args])
    assert r.exit_code == 0, r.output
    return r


@pytest.fixture(scope="module")
def kinematics_file(tmp_path_factory):
    from click.testing import CliRunner

    from armtrack.cli.main import cli

    runner = CliRunner()
    d = tmp_path_factory.mktemp("report")
    _run(runner, cli, "simulate", "--motion", "fast", "--duration", "20", "--seed", "5", "-q", "-o", d / "sim.mcap")
    (d / "cal.json").write_bytes(read_mcap(d / "sim.mcap", ()).attachment("truth_calibration.json").data)
    _run(runner, cli, "fuse", d / "sim.mcap", "--cal", d / "cal.json", "-q", "-o", d / "fused.mcap")
    _run(runner, cli, "kinematics", d / "fused.mcap", "-q", "-o", d / "arm.mcap")
    return d


class _Images(HTMLParser):
    def __init__(self):
        super().__init__()
        self.images, self.tables = [], 0

    def handle_starttag(self, tag, attrs):
        if tag == "img":
            self.images.append(dict(attrs))
        elif tag == "table":
            self.tables += 1


def test_report_has_every_figure_and_a_self_contained_page(kinematics_file, runner, cli):
    import matplotlib.image as mpimg

    d = kinematics_file
    r = _run(runner, cli, "report", d / "arm.mcap", "-o", d / "rep", "--pdf")
    assert r.stderr.splitlines()[0] == f"report: {d / 'rep' / 'index.html'} (11 figures)"
    names = sorted(p.name for p in (d / "rep").iterdir())
    expected = [f"{k}_{s}.png" for k in ("attitude", "calibration", "epsilon", "orientation_error")
                for s in ("forearm", "upper_arm")] + ["joint_errors.png", "position_error.png", "trajectories.png"]
    assert sorted(n for n in names if n.endswith(".png")) == sorted(expected)
    assert {"index.html", "summary.csv", "summary.json", "report.pdf"} <= set(names)
    parser = _Images()
    parser.feed((d / "rep" / "index.html").read_text())
    assert len(parser.images) == 11 and parser.tables >= 3
    for img in parser.images:
        assert img["src"].startswith("data:image/png;base64,")
        data = base64.b64decode(img["src"].split(",", 1)[1])
        assert data[:8] == PNG and len(data) > 5000
        pixels = mpimg.imread(io.BytesIO(data), format="png")
        assert pixels.shape[0] > 200 and pixels.shape[1] > 400 and pixels.std() > 0.01  # not blank
    assert (d / "rep" / "report.pdf").read_bytes()[:5] == b"%PDF-"


def test_summary_equals_what_the_library_computes(kinematics_file, runner, cli):
    d = kinematics_file
    _run(runner, cli, "report", d / "arm.mcap", "-o", d / "rep2", "-q")
    summary = json.loads((d / "rep2" / "summary.json").read_text())
    rec = read_mcap(d / "arm.mcap", None)
    ev = evaluate_file(d / "arm.mcap")
    rows = dict(ev.rows)
    for seg in ("upper_arm", "forearm"):
        s = summary["segments"][seg]
        fusion = rec.topic(f"/{seg}/fusion")
        assert s["epsilon_raw_peak_g"] == pytest.approx(float(np.abs(fusion["epsilon_raw"]).max()) / G, rel=1e-12)
        assert s["epsilon_compensated_rms_g"] == pytest.approx(
            float(np.sqrt(np.mean(fusion["epsilon_compensated"] ** 2))) / G, rel=1e-6)
        truth = rec.topic(f"/truth/{seg}/orientation")["quaternion"]
        # the specific force as fused: the raw accelerometer corrected as cal.json says, matrix @ (raw - bias)
        block = json.loads((d / "cal.json").read_text())["segments"][seg]["accelerometer"]
        raw_acc = rec.topic(f"/{seg}/imu")["linear_acceleration"]
        specific_force = (raw_acc - np.asarray(block["bias"])) @ np.asarray(block["matrix"]).T
        raw = np.degrees(observation_tilt_error(specific_force, truth))
        assert s["observation_error_raw_peak_deg"] == pytest.approx(raw.max(), rel=1e-9)
        assert s["orientation_compensated_rmse_deg"] == pytest.approx(rows[f"/{seg}/orientation"].total_rmse_deg)
        assert s["orientation_uncompensated_peak_deg"] == pytest.approx(
            rows[f"/{seg}/orientation/uncompensated"].total_peak_deg)
        # the paper's comparison: compensation removes the motion acceleration
        assert s["epsilon_compensated_peak_g"] < 0.1 < s["epsilon_raw_peak_g"]
        assert s["observation_error_compensated_peak_deg"] < s["observation_error_raw_peak_deg"] / 5
    assert summary["positions"]["/arm/wrist"]["rmse_cm"] == pytest.approx(dict(ev.positions)["/arm/wrist"].rmse_m * 100)
    assert summary["joints"]["elbow_flexion"]["rmse_deg"] == pytest.approx(dict(ev.joints)["elbow_flexion"].rmse_deg)
    with open(d / "rep2" / "summary.csv") as f:
        table = list(csv.DictReader(f))
    row = next(r for r in table if r["scope"] == "forearm" and r["quantity"] == "epsilon_raw_peak_g")
    assert float(row["value"]) == pytest.approx(summary["segments"]["forearm"]["epsilon_raw_peak_g"])


def test_report_of_a_single_real_imu(tmp_path, runner, cli):
    _run(runner, cli, "fuse", SAMPLE, "-q", "-o", tmp_path / "broad.mcap")
    r = _run(runner, cli, "report", tmp_path / "broad.mcap", "-o", tmp_path / "rep")
    assert r.stderr.startswith(f"report: {tmp_path / 'rep' / 'index.html'} (3 figures)")
    assert sorted(p.name for p in (tmp_path / "rep").glob("*.png")) == [
        "attitude_forearm.png", "epsilon_forearm.png", "orientation_error_forearm.png"]


def test_report_bad_inputs(kinematics_file, tmp_path, runner, cli):
    d = kinematics_file
    r = runner.invoke(cli, ["report", str(d / "sim.mcap"), "-o", str(tmp_path / "rep")])
    assert r.exit_code == 1 and "has no /<segment>/fusion topic: run armtrack fuse on it first" in r.stderr
    assert not (tmp_path / "rep").exists()
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    r = runner.invoke(cli, ["report", str(d / "arm.mcap"), "-o", str(other)])
    assert r.exit_code == 1 and "exists and is not an armtrack report folder" in r.stderr
    assert (other / "notes.txt").read_text() == "keep me" and len(list(tmp_path.iterdir())) == 1


def test_fuse_and_report_several_files_in_parallel(kinematics_file, tmp_path, runner, cli):
    d = kinematics_file
    inputs = tmp_path / "in"
    inputs.mkdir()
    for name in ("a", "b"):
        (inputs / f"{name}.mcap").write_bytes((d / "sim.mcap").read_bytes())
    r = _run(runner, cli, "fuse", inputs, "--cal", d / "cal.json", "--jobs", "2", "-o", tmp_path / "fused")
    assert sorted(p.name for p in (tmp_path / "fused").iterdir()) == ["a.mcap", "b.mcap", "batch.csv", "batch.json"]
    assert r.stderr.startswith(f"{inputs / 'a.mcap'}:\nforearm: 2000 samples, compensated")
    single = read_mcap(d / "fused.mcap", ["/forearm/orientation"]).topic("/forearm/orientation")["quaternion"]
    batch = read_mcap(tmp_path / "fused" / "b.mcap", ["/forearm/orientation"]).topic("/forearm/orientation")["quaternion"]
    np.testing.assert_array_equal(batch, single)
    _run(runner, cli, "report", tmp_path / "fused", "-j", "2", "-q", "-o", tmp_path / "reports")
    assert sorted(p.name for p in (tmp_path / "reports").iterdir()) == ["a", "b", "batch.csv", "batch.json",
                                                                        "index.html"]
    assert (tmp_path / "reports" / "b" / "index.html").exists()
    r = runner.invoke(cli, ["fuse", str(inputs / "a.mcap"), str(tmp_path / "missing.mcap"), "--cal", str(d / "cal.json"),
                            "-q", "-o", str(tmp_path / "f2")])
    assert r.exit_code == 1 and r.stderr.endswith(
        f"Error: 1 of 2 files failed, the others are done; per file in {tmp_path / 'f2' / 'batch.csv'}\n")
    assert (tmp_path / "f2" / "a.mcap").exists()  # the good one is not lost


def test_a_shell_pipeline_from_a_simulated_stream(tmp_path):
    """simulate (standing in for capture) | fuse | kinematics, through pipes, as the docs show."""
    exe = f"{sys.executable} -m armtrack.cli.main"
    sim = tmp_path / "sim.mcap"
    # run from tmp_path, not the checkout: its source folder armtrack/ is not the installed package
    subprocess.run(f"{exe} simulate --motion fast --duration 10 --seed 2 -q -o {sim}", shell=True, check=True,
                   cwd=tmp_path)
    (tmp_path / "cal.json").write_bytes(read_mcap(sim, ()).attachment("truth_calibration.json").data)
    cmd = (f"{exe} simulate --motion fast --duration 10 --seed 2 -q -o - | {exe} fuse - --cal {tmp_path / 'cal.json'} "
           f"-q -o - | {exe} kinematics - -q -o {tmp_path / 'arm.mcap'}")
    p = subprocess.run(cmd, shell=True, capture_output=True, timeout=300, env=dict(os.environ), cwd=tmp_path)
    assert p.returncode == 0, p.stderr.decode()
    rec = read_mcap(tmp_path / "arm.mcap", None)
    assert {"/arm/wrist", "/forearm/orientation", "/upper_arm/imu", "/truth/arm/wrist"} <= set(rec.topics)
    assert dict(evaluate_file(tmp_path / "arm.mcap").positions)["/arm/wrist"].rmse_m < 0.01


def test_demo_runs_the_whole_pipeline(tmp_path, runner, cli):
    r = _run(runner, cli, "demo", "-o", tmp_path / "demo")
    lines = r.output.splitlines()
    assert lines[0] == f"Report: {tmp_path / 'demo' / 'report' / 'index.html'}"
    assert lines[2] == "The paper's headline (Zhang et al. 2010, Figs. 6-7) beside this run:"
    assert lines[4].startswith("peak |epsilon|, raw                    about 0.7 g")
    for name in ("raw.mcap", "cal.json", "calibrated.mcap", "fused.mcap", "arm.mcap", "report/index.html",
                 "two_clocks/upper_arm.mcap", "two_clocks/forearm.mcap", "two_clocks/merged.mcap"):
        assert (tmp_path / "demo" / name).exists(), name
    # the two-clock part: the merge recovers the forearm's clock (true: +3.7 s, +60 ppm)
    assert lines[-3] == f"Two sensors, two clocks ({tmp_path / 'demo' / 'two_clocks'}), merged on the taps:"
    offset = float(lines[-2].split("recovered ")[1].rstrip(" s"))
    drift = float(lines[-1].split("recovered ")[1].rstrip(" ppm"))
    assert abs(offset - 3.7) < 0.005 and abs(drift - 60.0) < 5.0
    summary = json.loads((tmp_path / "demo" / "report" / "summary.json").read_text())
    for seg in ("upper_arm", "forearm"):
        assert summary["segments"][seg]["epsilon_compensated_peak_g"] <= 0.1
    assert summary["positions"]["/arm/wrist"]["rmse_cm"] <= 1.0
