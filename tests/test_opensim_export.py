"""OpenSim writers: .sto and .trc files parsed back from their text, and bad input refused."""

from __future__ import annotations

import io

import numpy as np
import pytest

from armtrack.errors import ArmtrackError
from armtrack.formats.tables.opensim import write_sto, write_trc

PRINT_ATOL = 5e-7  # both writers print six decimals

NAMES = ["elbow_flexion", "forearm_pronation", "shoulder_elevation"]


def _sample(seed=0, n=5, k=3):
    rng = np.random.default_rng(seed)
    t = 1.25 + np.arange(n) * 0.01 + rng.uniform(-1e-4, 1e-4, n)  # 100 Hz with jitter
    values = rng.normal(0.0, 40.0, (n, k))
    return t, values


def _read_sto(path):
    lines = path.read_text(encoding="utf-8").split("\n")
    end = lines.index("endheader")
    header = lines[: end + 1]
    columns = lines[end + 1].split("\t")
    data = np.loadtxt(lines[end + 2:], delimiter="\t", ndmin=2)
    return header, columns, data, lines


def _read_trc(path):
    text = path.read_text(encoding="utf-8")
    lines = text.split("\n")
    data = np.loadtxt(lines[6:], delimiter="\t", ndmin=2)
    return lines, data


# ---- .sto -------------------------------------------------------------------------------------


def test_sto_header_columns_and_numbers_round_trip(tmp_path):
    t, values = _sample()
    out = tmp_path / "angles.sto"
    assert write_sto(out, t, NAMES, values) == 5
    header, columns, data, _ = _read_sto(out)
    assert header == ["armtrack", "version=1", "nRows=5", "nColumns=4", "inDegrees=yes", "endheader"]
    assert columns == ["time", *NAMES]
    assert data.shape == (5, 4)
    np.testing.assert_allclose(data[:, 0], t, rtol=0, atol=PRINT_ATOL)
    np.testing.assert_allclose(data[:, 1:], values, rtol=0, atol=PRINT_ATOL)


def test_sto_radians_and_name(tmp_path):
    t, values = _sample(seed=1, k=1)
    out = tmp_path / "rad.sto"
    write_sto(out, t, ["elbow_flexion"], np.deg2rad(values), in_degrees=False, name="trial_07")
    header, columns, data, _ = _read_sto(out)
    assert header[0] == "trial_07"
    assert "inDegrees=no" in header and "inDegrees=yes" not in header
    assert header[3] == "nColumns=2"
    np.testing.assert_allclose(data[:, 1], np.deg2rad(values[:, 0]), rtol=0, atol=PRINT_ATOL)


def test_sto_nan_is_written_as_NaN(tmp_path):
    t, values = _sample(seed=2)
    values[1, 2] = np.nan
    values[4, 0] = -np.nan
    out = tmp_path / "gap.sto"
    write_sto(out, t, NAMES, values)
    _, _, data, lines = _read_sto(out)
    row1 = lines[lines.index("endheader") + 3].split("\t")
    assert row1[3] == "NaN"
    assert "nan" not in out.read_text(encoding="utf-8")
    assert np.array_equal(np.isnan(data[:, 1:]), np.isnan(values))
    finite = ~np.isnan(values)
    np.testing.assert_allclose(data[:, 1:][finite], values[finite], rtol=0, atol=PRINT_ATOL)


def test_sto_to_binary_file_object_matches_path(tmp_path):
    t, values = _sample(seed=3)
    out = tmp_path / "a.sto"
    write_sto(out, t, NAMES, values)
    buf = io.BytesIO()
    write_sto(buf, t, NAMES, values)
    assert buf.getvalue() == out.read_bytes()


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda t, n, v: (t, n, v[:, :2]), r"shape \(N, K\) = \(5, 3\).*got shape \(5, 2\)"),
        (lambda t, n, v: (t, n, v[:4]), r"shape \(N, K\) = \(5, 3\).*got shape \(4, 3\)"),
        (lambda t, n, v: (t, n[:2], v), r"shape \(N, K\) = \(5, 2\)"),
        (lambda t, n, v: (t, n, v.ravel()), r"got shape \(15,\)"),
        (lambda t, n, v: (t[:, None], n, v), r"t_s must be a 1-D array"),
        (lambda t, n, v: (np.where(np.arange(5) == 2, np.nan, t), n, v), r"non-finite times"),
        (lambda t, n, v: (t[::-1], n, v), r"strictly increasing"),
        (lambda t, n, v: (t, ["a", "b c", "d"], v), r"without whitespace"),
        (lambda t, n, v: (t, ["a", "a", "d"], v), r"appears twice"),
        (lambda t, n, v: (t, n, np.where(v > 0, np.inf, v)), r"infinite values"),
    ],
)
def test_sto_bad_input_raises_and_leaves_no_file(tmp_path, change, message):
    t, values = _sample(seed=4)
    t_bad, names_bad, values_bad = change(t, list(NAMES), values)
    with pytest.raises(ArmtrackError, match=message):
        write_sto(tmp_path / "bad.sto", t_bad, names_bad, values_bad)
    assert list(tmp_path.iterdir()) == []


def test_sto_failed_write_keeps_existing_file(tmp_path):
    t, values = _sample(seed=5)
    out = tmp_path / "keep.sto"
    write_sto(out, t, NAMES, values)
    before = out.read_bytes()
    with pytest.raises(ArmtrackError):
        write_sto(out, t, NAMES, values[:, :1])
    assert out.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["keep.sto"]


# ---- .trc -------------------------------------------------------------------------------------


def _markers(seed=0, n=5):
    rng = np.random.default_rng(seed)
    return {
        "elbow": rng.normal(0.0, 0.3, (n, 3)),
        "wrist": rng.normal(0.0, 0.5, (n, 3)),
    }


def test_trc_header_lines(tmp_path):
    t, _ = _sample()
    out = tmp_path / "m.trc"
    assert write_trc(out, t, _markers()) == 5
    lines, data = _read_trc(out)
    assert lines[0].split("\t") == ["PathFileType", "4", "(X/Y/Z)", "armtrack.trc"]
    assert lines[1].split("\t") == [
        "DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units",
        "OrigDataRate", "OrigDataStartFrame", "OrigNumFrames",
    ]
    assert lines[2].split("\t") == ["100", "100", "5", "2", "mm", "100", "1", "5"]
    assert lines[3].split("\t") == ["Frame#", "Time", "elbow", "", "", "wrist"]
    assert lines[4].split("\t") == ["", "", "X1", "Y1", "Z1", "X2", "Y2", "Z2"]
    assert lines[5] == ""
    assert data.shape == (5, 2 + 3 * 2)


def test_trc_frames_times_and_mm_with_opensim_axes(tmp_path):
    t, _ = _sample(seed=6)
    markers = _markers(seed=6)
    out = tmp_path / "m.trc"
    write_trc(out, t, markers, name="trial.trc")
    lines, data = _read_trc(out)
    assert lines[0].endswith("\ttrial.trc")
    assert np.array_equal(data[:, 0], np.arange(1, 6))  # 1-based frame numbers
    rows = [line.split("\t")[0] for line in lines[6:] if line]
    assert rows == ["1", "2", "3", "4", "5"]  # printed as integers
    np.testing.assert_allclose(data[:, 1], t, rtol=0, atol=PRINT_ATOL)
    for i, p in enumerate(markers.values()):
        xyz_os = data[:, 2 + 3 * i: 5 + 3 * i]
        np.testing.assert_allclose(xyz_os, 1000.0 * p[:, [1, 2, 0]], rtol=0, atol=PRINT_ATOL)


def test_trc_axis_mapping_of_unit_vectors(tmp_path):
    t = np.arange(3) * 0.02
    east, north, up = np.eye(3)
    markers = {name: np.tile(v, (3, 1)) for name, v in (("east", east), ("north", north), ("up", up))}
    out = tmp_path / "axes.trc"
    write_trc(out, t, markers, units="m")
    _, data = _read_trc(out)
    got = data[0, 2:].reshape(3, 3)  # rows: east, north, up in OpenSim (X, Y, Z)
    assert np.array_equal(got[0], [0, 0, 1])  # east -> Z
    assert np.array_equal(got[1], [1, 0, 0])  # north -> X
    assert np.array_equal(got[2], [0, 1, 0])  # up -> Y
    assert np.linalg.det(got.T) == pytest.approx(1.0)  # a rotation, not a reflection


def test_trc_without_opensim_axes_keeps_columns(tmp_path):
    t, _ = _sample(seed=7)
    markers = _markers(seed=7)
    out = tmp_path / "raw.trc"
    write_trc(out, t, markers, opensim_axes=False)
    _, data = _read_trc(out)
    np.testing.assert_allclose(data[:, 2:5], 1000.0 * markers["elbow"], rtol=0, atol=PRINT_ATOL)
    np.testing.assert_allclose(data[:, 5:8], 1000.0 * markers["wrist"], rtol=0, atol=PRINT_ATOL)


def test_trc_metres(tmp_path):
    t, _ = _sample(seed=8)
    markers = _markers(seed=8)
    out = tmp_path / "m.trc"
    write_trc(out, t, markers, units="m")
    lines, data = _read_trc(out)
    assert lines[2].split("\t")[4] == "m"
    np.testing.assert_allclose(data[:, 2:5], markers["elbow"][:, [1, 2, 0]], rtol=0, atol=PRINT_ATOL)


def test_trc_data_rate_is_rounded_median(tmp_path):
    rng = np.random.default_rng(9)
    t = np.arange(5) / 60.0 + rng.uniform(-2e-4, 2e-4, 5)
    t[3] += 0.003  # one late sample moves the mean, not the median
    out = tmp_path / "rate.trc"
    write_trc(out, t, {"m": np.zeros((5, 3))})
    lines, _ = _read_trc(out)
    values = lines[2].split("\t")
    assert values[0] == values[1] == values[5] == "60"


def test_trc_nan_is_written_as_NaN(tmp_path):
    t, _ = _sample(seed=10)
    markers = _markers(seed=10)
    markers["wrist"][2] = np.nan
    out = tmp_path / "gap.trc"
    write_trc(out, t, markers)
    lines, data = _read_trc(out)
    assert lines[6 + 2].split("\t")[5:8] == ["NaN", "NaN", "NaN"]
    assert "nan" not in out.read_text(encoding="utf-8")
    assert np.isnan(data[2, 5:8]).all() and not np.isnan(data[2, :5]).any()
    assert np.isfinite(np.delete(data, 2, axis=0)).all()


def test_trc_to_binary_file_object_matches_path(tmp_path):
    t, _ = _sample(seed=11)
    markers = _markers(seed=11)
    out = tmp_path / "a.trc"
    write_trc(out, t, markers)
    buf = io.BytesIO()
    write_trc(buf, t, markers)
    assert buf.getvalue() == out.read_bytes()


@pytest.mark.parametrize(
    "change, message",
    [
        (
            lambda t, m: (t, {**m, "wrist": m["wrist"][:, :2]}),
            r"marker 'wrist' must have shape \(N, 3\) = \(5, 3\).*got shape \(5, 2\)",
        ),
        (
            lambda t, m: (t, {**m, "elbow": m["elbow"][:4]}),
            r"marker 'elbow' must have shape .*got shape \(4, 3\)",
        ),
        (lambda t, m: (t[:1], {k: v[:1] for k, v in m.items()}), r"at least 2 samples"),
        (lambda t, m: (t, {}), r"non-empty dict"),
        (lambda t, m: (np.where(np.arange(5) == 0, np.inf, t), m), r"non-finite times"),
        (lambda t, m: (np.r_[t[:2], t[1], t[3:]], m), r"strictly increasing"),
        (lambda t, m: (t, {"left wrist": m["wrist"]}), r"without whitespace"),
    ],
)
def test_trc_bad_input_raises_and_leaves_no_file(tmp_path, change, message):
    t, _ = _sample(seed=12)
    t_bad, markers_bad = change(t, _markers(seed=12))
    with pytest.raises(ArmtrackError, match=message):
        write_trc(tmp_path / "bad.trc", t_bad, markers_bad)
    assert list(tmp_path.iterdir()) == []


def test_trc_bad_units_raises(tmp_path):
    t, _ = _sample()
    with pytest.raises(ArmtrackError, match=r"units must be one of mm, m; got 'cm'"):
        write_trc(tmp_path / "u.trc", t, _markers(), units="cm")
    assert list(tmp_path.iterdir()) == []


def test_text_file_object_is_refused():
    t, values = _sample()
    with pytest.raises(ArmtrackError, match="binary file object"):
        write_sto(io.StringIO(), t, NAMES, values)
