"""``armtrack import --repeated-stamps error|keep-first|keep-last`` on a real-shaped recording.

The file is shaped like a public pendulum recording with motion-capture truth: a logger at about
91 Hz on a 1 ms clock (steps of 10 and 11 ms), 43 % of its rows written twice or more verbatim,
3 stamps that came twice with different readings, and 2 gaps where samples were lost. The test
knows every row it wrote, so it knows which values each policy must keep.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from armtrack.formats.mcap.reader import read_mcap
from test_bad_input import run_fails

RATE_HZ = 91
START_MS = 5000
CLOCK_SAMPLES = 1300  # samples the logger's clock ran through
LOST = (np.arange(400, 425), np.arange(900, 912))  # the two gaps: 25 and 12 samples lost
REPEAT_FRACTION = 0.43
COLUMNS = ["time", "q_w", "q_x", "q_y", "q_z", "acc_x", "acc_y", "acc_z", "gyr_x", "gyr_y", "gyr_z",
           "mag_x", "mag_y", "mag_z"]
MAPPING = {"time": "time", "orientation": ["q_w", "q_x", "q_y", "q_z"], "accel": ["acc_x", "acc_y", "acc_z"],
           "gyro": ["gyr_x", "gyr_y", "gyr_z"], "mag": ["mag_x", "mag_y", "mag_z"], "mag_unit": "uT"}
#: positions (among the stamps kept) of the stamps repeated with other values; the first one's
#: first reading is also repeated verbatim, the second one's second reading, the third neither
DOUBLED = (150, 700, 1100)


def pendulum_readings(t_s: np.ndarray, rng) -> np.ndarray:
    """A pendulum swinging about the sensor's x axis: (n, 13) rows of quaternion, accel, gyro, mag,
    as the logger prints them (6 decimals)."""
    theta = 0.6 * np.cos(2 * np.pi * t_s / 1.6)
    rate = -0.6 * 2 * np.pi / 1.6 * np.sin(2 * np.pi * t_s / 1.6)
    c, s = np.cos(theta), np.sin(theta)
    q = np.column_stack([np.cos(theta / 2), np.sin(theta / 2), 0 * theta, 0 * theta])
    acc = np.column_stack([0 * theta, 9.81 * s, 9.81 * c]) + rng.normal(0, 0.05, (len(t_s), 3))
    gyro = np.column_stack([rate, 0 * theta, 0 * theta]) + rng.normal(0, 0.01, (len(t_s), 3))
    mag = np.column_stack([0 * theta, 20 * c - 40 * s, -20 * s - 40 * c]) + rng.normal(0, 0.3, (len(t_s), 3))
    return np.round(np.hstack([q, acc, gyro, mag]), 6)


def write_pendulum(csv, mapping, seed: int = 24, lost=LOST, doubled=DOUBLED) -> dict:
    """Write the recording and its mapping; return what was written and what each policy keeps."""
    rng = np.random.default_rng(seed)
    k = np.delete(np.arange(CLOCK_SAMPLES), np.concatenate(lost)) if len(lost) else np.arange(CLOCK_SAMPLES)
    t_ms = START_MS + np.rint(k * 1000 / RATE_HZ).astype(np.int64)
    first = pendulum_readings(t_ms / 1000, rng)
    second = first.copy()
    # another reading of the sensors (not of the motion capture), stamped with the same time
    second[list(doubled), 4:] = np.round(second[list(doubled), 4:] + rng.normal(0, 0.2, (len(doubled), 9)), 6)
    # the rows before any verbatim repeat: each stamp's reading, a doubled stamp's second right after it
    base_t = np.concatenate([t_ms, t_ms[list(doubled)]])
    base_v = np.vstack([first, second[list(doubled)]])
    order = np.argsort(base_t, kind="stable")
    base_t, base_v = base_t[order], base_v[order]
    n_base = len(base_t)
    where_first = {d: int(np.flatnonzero(order == d)[0]) for d in doubled}
    where_second = {d: int(np.flatnonzero(order == len(t_ms) + i)[0]) for i, d in enumerate(doubled)}
    special = list(where_first.values()) + list(where_second.values())
    n_repeats = int(round(REPEAT_FRACTION / (1 - REPEAT_FRACTION) * n_base))
    forced = [where_first[doubled[0]], where_second[doubled[1]]] if len(doubled) else []
    pool = np.setdiff1d(np.arange(n_base), special)
    extra = np.concatenate([rng.choice(pool, n_repeats - len(forced)), forced]).astype(np.int64)
    rows = np.sort(np.concatenate([np.arange(n_base), extra]))  # a repeat follows the row it repeats
    text = np.column_stack([[f"{v / 1000:.3f}" for v in base_t[rows]],
                            np.char.mod("%.6f", base_v[rows])])
    csv.write_text(",".join(COLUMNS) + "\n" + "\n".join(",".join(r) for r in text) + "\n")
    mapping.write_text(json.dumps(MAPPING))
    steps = np.diff(t_ms)
    return {
        "rows": len(rows), "repeats": n_repeats, "t_ns": t_ms * 1_000_000,
        "keep-first": first, "keep-last": np.where(np.isin(np.arange(len(t_ms)), doubled)[:, None], second, first),
        # data row (from 0) of the first reading that repeats a stamp with other values
        "first_bad_row": int(np.flatnonzero(rows == where_second[doubled[0]])[0]) if len(doubled) else None,
        "largest_gap_s": steps.max() / 1000,
    }


@pytest.fixture
def pendulum(tmp_path):
    csv, mapping = tmp_path / "pendulum.csv", tmp_path / "columns.json"
    return csv, mapping, write_pendulum(csv, mapping)


def import_args(csv, mapping, out, *policy):
    return ["import", str(csv), "--mapping", str(mapping), "--segment", "forearm", *policy, "-o", str(out)]


def test_the_file_has_the_shape_of_the_real_recording(pendulum):
    csv, _, w = pendulum
    assert w["rows"] == 2221 and w["repeats"] == 955 and abs(w["repeats"] / w["rows"] - 0.43) < 0.001
    t = w["t_ns"]
    assert len(t) == 1263 and np.median(np.diff(t)) == 11_000_000  # 91 Hz on a 1 ms clock: 10 and 11 ms steps
    assert set(np.diff(t)) == {10_000_000, 11_000_000, 285_000_000, 143_000_000}  # the two gaps
    assert w["largest_gap_s"] == 0.285
    lines = csv.read_text().splitlines()
    assert lines[0].startswith("time,q_w,") and len(lines) == 1 + 2221


@pytest.mark.parametrize("policy, which", [("keep-first", "first"), ("keep-last", "last")])
def test_each_policy_keeps_its_row_of_a_repeated_stamp(pendulum, tmp_path, runner, cli, policy, which):
    csv, mapping, w = pendulum
    out = tmp_path / "p.mcap"
    result = runner.invoke(cli, import_args(csv, mapping, out, "--repeated-stamps", policy))
    assert result.exit_code == 0, result.output
    assert result.stderr.splitlines() == [
        f"Warning: {csv}: 955 exact repeats (same stamp, same values) dropped",
        "imported 1263 samples",
        "  /forearm/imu: 1263 messages",
        "  /forearm/mag: 1263 messages",
        "  /truth/forearm/orientation: 1263 messages",
        f"  {csv}: 2221 rows, 1263 kept; 955 repeated rows dropped; 3 stamps repeated with other values, "
        f"the {which} row of each kept (3 rows dropped); 2 gaps (steps over 1.5 x the median 11.000 ms, "
        f"the longest 0.285 s) left as gaps",
    ]
    rec = read_mcap(out, None)
    imu, mag = rec.topic("/forearm/imu"), rec.topic("/forearm/mag")
    truth = rec.topic("/truth/forearm/orientation")
    kept = w[policy]
    np.testing.assert_array_equal(imu.t, w["t_ns"])  # the gaps stay gaps: nothing filled in
    np.testing.assert_allclose(truth["quaternion"], kept[:, 0:4] / np.linalg.norm(kept[:, 0:4], axis=1)[:, None],
                               rtol=0, atol=1e-15)
    np.testing.assert_array_equal(imu["linear_acceleration"], kept[:, 4:7])
    np.testing.assert_array_equal(imu["angular_velocity"], kept[:, 7:10])
    np.testing.assert_allclose(mag["magnetic_field"], kept[:, 10:13] * 1e-6, rtol=1e-15, atol=0)
    other = w["keep-last" if policy == "keep-first" else "keep-first"]
    for d in DOUBLED:  # the row not chosen really differs, so the assertions above tell the policies apart
        assert not np.array_equal(other[d, 7:10], kept[d, 7:10])
    assert rec.metadata_records("armtrack.import.stamps") == [{
        "segment": "forearm", "file": str(csv), "repeated_stamps_policy": policy,
        "rows": "2221", "kept": "1263", "repeated_rows": "955", "repeated_stamps": "3",
        "repeated_stamp_rows_dropped": "3", "reordered": "0", "gaps": "2", "gap_factor": "1.5",
        "median_step_s": "0.011", "largest_gap_s": "0.285",
    }]
    assert json.loads(rec.metadata_records("armtrack.provenance")[0]["arguments"])["repeated_stamps"] == policy
    log = rec.topic("/armtrack/log")  # the choice made on request is in the record, not logged as a warning
    assert len(log) == 1 and log.strings["msg"] == f"{csv}: 955 exact repeats (same stamp, same values) dropped"


def test_the_default_refuses_a_repeated_stamp_and_writes_nothing(pendulum, tmp_path, runner, cli):
    csv, mapping, w = pendulum
    bad = w["first_bad_row"]
    stamp_s = w["t_ns"][DOUBLED[0]] / 1e9
    for policy in ((), ("--repeated-stamps", "error")):
        line = run_fails(runner, cli, import_args(csv, mapping, tmp_path / "p.mcap", *policy), tmp_path, "stamp")
        assert line == (f"Error: {csv}: stamp {bad} ({stamp_s:.6f} s) repeats the one before it with other values: "
                        f"which came first cannot be told; armtrack does not guess the order of such samples: fix "
                        f"the time column (or split the file at that stamp) and import again, or keep one row of each "
                        f"repeated stamp with --repeated-stamps keep-first (or keep-last)")


def test_the_default_imports_a_file_without_repeated_stamps_and_counts_its_gaps(tmp_path, runner, cli):
    csv, mapping = tmp_path / "pendulum.csv", tmp_path / "columns.json"
    w = write_pendulum(csv, mapping, doubled=())
    out = tmp_path / "p.mcap"
    result = runner.invoke(cli, import_args(csv, mapping, out))
    assert result.exit_code == 0, result.output
    assert result.stderr.splitlines()[-1] == (
        f"  {csv}: 2216 rows, 1263 kept; 953 repeated rows dropped; 2 gaps (steps over 1.5 x the median "
        f"11.000 ms, the longest 0.285 s) left as gaps")
    rec = read_mcap(out, None)
    np.testing.assert_array_equal(rec.topic("/forearm/imu")["angular_velocity"], w["keep-first"][:, 7:10])
    (stamps,) = rec.metadata_records("armtrack.import.stamps")
    assert (stamps["repeated_stamps_policy"], stamps["repeated_rows"], stamps["repeated_stamps"], stamps["gaps"]) == \
        ("error", "953", "0", "2")


def test_a_file_with_nothing_to_report_gets_no_line_but_its_record(tmp_path, runner, cli):
    csv, mapping = tmp_path / "pendulum.csv", tmp_path / "columns.json"
    write_pendulum(csv, mapping, lost=(), doubled=())
    text = csv.read_text().splitlines()
    csv.write_text("\n".join(dict.fromkeys(text)) + "\n")  # every verbatim repeat removed
    out = tmp_path / "p.mcap"
    result = runner.invoke(cli, import_args(csv, mapping, out, "--repeated-stamps", "keep-last"))
    assert result.exit_code == 0, result.output
    assert result.stderr.splitlines()[-1] == "  /truth/forearm/orientation: 1300 messages"
    (stamps,) = read_mcap(out, ()).metadata_records("armtrack.import.stamps")
    assert (stamps["rows"], stamps["kept"], stamps["gaps"], stamps["largest_gap_s"]) == ("1300", "1300", "0", "0.0")


@pytest.mark.parametrize("policy", ["error", "keep-first", "keep-last"])
def test_a_clock_that_jumped_back_is_an_error_under_every_policy(pendulum, tmp_path, runner, cli, policy):
    csv, mapping, _ = pendulum
    lines = csv.read_text().splitlines()
    header, rows = lines[0], lines[1:]
    # from data row 1500 on, the clock reads 1 s earlier: an earlier stamp is not a repeat
    t = np.array([float(r.split(",", 1)[0]) for r in rows])
    t[1500:] -= 1.0
    csv.write_text(header + "\n" + "\n".join(f"{v:.3f},{r.split(',', 1)[1]}" for v, r in zip(t, rows)) + "\n")
    back = round(t[1499] - t[1500], 3)
    line = run_fails(runner, cli, import_args(csv, mapping, tmp_path / "p.mcap", "--repeated-stamps", policy),
                     tmp_path, "a clock that jumped back")
    assert line.startswith(f"Error: {csv}: stamp 1500 ({t[1500]:.6f} s) goes back {back:.6f} s, further than "
                           f"reordering a few samples can explain")


def test_a_misspelt_policy_is_refused(pendulum, tmp_path, runner, cli):
    csv, mapping, _ = pendulum
    result = runner.invoke(cli, import_args(csv, mapping, tmp_path / "p.mcap", "--repeated-stamps", "keep-frist"))
    assert result.exit_code == 2
    assert "'keep-frist' is not one of 'error', 'keep-first', 'keep-last'" in result.stderr
    assert not (tmp_path / "p.mcap").exists()


def test_several_recordings_keep_one_record_per_segment(tmp_path, runner, cli):
    sources = []
    for seed, seg in ((24, "upper_arm"), (25, "forearm")):
        csv = tmp_path / f"{seg}.csv"
        write_pendulum(csv, tmp_path / "columns.json", seed=seed)
        sources.append(str(csv))
    out = tmp_path / "arm.mcap"
    result = runner.invoke(cli, ["import", *sources, "--mapping", str(tmp_path / "columns.json"), "--segment",
                                 "upper_arm", "--segment", "forearm", "--sync", "none", "--repeated-stamps",
                                 "keep-last", "-o", str(out)])
    assert result.exit_code == 0, result.output
    for src in sources:
        assert f"  {src}: 2221 rows, 1263 kept; 955 repeated rows dropped; 3 stamps repeated with other values, " \
               f"the last row of each kept (3 rows dropped); " in result.stderr
    records = read_mcap(out, ()).metadata_records("armtrack.import.stamps")
    assert [(r["segment"], r["file"], r["repeated_stamps_policy"], r["repeated_stamp_rows_dropped"])
            for r in records] == [("upper_arm", sources[0], "keep-last", "3"), ("forearm", sources[1], "keep-last", "3")]


def test_repair_stamps_policies_on_a_small_case():
    """Stamp 1 written twice verbatim; stamp 2 as a, b, a (no row repeats the one before it); stamp 3
    as c, d; one row sorted into place."""
    from armtrack.device.timing import StampError, repair_stamps

    t = np.array([0, 1, 1, 2, 2, 2, 4, 3, 3, 5])
    v = np.array([0, 1, 1, 20, 21, 20, 4, 30, 31, 5], float)[:, None]
    first = repair_stamps(t, v, repeated_stamps="keep-first")
    last = repair_stamps(t, v, repeated_stamps="keep-last")
    assert v[first.keep, 0].tolist() == [0, 1, 20, 30, 4, 5]
    assert v[last.keep, 0].tolist() == [0, 1, 20, 31, 4, 5]
    for r in (first, last):
        assert (r.repeats, r.repeated_stamps, r.stamp_rows_dropped, r.reordered) == (1, 2, 3, 3)
    with pytest.raises(StampError, match=r"^stamp 4 \(0\.000000 s\) repeats the one before it with other values"):
        repair_stamps(t, v)
    exact_only = repair_stamps(t[:3], v[:3])  # exact repeats alone pass the default
    assert exact_only.keep.tolist() == [0, 1] and exact_only.repeats == 1
