"""armtrack merge: two sensors, two files, two clocks. Round trips on simulated split recordings
(tap and motion, with drift) against the clocks the simulator used, the merged file's fused and
kinematics figures against the single-clock file's, and every bad case's one Error: line."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from armtrack.cli.main import cli
from armtrack.formats.mcap.reader import read_mcap
from armtrack.pipeline.evaluate import evaluate_file

RATE = 200.0
SAMPLE_S = 1 / RATE


def _invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def _ok(*args):
    r = _invoke(*args)
    assert r.exit_code == 0, r.output
    return r


def true_relative(clocks: dict[str, tuple[float, float]]) -> tuple[float, float]:
    """The forearm's clock against the upper arm's, as merge reports it (offset at the upper
    arm's first stamp, s; drift, ppm), from the simulator's clocks."""
    o_u, d_u = clocks.get("upper_arm", (0.0, 0.0))
    o_f, d_f = clocks.get("forearm", (0.0, 0.0))
    rate = (1 + d_f * 1e-6) / (1 + d_u * 1e-6)
    # t_f = o_f + t (1 + d_f), t_u = o_u + t (1 + d_u): at the upper arm's first stamp (t = 0)
    return o_f - o_u, (rate - 1) * 1e6


def _merged_clock(path) -> dict:
    rec = read_mcap(path, ())
    files = json.loads(rec.metadata_records("armtrack.merge")[0]["files"])
    return next(f for f in files if f["method"] != "reference")


@pytest.fixture(scope="module")
def pairs(tmp_path_factory):
    """Split recordings of 3 min of fast motion with taps, on three clock pairs, and the
    single-clock recording of the same seed."""
    d = tmp_path_factory.mktemp("merge")
    common = ["--motion", "swing+fast", "--duration", "90", "--rate", RATE, "--profile", "modern", "--seed", 4,
              "--sync-taps", "-q"]
    _ok("simulate", *common, "-o", d / "single.mcap")
    cases = {"a": {"forearm": (9.7, 100.0)}, "b": {"upper_arm": (10.0, 0.0), "forearm": (0.25, -80.0)},
             "c": {"upper_arm": (3.0, 35.0), "forearm": (0.5, -60.0)}}
    for name, clocks in cases.items():
        _ok("simulate", *common, "--split-clocks", *(a for seg, (o, p) in clocks.items()
                                                      for a in ("--clock", f"{seg}={o},{p}")), "-o", d / name)
    return d, cases


@pytest.mark.parametrize("case", ["a", "b", "c"])
@pytest.mark.parametrize("sync", ["tap", "motion"])
def test_the_clocks_are_recovered(pairs, case, sync):
    d, cases = pairs
    out = d / f"merged_{case}_{sync}.mcap"
    r = _ok("merge", d / case / "upper_arm.mcap", d / case / "forearm.mcap", "--sync", sync, "-o", out)
    offset, drift = true_relative(cases[case])
    got = _merged_clock(out)
    assert abs(got["offset_s"] - offset) < SAMPLE_S  # the goal: within one sample period
    assert abs(got["drift_ppm"] - drift) < 5.0  # the goal: within 5 ppm
    assert got["residual_ms"] < 2.0
    assert r.stderr.splitlines()[0] == f"{d / case / 'upper_arm.mcap'}: upper_arm (7 topics): the reference clock"
    assert r.stderr.splitlines()[1].startswith(f"{d / case / 'forearm.mcap'}: forearm (4 topics): offset ")
    # the stamps, mapped back, are the simulation's true ones (those of the single-clock file)
    single = read_mcap(d / "single.mcap", ["/forearm/imu"]).topic("/forearm/imu").t
    merged = read_mcap(out, ["/forearm/imu", "/upper_arm/imu"])
    o_u, d_u = cases[case].get("upper_arm", (0.0, 0.0))
    shift = float(merged.metadata_records("armtrack.merge")[0]["shift_s"]) * 1e9  # none before the clock's zero
    err_s = (merged.topic("/forearm/imu").t - shift - (o_u * 1e9 + single * (1 + d_u * 1e-6))) / 1e9
    assert np.abs(err_s).max() < SAMPLE_S
    np.testing.assert_array_equal(merged.topic("/forearm/imu")["angular_velocity"],
                                  read_mcap(d / case / "forearm.mcap", ["/forearm/imu"]).topic("/forearm/imu")[
                                      "angular_velocity"])  # nothing resampled


def test_the_merged_file_fuses_and_tracks_as_the_single_clock_one(pairs):
    d, _ = pairs
    merged = d / "merged_a_tap.mcap"
    if not merged.exists():
        _ok("merge", d / "a" / "upper_arm.mcap", d / "a" / "forearm.mcap", "--sync", "tap", "-o", merged)
    figures = {}
    for name, src in (("single", d / "single.mcap"), ("merged", merged)):
        cal = d / f"cal_{name}.json"
        cal.write_bytes(read_mcap(src, ()).attachment("truth_calibration.json").data)
        _ok("fuse", src, "--cal", cal, "-q", "-o", d / f"fused_{name}.mcap")
        _ok("kinematics", d / f"fused_{name}.mcap", "-q", "-o", d / f"arm_{name}.mcap")
        ev = evaluate_file(d / f"arm_{name}.mcap")
        figures[name] = {**{t: e.total_rmse_deg for t, e in ev.rows}, **{t: e.rmse_m for t, e in ev.positions}}
    for key, value in figures["single"].items():
        if value is not None:
            assert figures["merged"][key] == pytest.approx(value, rel=0.10), key  # the goal: within 10 %


def test_clocks_given_by_hand(pairs):
    d, cases = pairs
    offset, drift = true_relative(cases["a"])
    out = d / "by_hand.mcap"
    r = _ok("merge", d / "a" / "upper_arm.mcap", d / "a" / "forearm.mcap", "--offset", f"forearm={offset}",
            "--drift", f"forearm={drift}", "-o", out)
    assert f"offset {offset:+.6f} s, drift {drift:+.2f} ppm (as given)" in r.stderr
    # the reference may be the forearm's file
    r = _ok("merge", d / "a" / "upper_arm.mcap", d / "a" / "forearm.mcap", "--sync", "tap", "--reference", "forearm",
            "-o", d / "ref_forearm.mcap")
    got = _merged_clock(d / "ref_forearm.mcap")
    assert got["source"].endswith("upper_arm.mcap") and abs(got["offset_s"] + offset) < SAMPLE_S


def test_the_merged_file_says_where_each_topic_came_from(pairs):
    d, _ = pairs
    out = d / "merged_a_tap.mcap"
    if not out.exists():
        _ok("merge", d / "a" / "upper_arm.mcap", d / "a" / "forearm.mcap", "--sync", "tap", "-o", out)
    rec = read_mcap(out, ())
    files = json.loads(rec.metadata_records("armtrack.merge")[0]["files"])
    assert [f["segments"] for f in files] == [["upper_arm"], ["forearm"]]
    assert "/truth/arm/elbow" in files[0]["topics"] and "/forearm/imu" in files[1]["topics"]
    assert sorted(rec.channels) == sorted(files[0]["topics"] + files[1]["topics"])
    assert [a.name for a in rec.attachments] == ["truth_calibration.json", "arm.json"]  # shared: kept once
    assert [v["stage"] for v in rec.metadata_records("armtrack.provenance")] == ["simulate", "simulate", "merge"]


def _no_output(tmp_path):
    return not any(p.name.startswith("out") or p.name.startswith(".out") for p in tmp_path.iterdir())


def test_a_segment_in_both_files(pairs, tmp_path):
    d, _ = pairs
    r = _invoke("merge", d / "single.mcap", d / "a" / "forearm.mcap", "--sync", "tap", "-o", tmp_path / "out.mcap")
    assert r.exit_code == 1 and r.stderr == (
        f"Error: segment forearm is in both {d / 'single.mcap'} and {d / 'a' / 'forearm.mcap'}: each segment must "
        f"come from one recording (import one of them with another --segment name)\n")
    assert _no_output(tmp_path)


def test_no_tap_found(pairs, tmp_path):
    d, _ = pairs
    quiet = tmp_path / "quiet"
    _ok("simulate", "--motion", "swing+fast", "--duration", "60", "--profile", "modern", "--seed", 4, "--split-clocks",
        "-q", "-o", quiet)
    r = _invoke("merge", quiet / "upper_arm.mcap", quiet / "forearm.mcap", "--sync", "tap", "-o", tmp_path / "out.mcap")
    assert r.exit_code == 1 and r.stderr == (
        f"Error: --sync tap: found 0 taps in {quiet / 'upper_arm.mcap'}; tap the sensors together sharply at the start "
        f"and at the end, or use --sync motion, or give --offset SEG=S and --drift SEG=PPM\n")
    assert _no_output(tmp_path)


def test_too_little_common_motion(tmp_path):
    still = tmp_path / "still"
    _ok("simulate", "--motion", "static", "--duration", "60", "--profile", "modern", "--seed", 1, "--split-clocks",
        "-q", "-o", still)
    r = _invoke("merge", still / "upper_arm.mcap", still / "forearm.mcap", "--sync", "motion", "-o", tmp_path / "out.mcap")
    assert r.exit_code == 1
    assert r.stderr.startswith(f"Error: --sync motion: too little common motion between {still / 'upper_arm.mcap'} "
                               f"and {still / 'forearm.mcap'} (0 of ")
    assert r.stderr.endswith("or use --sync tap, or give --offset SEG=S and --drift SEG=PPM\n")
    assert _no_output(tmp_path)


def test_no_overlap_in_time(pairs, tmp_path):
    d, _ = pairs
    r = _invoke("merge", d / "a" / "upper_arm.mcap", d / "a" / "forearm.mcap", "--offset", "forearm=500",
                "-o", tmp_path / "out.mcap")
    assert r.exit_code == 1
    assert r.stderr.startswith(f"Error: {d / 'a' / 'forearm.mcap'} does not overlap {d / 'a' / 'upper_arm.mcap'} in "
                               f"time once aligned (offset +500.000 s)")
    assert _no_output(tmp_path)


def test_no_alignment_asked(pairs, tmp_path):
    d, _ = pairs
    r = _invoke("merge", d / "a" / "upper_arm.mcap", d / "a" / "forearm.mcap", "-o", tmp_path / "out.mcap")
    assert r.exit_code == 1 and r.stderr.startswith("Error: how are the clocks aligned? Give --sync tap")
    r = _invoke("merge", d / "a" / "upper_arm.mcap", "-o", tmp_path / "out.mcap", "--sync", "tap")
    assert r.stderr == "Error: merge takes two recordings or more\n"
    r = _invoke("merge", d / "a" / "upper_arm.mcap", d / "a" / "forearm.mcap", "--offset", "upper_arm=1",
                "-o", tmp_path / "out.mcap")
    assert r.stderr.startswith("Error: --offset/--drift upper_arm: upper_arm is on the reference clock")
    r = _invoke("merge", d / "a" / "upper_arm.mcap", d / "a" / "forearm.mcap", "--offset", "forearm:1",
                "-o", tmp_path / "out.mcap")
    assert r.stderr == "Error: --offset forearm:1: give SEGMENT=S, e.g. forearm=2.5\n"
    assert _no_output(tmp_path)


def test_simulated_split_clocks_are_what_they_say(pairs):
    d, cases = pairs
    single = read_mcap(d / "single.mcap", ["/forearm/imu"]).topic("/forearm/imu")
    split = read_mcap(d / "a" / "forearm.mcap", ["/forearm/imu"])
    offset, drift = cases["a"]["forearm"]
    expected = np.rint(offset * 1e9 + single.t * (1 + drift * 1e-6)).astype(np.int64)
    np.testing.assert_array_equal(split.topic("/forearm/imu").t, expected)
    clock = split.metadata_records("armtrack.simulate.clock")[0]
    assert (float(clock["offset_s"]), float(clock["drift_ppm"])) == (offset, drift)
    assert "/truth/arm/elbow" not in split.channels and "/upper_arm/imu" not in split.channels


def _dot_csv(path, mcap, seg):
    """A Movella DOT export of one module's split recording: its own microsecond clock, deg/s, m/s^2."""
    rec = read_mcap(mcap, [f"/{seg}/imu", f"/{seg}/mag"])
    imu, mag = rec.topic(f"/{seg}/imu"), rec.topic(f"/{seg}/mag")
    t_us = imu.t // 1000
    field = np.stack([np.interp(imu.t, mag.t, mag["magnetic_field"][:, i]) for i in range(3)], axis=1) / 50e-6
    rows = np.column_stack([np.arange(len(t_us)), t_us % 2**32, imu["linear_acceleration"],
                            np.degrees(imu["angular_velocity"]), field])
    header = "PacketCounter,SampleTimeFine,Acc_X,Acc_Y,Acc_Z,Gyr_X,Gyr_Y,Gyr_Z,Mag_X,Mag_Y,Mag_Z"
    np.savetxt(path, rows, delimiter=",", header=f"DeviceTag: {seg}\n{header}", comments="",
               fmt=["%d", "%d"] + ["%.6f"] * 9)


def test_two_csv_exports_to_a_report(pairs, tmp_path):
    """The documented two-sensor path: two DOT CSVs, each imported with its segment, merged on
    the taps, fused, tracked and reported."""
    d, cases = pairs
    for seg in ("upper_arm", "forearm"):
        _dot_csv(tmp_path / f"dot_{seg}.csv", d / "a" / f"{seg}.mcap", seg)
    (tmp_path / "arm.json").write_bytes(read_mcap(d / "a" / "upper_arm.mcap", ()).attachment("arm.json").data)
    _ok("import", tmp_path / "dot_upper_arm.csv", "--preset", "movella-dot", "--segment", "upper_arm", "-q",
        "-o", tmp_path / "upper.mcap")
    _ok("import", tmp_path / "dot_forearm.csv", "--preset", "movella-dot", "--segment", "forearm", "-q",
        "-o", tmp_path / "forearm.mcap")
    r = _ok("merge", tmp_path / "upper.mcap", tmp_path / "forearm.mcap", "--sync", "tap", "-o", tmp_path / "arm.mcap")
    offset, drift = true_relative(cases["a"])
    got = _merged_clock(tmp_path / "arm.mcap")
    assert abs(got["offset_s"] - offset) < SAMPLE_S and abs(got["drift_ppm"] - drift) < 5.0, r.stderr
    # the same in one call: import takes both CSVs, each with its segment, and merges them
    one = tmp_path / "one_call.mcap"
    r = _ok("import", tmp_path / "dot_upper_arm.csv", tmp_path / "dot_forearm.csv", "--preset", "movella-dot",
            "--segment", "upper_arm", "--segment", "forearm", "--sync", "tap", "-o", one)
    assert f"{tmp_path / 'dot_forearm.csv'}: forearm (" in r.stderr
    assert _merged_clock(one)["offset_s"] == got["offset_s"] and _merged_clock(one)["drift_ppm"] == got["drift_ppm"]
    r = _invoke("import", tmp_path / "dot_upper_arm.csv", tmp_path / "dot_forearm.csv", "--preset", "movella-dot",
                "--segment", "upper_arm", "--sync", "tap", "-o", tmp_path / "bad.mcap")
    assert r.exit_code == 1 and r.stderr.endswith(
        "Error: 2 recordings and 1 --segment: give one --segment per recording, in the same order\n")
    assert not (tmp_path / "bad.mcap").exists()
    _ok("fuse", tmp_path / "arm.mcap", "--arm", tmp_path / "arm.json", "-q", "-o", tmp_path / "fused.mcap")
    _ok("kinematics", tmp_path / "fused.mcap", "--arm", tmp_path / "arm.json", "-q", "-o", tmp_path / "kin.mcap")
    _ok("report", tmp_path / "kin.mcap", "-q", "-o", tmp_path / "report")
    assert (tmp_path / "report" / "index.html").exists()
    assert "compensated" in json.dumps(json.loads((tmp_path / "report" / "summary.json").read_text()))


def test_a_missing_or_cut_file(pairs, tmp_path):
    d, _ = pairs
    cut = tmp_path / "cut.mcap"
    cut.write_bytes((d / "a" / "forearm.mcap").read_bytes()[:20_000])
    r = _invoke("merge", d / "a" / "upper_arm.mcap", cut, "--sync", "tap", "-o", tmp_path / "out.mcap")
    assert r.exit_code == 1 and r.stderr.startswith(f"Error: {cut} is truncated: it ends inside the record at byte ")
    r = _invoke("merge", d / "a" / "upper_arm.mcap", tmp_path / "none.mcap", "--sync", "tap", "-o", tmp_path / "out.mcap")
    assert r.exit_code == 1 and r.stderr == f"Error: {tmp_path / 'none.mcap'} does not exist\n"
    assert _no_output(tmp_path)
