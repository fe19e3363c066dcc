"""Batches: a folder of recordings through fuse -> report on one process, local processes and a
Dask LocalCluster, over local paths, file:// and memory:// URLs; failures isolated, summaries,
--skip-existing, the study page, and the errors of a missing extra or an unreachable cluster."""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
import sys

import numpy as np
import pytest
from click.testing import CliRunner

from armtrack.cli.main import cli
from armtrack.formats.mcap.reader import read_mcap

SEEDS = (1, 2, 3)
BAD = "bad.mcap"


def _invoke(*args, env=None):
    return CliRunner().invoke(cli, [str(a) for a in args], env=env)


def _ok(*args, env=None):
    r = _invoke(*args, env=env)
    assert r.exit_code == 0, r.output
    return r


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """recs/: three simulated recordings (10 s, seeded) and one cut short; fused1/, reports1/:
    the --jobs 1 run over them."""
    d = tmp_path_factory.mktemp("study")
    recs = d / "recs"
    recs.mkdir()
    for seed in SEEDS:
        _ok("simulate", "--motion", "fast", "--duration", "10", "--seed", seed, "-q", "-o", recs / f"s{seed}.mcap")
    (recs / BAD).write_bytes((recs / "s1.mcap").read_bytes()[:30_000])
    r = _invoke("fuse", recs, "-o", d / "fused1", "-q")
    assert r.exit_code == 1
    shutil.copy(recs / "s1.mcap", d / "s1_copy.mcap")
    return d


def _topics(path) -> dict[str, dict[str, np.ndarray]]:
    rec = read_mcap(path)
    return {name: {k: np.asarray(v) for k, v in rec.topic(name).columns.items()} for name in rec.topics}


def assert_same_messages(a, b):
    ta, tb = _topics(a), _topics(b)
    assert sorted(ta) == sorted(tb)
    for name in ta:
        assert sorted(ta[name]) == sorted(tb[name]), name
        for column in ta[name]:
            np.testing.assert_array_equal(ta[name][column], tb[name][column], err_msg=f"{name} {column}")


def _rows(folder):
    with open(folder / "batch.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_one_bad_recording_fails_alone_and_is_named(study):
    d = study
    r = _invoke("fuse", d / "recs", "-o", d / "fused_again", "-q")
    assert r.exit_code == 1
    bad = d / "recs" / BAD
    assert r.stderr.splitlines() == [
        f"Error: {bad} is truncated: it ends inside the record at byte 4056. Run 'armtrack recover {bad} -o "
        f"FIXED.mcap' to keep every complete chunk",
        f"Error: 1 of 4 files failed, the others are done; per file in {d / 'fused_again' / 'batch.csv'}",
    ]
    assert sorted(p.name for p in (d / "fused_again").iterdir()) == ["batch.csv", "batch.json", "s1.mcap",
                                                                       "s2.mcap", "s3.mcap"]
    rows = _rows(d / "fused_again")
    assert [(row["source"], row["status"]) for row in rows] == [
        (str(bad), "failed"), *((str(d / "recs" / f"s{s}.mcap"), "done") for s in SEEDS)]
    assert rows[0]["error"].startswith(f"{bad} is truncated") and rows[0]["output"] == str(d / "fused_again" / BAD)
    for row in rows[1:]:
        assert float(row["seconds"]) > 0 and row["output"].endswith(os.path.basename(row["source"]))
        # the figures are fuse's own report of that file
        assert 0.1 < float(row["upper_arm.epsilon_raw_peak_g"]) < 3 and float(row["forearm.samples"]) == 1000
    doc = json.loads((d / "fused_again" / "batch.json").read_text())
    assert doc["stage"] == "fuse" and doc["engine"] == "in process"
    assert doc["totals"] == {"files": 4, "done": 3, "failed": 1, "skipped": 0}


def test_a_second_run_with_skip_existing_does_nothing(study, tmp_path):
    d = study
    out = tmp_path / "fused"
    shutil.copytree(d / "fused1", out)
    stamps = {p.name: p.stat().st_mtime_ns for p in out.iterdir() if p.suffix == ".mcap"}
    r = _invoke("fuse", d / "recs", "-o", out, "--skip-existing", "-q")
    assert r.exit_code == 1  # the cut recording is tried again, and fails again
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir() if p.suffix == ".mcap"} == stamps
    rows = _rows(out)
    assert [row["status"] for row in rows] == ["failed", "skipped", "skipped", "skipped"]
    previous = _rows(d / "fused1")
    assert [row["upper_arm.epsilon_raw_peak_g"] for row in rows[1:]] == [
        row["upper_arm.epsilon_raw_peak_g"] for row in previous[1:]]  # the skipped rows keep their figures
    # an output cut short is not complete: it is made again
    (out / "s2.mcap").write_bytes((out / "s2.mcap").read_bytes()[:-100])
    _invoke("fuse", d / "recs", "-o", out, "--skip-existing", "-q")
    assert [row["status"] for row in _rows(out)] == ["failed", "skipped", "done", "skipped"]
    assert_same_messages(out / "s2.mcap", d / "fused1" / "s2.mcap")


def test_a_single_recording_with_skip_existing(study, tmp_path):
    out = tmp_path / "one.mcap"
    _ok("fuse", study / "recs" / "s1.mcap", "-o", out, "-q")
    stamp = out.stat().st_mtime_ns
    r = _ok("fuse", study / "recs" / "s1.mcap", "-o", out, "--skip-existing")
    assert r.stderr == f"{out} is already there; skipped\n" and out.stat().st_mtime_ns == stamp


def test_the_study_page_links_each_recording(study, tmp_path):
    d = study
    r = _invoke("report", d / "fused1", "-o", tmp_path / "reports", "-q")
    assert r.exit_code == 0, r.output
    page = (tmp_path / "reports" / "index.html").read_text()
    for seed in SEEDS:
        assert f"<a href='s{seed}/index.html'>s{seed}.mcap</a>" in page
        assert (tmp_path / "reports" / f"s{seed}" / "index.html").exists()
    rows = _rows(tmp_path / "reports")
    assert [row["status"] for row in rows] == ["done"] * 3
    summary = json.loads((tmp_path / "reports" / "s2" / "summary.json").read_text())
    peak = summary["segments"]["forearm"]["orientation_compensated_peak_deg"]
    assert float(rows[1]["forearm.orientation_compensated_peak_deg"]) == pytest.approx(peak)
    assert f"{peak:.4g}" in page  # the page shows the figure of the recording's own summary


def test_local_processes_give_the_same_outputs(study, tmp_path):
    d = study
    r = _invoke("fuse", d / "recs", "-o", tmp_path / "fused", "--jobs", "2", "-q")
    assert r.exit_code == 1
    for seed in SEEDS:
        assert_same_messages(tmp_path / "fused" / f"s{seed}.mcap", d / "fused1" / f"s{seed}.mcap")
    assert json.loads((tmp_path / "fused" / "batch.json").read_text())["engine"] == "2 local processes"


def test_other_commands_take_several_files(study, tmp_path):
    d = study
    fused = [d / "fused1" / f"s{s}.mcap" for s in SEEDS]
    _ok("kinematics", *fused, "-o", tmp_path / "arm", "-q")
    assert [row["status"] for row in _rows(tmp_path / "arm")] == ["done"] * 3
    single = tmp_path / "arm_s2.mcap"
    _ok("kinematics", fused[1], "-o", single, "-q")
    assert_same_messages(tmp_path / "arm" / "s2.mcap", single)
    r = _invoke("kinematics", *fused, "-o", tmp_path / "arm2", "--csv", tmp_path / "a.csv")
    assert r.exit_code == 1
    assert r.stderr == ("Error: --csv is for one local recording run here; leave it out for several inputs "
                        "or a cluster\n")
    r = _ok("evaluate", *fused, "-o", tmp_path / "ev")
    assert r.stdout.startswith(f"{fused[0]}:\ntopic ")
    one = json.loads((tmp_path / "ev" / "s3.json").read_text())
    assert one == json.loads(_ok("evaluate", fused[2], "--json").stdout)
    rows = _rows(tmp_path / "ev")
    assert float(rows[2]["/forearm/orientation.total_rmse_deg"]) == pytest.approx(
        one["/forearm/orientation"]["total_rmse_deg"])
    cal = tmp_path / "cal.json"
    cal.write_bytes(read_mcap(d / "recs" / "s1.mcap").attachment("truth_calibration.json").data)
    _ok("calibrate", "apply", d / "recs" / "s1.mcap", d / "recs" / "s2.mcap", "--cal", cal, "-o", tmp_path / "cal", "-q")
    assert [row["status"] for row in _rows(tmp_path / "cal")] == ["done", "done"]


def test_memory_urls_in_one_process(study):
    fsspec = pytest.importorskip("fsspec")
    d = study
    fs = fsspec.filesystem("memory")
    fs.mkdir("/study/recs")
    for name in ("s1.mcap", "s2.mcap", BAD):
        fs.pipe(f"/study/recs/{name}", (d / "recs" / name).read_bytes())
    r = _invoke("fuse", "memory://study/recs", "-o", "memory://study/fused", "-q")
    assert r.exit_code == 1 and "Error: 1 of 3 files failed, the others are done" in r.stderr
    assert not fs.exists("/study/fused/bad.mcap")  # nothing half-written
    local = d / "from_memory.mcap"
    local.write_bytes(fs.cat("/study/fused/s2.mcap"))
    assert_same_messages(local, d / "fused1" / "s2.mcap")
    rec = read_mcap(local)
    inputs = [json.loads(v["inputs"]) for v in rec.metadata_records("armtrack.provenance") if v["stage"] == "fuse"]
    assert list(inputs[0]) == ["memory://study/recs/s2.mcap"]  # the URL, not the worker's local copy
    r = _invoke("fuse", "memory://study/recs", "-o", "memory://study/fused", "--skip-existing", "-q")
    statuses = [row["status"] for row in csv.DictReader(io.StringIO(fs.cat("/study/fused/batch.csv").decode()))]
    assert statuses == ["failed", "skipped", "skipped"]
    _ok("report", "memory://study/fused", "-o", "memory://study/reports", "-q")
    assert fs.exists("/study/reports/s1/index.html") and fs.exists("/study/reports/s1/.armtrack-report")
    assert "s2/index.html" in fs.cat("/study/reports/index.html").decode()
    # the input is never modified
    assert fs.cat("/study/recs/s1.mcap") == (d / "recs" / "s1.mcap").read_bytes()
    r = _invoke("fuse", "memory://study/recs", "-o", "memory://study/f2", "--jobs", "2")
    assert r.exit_code == 1 and r.stderr == (
        "Error: memory://study/recs/bad.mcap: memory:// lives in one process; use --jobs 1, or file:// or "
        "object-store URLs for worker processes and clusters\n")


def test_a_url_for_one_recording(study, tmp_path):
    fsspec = pytest.importorskip("fsspec")
    fs = fsspec.filesystem("memory")
    fs.pipe("/one/in.mcap", (study / "recs" / "s3.mcap").read_bytes())
    r = _ok("fuse", "memory://one/in.mcap", "-o", "memory://one/out.mcap")
    assert r.stderr.startswith("forearm: 1000 samples, ")  # raw paper profile: its field looks uncalibrated
    (tmp_path / "out.mcap").write_bytes(fs.cat("/one/out.mcap"))
    assert_same_messages(tmp_path / "out.mcap", study / "fused1" / "s3.mcap")
    r = _invoke("fuse", "memory://one/missing.mcap", "-o", "memory://one/o2.mcap")
    assert r.exit_code == 1 and r.stderr == "Error: cannot read memory://one/missing.mcap: no such file\n"
    assert not fs.exists("/one/o2.mcap")


def test_without_the_cluster_extra(study, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    r = _invoke("fuse", study / "recs", "-o", study / "x", "--scheduler", "tcp://127.0.0.1:1")
    assert r.exit_code == 1
    assert r.stderr == ("Error: --scheduler (or DASK_SCHEDULER_ADDRESS) needs Dask: install the cluster extra, "
                        "pip install 'armtrack[cluster]', or use --jobs N on this machine\n")
    monkeypatch.setitem(sys.modules, "fsspec", None)
    r = _invoke("fuse", "s3://bucket/recs", "-o", study / "x")
    assert r.stderr == ("Error: s3://bucket/recs: URLs need fsspec; install the cluster extra: "
                        "pip install 'armtrack[cluster]'\n")


def test_jobs_and_scheduler_conflict(study):
    r = _invoke("fuse", study / "recs", "-o", study / "x", "--jobs", "2", "--scheduler", "tcp://127.0.0.1:1")
    assert r.exit_code == 1 and r.stderr == (
        "Error: give --jobs or --scheduler, not both (on a cluster, its workers set the parallelism)\n")


def test_an_unreachable_scheduler(study, monkeypatch):
    pytest.importorskip("distributed")
    from armtrack.pipeline.batch import engines as batch_engines

    monkeypatch.setattr(batch_engines, "CONNECT_TIMEOUT_S", 1)
    r = _invoke("fuse", study / "recs", "-o", study / "x", "--scheduler", "tcp://127.0.0.1:9")
    assert r.exit_code == 1
    assert r.stderr.startswith("Error: cannot reach the Dask scheduler at tcp://127.0.0.1:9 (")
    assert r.stderr.endswith("start one (dask scheduler) or check --scheduler / DASK_SCHEDULER_ADDRESS\n")
    assert not (study / "x").exists() or not any((study / "x").iterdir())


def test_the_progress_line():
    from armtrack.cli.progress import BatchProgress
    from armtrack.pipeline.batch.run import Outcome

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    out = Terminal()
    progress = BatchProgress("fuse", 3, quiet=False, stream=out)
    progress(Outcome("a", "A", "done", 1.0))
    progress(Outcome("b", "B", "failed", 1.0, message="cut"))
    progress(Outcome("c", "C", "skipped"))
    lines = out.getvalue().split("\r")[1:]
    assert lines[0].startswith("armtrack fuse: 1/3 files, about ") and lines[0].endswith(" s left\x1b[K")
    assert lines[1].startswith("armtrack fuse: 2/3 files, 1 failed, about ")
    assert lines[2].startswith("armtrack fuse: 3/3 files, 1 failed, 1 skipped, in ") and lines[2].endswith("\n")
    quiet = Terminal()
    BatchProgress("fuse", 1, quiet=True, stream=quiet)(Outcome("a", "A", "done"))
    assert quiet.getvalue() == ""


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=50) as c:
        yield c


@pytest.mark.slow
def test_a_dask_cluster_runs_the_study(study, cluster, tmp_path):
    d = study
    address = cluster.scheduler_address
    r = _invoke("fuse", d / "recs", "-o", tmp_path / "fused", "--scheduler", address, "-q")
    assert r.exit_code == 1
    assert r.stderr.splitlines()[-1] == (f"Error: 1 of 4 files failed, the others are done; per file in "
                                         f"{tmp_path / 'fused' / 'batch.csv'}")
    for seed in SEEDS:
        assert_same_messages(tmp_path / "fused" / f"s{seed}.mcap", d / "fused1" / f"s{seed}.mcap")
    rows = _rows(tmp_path / "fused")
    assert [row["status"] for row in rows] == ["failed", "done", "done", "done"]
    assert [row[k] for row in rows for k in ("upper_arm.epsilon_raw_peak_g", "forearm.samples")] == [
        row[k] for row in _rows(d / "fused1") for k in ("upper_arm.epsilon_raw_peak_g", "forearm.samples")]
    assert json.loads((tmp_path / "fused" / "batch.json").read_text())["engine"] == f"Dask at {address} (2 workers)"
    # the reports, on the cluster, to file:// URLs, from the environment's scheduler address
    url = f"file://{tmp_path / 'reports'}"
    _ok("report", tmp_path / "fused", "-o", url, "-q", env={"DASK_SCHEDULER_ADDRESS": address})
    for seed in SEEDS:
        ours = json.loads((tmp_path / "reports" / f"s{seed}" / "summary.json").read_text())
        _ok("report", d / "fused1" / f"s{seed}.mcap", "-o", tmp_path / f"r{seed}", "-q")
        theirs = json.loads((tmp_path / f"r{seed}" / "summary.json").read_text())
        assert {k: v for k, v in ours.items() if k != "source"} == {k: v for k, v in theirs.items() if k != "source"}
    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "fused").iterdir() if p.suffix == ".mcap"}
    r = _invoke("fuse", d / "recs", "-o", tmp_path / "fused", "--scheduler", address, "--skip-existing", "-q")
    assert [row["status"] for row in _rows(tmp_path / "fused")] == ["failed", "skipped", "skipped", "skipped"]
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "fused").iterdir() if p.suffix == ".mcap"} == stamps
    # an explicit --jobs beats the environment's scheduler
    r = _invoke("fuse", d / "recs" / "s1.mcap", d / "recs" / "s2.mcap", "-o", tmp_path / "local", "--jobs", "1", "-q",
                env={"DASK_SCHEDULER_ADDRESS": address})
    assert r.exit_code == 0 and json.loads((tmp_path / "local" / "batch.json").read_text())["engine"] == "in process"
