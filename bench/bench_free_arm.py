"""Arm segments without lever arms: armtrack's forward filter beside VQF on simulated arm recordings.

    cd /tmp && python3 /path/to/armtrack/bench/bench_free_arm.py [--seeds 1 2 3 4] [--duration 60] [--jobs 2]
                                                                 [--json OUT] [--no-cv] [--quick]

Cases: ``armtrack simulate --motion M --duration 60 --rate R --profile P --seed S --joint elbow
--mounts random --geometry unknown [--wobble 8]`` (two sensors on an arm, no arm.json: what
``armtrack import`` of two CSV files gives), every combination of

- the motion: ``joint`` (daily-activity moves, the forearm up to ~700 deg/s), ``fast``,
  ``session``, ``swing``;
- the rate: 40, 100 or 200 Hz; the profile: ``modern`` or ``paper`` (the paper's gyros clip at
  300 deg/s, which ``joint`` exceeds: those cases are shown apart and left out of the ratios);
- the mounts: rigid or strapped on soft tissue (``--wobble 8``);
- the seed (``--seeds``);

and, for each recording, the sensors as recorded (raw: uncalibrated, the profile's bias, scale,
cross-axis errors) or corrected with the file's ``truth_calibration.json`` (``fuse --cal``), and
6-axis (the field left out) or 9-axis (the field where ``fuse --magnetometer auto`` takes it;
VQF 9D gets it always).

Estimators, on the same samples (the inputs ``armtrack fuse`` builds: the pipeline's own
functions):

- ``after``: ``armtrack fuse``'s filter for these segments, :meth:`FusionSettings.free_arm`;
- ``before``: :meth:`FusionSettings.free_imu` (the hand-held settings fuse took until now);
- ``VQF``: ``vqf.VQF(Ts).updateBatchFullState(gyr, acc[, mag])`` quat6D / quat9D (2.1.2; what
  ``qmt.oriEstVQF`` runs).

Scores: inclination RMSE against ``/truth/<segment>/orientation`` over the whole recording (deg;
the BROAD metric, :func:`armtrack.metrics.evaluate_orientation`); the gyro-bias error, the
largest |b_est - b_true| after the first 10 s (deg/s; b_true is ``truth_calibration.json``'s,
zero once corrected). Tables give medians; a group is one motion x rate x profile x
calibration x segment x axes (its wobbles and seeds), and its ratio the median of after / VQF.

Cross-validation (6-axis): a grid of the settings one would tune (GRID, over free_arm) on every
recording; the setting with the lowest geometric mean of after / VQF on one half of the cases is
measured on the other half, for two splits (odd / even seeds; the motions joint and session /
fast and swing), both ways. Ablation (6-axis): free_arm with each of its choices undone in turn
(ABLATIONS).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import sys
import tempfile
import time
from dataclasses import replace

import numpy as np

MOTIONS = ("joint", "fast", "session", "swing")
RATES = (40.0, 100.0, 200.0)
PROFILES = ("modern", "paper")
WOBBLES = (0.0, 8.0)
SEGMENTS = ("upper_arm", "forearm")
BIAS_SKIP_S = 10.0
#: the settings tuned in the cross-validation (FusionSettings fields, over free_arm; angles deg)
GRID = {"tilt_sigma_deg": (1.0, 1.5, 2.0), "motion_lever_m": (0.5, 0.7, 1.0), "gyro_scale_tau_s": (0.2, 0.3, 0.5)}
#: free_arm with one of its choices undone (6-axis): what each is worth (FusionSettings fields; angles deg)
ABLATIONS = {
    "low-pass in the world frame": {"acc_lowpass_frame": "world"},
    "tilt noise per sample (3 deg)": {"tilt_tau_s": 0.0, "tilt_sigma_deg": 3.0},
    "no growth with the rate": {"motion_lever_m": 0.0},
    "scale error white (0.5 %)": {"gyro_scale_sigma": 0.005, "gyro_scale_tau_s": 0.0},
    "clipped rate white (0.5 rad/s)": {"saturated_rate_sigma": 0.5, "saturated_rate_tau_s": 0.0},
    "bias drift 0.002 deg/s/sqrt(s)": {"bias_random_walk_deg": 0.002},
    "rest from each sample": {"rest_mean": False},
    "rest below 2 deg/s": {"rest_rate_deg": 2.0},
}
#: the issue's cases: joint, 120 s, modern, raw, 6-axis
ISSUE_CASES = ({"rate": 100.0, "wobble": 0.0}, {"rate": 40.0, "wobble": 8.0})


def clipped(profile: str, motion: str) -> bool:
    """The paper's gyros clip at 300 deg/s; the joint motion turns the forearm at up to ~700."""
    return profile == "paper" and motion == "joint"


def simulate(path, motion, rate, profile, wobble, seed, duration):
    from armtrack.cli.main import cli
    args = ["simulate", "--motion", motion, "--duration", str(duration), "--rate", str(rate), "--profile", profile,
            "--seed", str(seed), "--joint", "elbow", "--mounts", "random", "--geometry", "unknown",
            "--wobble", str(wobble), "-q", "-o", path]
    try:
        cli(args, standalone_mode=False)
    except SystemExit as e:
        if e.code:
            raise


def fuse_inputs(path, cal: bool, nine: bool):
    """Per segment: the SegmentInput ``fuse`` builds (raw or with the truth calibration; the field
    as ``--magnetometer auto|ignore`` decides), the field VQF 9D gets, the true bias (rad/s), the
    true attitude; and the fuse job (its settings)."""
    from armtrack.calibration.cal_json import load_calibration
    from armtrack.fusion.arm import interpolate_rows
    from armtrack.pipeline.engine.source import open_whole
    from armtrack.pipeline.fuse.bank import read_blocks, read_fields, segment_feed
    from armtrack.pipeline.fuse.feed import field_samples
    from armtrack.pipeline.fuse.run import _decisions, _job
    from armtrack.quaternion import quaternion_interpolate
    src = open_whole(path, None)  # the recording whole (its truth too): one block a segment
    rec = src.rec
    truth_cal = json.loads(rec.attachment("truth_calibration.json").data.decode())
    cal_dict = load_calibration(json.dumps(truth_cal), "truth_calibration.json") if cal else None
    job = _job(rec, "both", None, "armtrack", "auto")
    segments = sorted(rec.segments)
    feeds = {seg: segment_feed(src, seg, cal_dict) for seg in segments}
    every = {}  # each segment's field samples as the filter takes them (VQF 9D gets them too)
    for seg, feed in feeds.items():
        if feed.topics["mag"]:
            m = rec.topic(feed.topics["mag"])
            every[seg] = field_samples(feed.topics["mag"], m.t, m["magnetic_field"], feed.cal)
    fields = read_fields(src, feeds) if nine else {seg: (None, None) for seg in every}
    decisions = _decisions(fields, "auto" if nine else "ignore", {seg: f.corrected for seg, f in feeds.items()})
    for seg, d in decisions.items():
        if not d.used:
            feeds[seg].leave_out_field()
    inputs = {}
    for blocks in read_blocks(src, feeds):
        for seg, b in blocks.items():
            if b is not None:
                inputs[seg] = b  # the whole recording comes as one block
    out = {}
    for seg in SEGMENTS:
        used = seg in decisions and decisions[seg].used
        x = inputs[seg]
        t_ns = np.rint(x.t_s * 1e9).astype(np.int64)
        vqf_mag = interpolate_rows(t_ns, *every[seg]) if nine and seg in every else None
        b_true = np.zeros(3) if cal else np.asarray(truth_cal["segments"][seg]["gyroscope"]["bias"], float)
        truth = rec.topic(f"/truth/{seg}/orientation")
        out[seg] = (x, vqf_mag, b_true, quaternion_interpolate(t_ns, truth.t, truth["quaternion"]), used)
    return out, job, segments


def _errors(t_s, q, q_true) -> dict:
    """Inclination and heading RMSE, deg (the heading counts only where a field steered it)."""
    from armtrack.metrics import evaluate_orientation
    t_ns = np.rint(np.asarray(t_s) * 1e9).astype(np.int64)
    e = evaluate_orientation(t_ns, q, t_ns, q_true)
    return {"inclination": float(e.inclination_rmse_deg), "heading": float(e.heading_rmse_deg)}


def _inclination(t_s, q, q_true) -> float:
    return _errors(t_s, q, q_true)["inclination"]


def _bias_error(t_s, b, b_true) -> float:
    late = t_s - t_s[0] >= BIAS_SKIP_S
    return float(np.degrees(np.linalg.norm(b[late] - b_true, axis=1).max())) if late.any() else float("nan")


def _vqf(x, mag):
    from vqf import VQF
    out = VQF(float(np.median(np.diff(x.t_s)))).updateBatchFullState(
        np.ascontiguousarray(x.gyro), np.ascontiguousarray(x.acc), None if mag is None else np.ascontiguousarray(mag))
    return (out["quat6D"] if mag is None else out["quat9D"]), out["bias"]


def grid_settings(base):
    for values in itertools.product(*GRID.values()):
        point = dict(zip(GRID, values))
        yield point, ablated(base, point)


def ablated(base, change: dict):
    """``base`` with ``change`` (FusionSettings fields; a name ending in _deg is in degrees)."""
    from armtrack.units import DEG
    return replace(base, **{(k[:-4] if k.endswith("_deg") else k): (v * DEG if k.endswith("_deg") else v)
                            for k, v in change.items()})


def run_recording(case: dict) -> list[dict]:
    """Every variant and estimator on one simulated recording: rows of scores."""
    from armtrack.fusion import FusionSettings
    from armtrack.fusion.arm import fuse_segment
    rows = []
    with tempfile.TemporaryDirectory() as work:
        path = os.path.join(work, "arm.mcap")
        simulate(path, case["motion"], case["rate"], case["profile"], case["wobble"], case["seed"], case["duration"])
        for cal, nine in itertools.product((False, True), (False, True)):
            inputs, job, segments = fuse_inputs(path, cal, nine)
            before = replace(FusionSettings.free_imu(), gyro_sampling=job.free_settings.gyro_sampling)
            for seg, (x, mag, b_true, q_true, used) in inputs.items():
                key = dict(case, cal=cal, axes="9D" if nine else "6D", segment=seg, field_used=used)
                settings = {"after": job.free_for(seg, segments), "before": before}
                for name, s in settings.items():
                    t0 = time.perf_counter()
                    r = fuse_segment(x, s).result
                    seconds = time.perf_counter() - t0
                    rows.append(dict(key, estimator=name, **_errors(x.t_s, r.q, q_true),
                                     bias=_bias_error(x.t_s, r.bias, b_true), seconds=seconds))
                t0 = time.perf_counter()
                q, b = _vqf(x, mag)
                seconds = time.perf_counter() - t0
                rows.append(dict(key, estimator="VQF", **_errors(x.t_s, q, q_true), bias=_bias_error(x.t_s, b, b_true),
                                 seconds=seconds))
                if case.get("ablation") and not nine:
                    for name, change in ABLATIONS.items():
                        r = fuse_segment(x, ablated(settings["after"], change)).result
                        rows.append(dict(key, estimator="ablation", point=name,
                                         inclination=_inclination(x.t_s, r.q, q_true),
                                         bias=_bias_error(x.t_s, r.bias, b_true)))
                if case.get("cv") and not nine:
                    for point, s in grid_settings(settings["after"]):
                        r = fuse_segment(x, s).result
                        rows.append(dict(key, estimator="grid", point=json.dumps(point, sort_keys=True),
                                         inclination=_inclination(x.t_s, r.q, q_true),
                                         bias=_bias_error(x.t_s, r.bias, b_true)))
    return rows


def _ratios(df, est="after"):
    """Per run: log(est / VQF) inclination, the paper's clipped joint left out."""
    key = ["motion", "rate", "profile", "wobble", "seed", "cal", "axes", "segment"]
    d = df[~df.apply(lambda r: clipped(r.profile, r.motion), axis=1)]
    a = d[d.estimator == est].set_index(key).inclination
    v = d[d.estimator == "VQF"].set_index(key).inclination
    return np.log(a / v.reindex(a.index))


def print_tables(df) -> dict:
    out = {}
    cal_name = {False: "raw", True: "calibrated"}
    ests = ("VQF", "before", "after")
    print("\n## Inclination RMSE (deg), median over rates, wobbles, seeds and 6/9 axes: VQF / before / after\n")
    print("| motion | profile | sensors | upper arm | forearm |")
    print("| --- | --- | --- | ---: | ---: |")
    for m, p, c in itertools.product(MOTIONS, PROFILES, (False, True)):
        d = df[(df.motion == m) & (df.profile == p) & (df.cal == c)]
        if d.empty:
            continue
        cells = [" / ".join(f"{d[(d.segment == s) & (d.estimator == e)].inclination.median():.2f}" for e in ests)
                 for s in SEGMENTS]
        note = " (gyro clips)" if clipped(p, m) else ""
        print(f"| {m} | {p}{note} | {cal_name[c]} | {cells[0]} | {cells[1]} |")
    for title, col, values in (("rate", "rate", RATES), ("mounts (wobble, deg)", "wobble", WOBBLES),
                               ("axes", "axes", ("6D", "9D"))):
        print(f"\n## By {title}: inclination RMSE (deg), median, VQF / before / after (the paper's clipped joint "
              f"left out)\n")
        print(f"| {title} | upper arm | forearm |\n| --- | ---: | ---: |")
        d0 = df[~((df.profile == "paper") & (df.motion == "joint"))]
        for v in values:
            d = d0[d0[col] == v]
            if d.empty:
                continue
            cells = [" / ".join(f"{d[(d.segment == s) & (d.estimator == e)].inclination.median():.2f}" for e in ests)
                     for s in SEGMENTS]
            print(f"| {v if isinstance(v, str) else f'{v:g}'} | {cells[0]} | {cells[1]} |")
    print("\n## 9-axis, where fuse took the field: heading RMSE (deg), median, VQF / before / after (runs)\n")
    print("| profile | sensors | upper arm | forearm |\n| --- | --- | ---: | ---: |")
    nine = df[(df["axes"] == "9D") & df.field_used & ~((df.profile == "paper") & (df.motion == "joint"))]
    for p, c in itertools.product(PROFILES, (False, True)):
        d = nine[(nine.profile == p) & (nine.cal == c)]
        if d.empty:
            continue
        cells = [" / ".join(f"{d[(d.segment == s) & (d.estimator == e)].heading.median():.2f}" for e in ests)
                 + f" ({len(d[(d.segment == s) & (d.estimator == 'after')])})" for s in SEGMENTS]
        print(f"| {p} | {cal_name[c]} | {cells[0]} | {cells[1]} |")
    print("\n## Gyro-bias error after the first 10 s (deg/s): median / largest, VQF | before | after\n")
    print("| profile | sensors | upper arm | forearm |\n| --- | --- | ---: | ---: |")
    for p, c in itertools.product(PROFILES, (False, True)):
        d = df[(df.profile == p) & (df.cal == c) & ~((df.profile == "paper") & (df.motion == "joint"))]
        if d.empty:
            continue
        cells = [" / ".join(f"{d[(d.segment == s) & (d.estimator == e)].bias.median():.2f}" for e in ests)
                 + " (largest " + " / ".join(f"{d[(d.segment == s) & (d.estimator == e)].bias.max():.2f}" for e in ests)
                 + ")" for s in SEGMENTS]
        print(f"| {p} | {cal_name[c]} | {cells[0]} | {cells[1]} |")
    print("\n## After / VQF (inclination), the paper's clipped joint left out\n")
    print("| estimator | geometric mean | runs no worse | groups no worse | worst group | its median ratio |")
    print("| --- | ---: | ---: | ---: | --- | ---: |")
    for est in ("before", "after"):
        r = _ratios(df, est)
        groups = r.groupby(level=["motion", "rate", "profile", "cal", "axes", "segment"]).median()
        worst = groups.idxmax()
        out[est] = {"geometric_mean": float(np.exp(r.mean())), "runs_no_worse": float((r <= 0).mean()),
                    "groups_no_worse": float((groups <= 0).mean()), "worst_group": list(map(str, worst)),
                    "worst_group_ratio": float(np.exp(groups.max()))}
        print(f"| {est} | {np.exp(r.mean()):.3f} | {(r <= 0).mean():.0%} | {(groups <= 0).mean():.0%} | "
              f"{' '.join(map(str, worst))} | {np.exp(groups.max()):.2f} |")
    t = df[df.estimator.isin(ests)].groupby("estimator").seconds.sum()
    print("\nseconds of estimator calls: " + ", ".join(f"{e} {t[e]:.1f} s" for e in ests if e in t))
    medians = {e: df[df.estimator == e].groupby(["motion", "profile", "cal", "segment"]).inclination.median()
               for e in ests}
    out["medians"] = {e: {" ".join(map(str, k)): float(v) for k, v in m.items()} for e, m in medians.items()}
    return out


#: the cross-validation's halves: name -> which rows of a table belong to it
HALVES = {"odd seeds": lambda d: d.seed % 2 == 1, "even seeds": lambda d: d.seed % 2 == 0,
          "joint, session": lambda d: d.motion.isin(["joint", "session"]),
          "fast, swing": lambda d: d.motion.isin(["fast", "swing"])}
SPLITS = (("odd seeds", "even seeds"), ("even seeds", "odd seeds"), ("joint, session", "fast, swing"),
          ("fast, swing", "joint, session"))


def cross_validate(df) -> dict:
    key = ["motion", "rate", "profile", "wobble", "seed", "cal", "axes", "segment"]
    d = df[(df["axes"] == "6D") & ~df.apply(lambda r: clipped(r.profile, r.motion), axis=1)]
    vqf = d[d.estimator == "VQF"].set_index(key).inclination

    def log_ratios(est):
        e = d[d.estimator == est].copy()
        e["lr"] = np.log(e.inclination.to_numpy() / vqf.reindex(e.set_index(key).index).to_numpy())
        return e

    grid, after = log_ratios("grid"), log_ratios("after")
    score = lambda sub: sub.groupby("point").lr.mean().apply(np.exp)  # noqa: E731
    print("\n## Cross-validation (6-axis): geometric mean of after / VQF inclination; grid "
          + " x ".join(f"{k} {list(vals)}" for k, vals in GRID.items()) + "\n")
    print("| chosen on | measured on | chosen | on its half | on the other | the other's own best | defaults there |")
    print("| --- | --- | --- | ---: | ---: | ---: | ---: |")
    all_scores = score(grid)
    out = {"best_on_all": json.loads(all_scores.idxmin()), "best_on_all_score": float(all_scores.min()),
           "defaults_on_all": float(np.exp(after.lr.mean()))}
    for on, then in SPLITS:
        s_on, s_then = score(grid[HALVES[on](grid)]), score(grid[HALVES[then](grid)])
        if s_on.empty or s_then.empty:
            continue
        best = s_on.idxmin()
        defaults = float(np.exp(after[HALVES[then](after)].lr.mean()))
        out[f"{on} -> {then}"] = {"chosen": json.loads(best), "on_its_half": float(s_on[best]),
                                  "on_the_other": float(s_then[best]), "the_others_best": float(s_then.min()),
                                  "defaults_there": defaults}
        print(f"| {on} | {then} | {best} | {s_on[best]:.3f} | {s_then[best]:.3f} | {s_then.min():.3f} | "
              f"{defaults:.3f} |")
    print(f"\nbest on all: {all_scores.idxmin()} ({all_scores.min():.3f}); defaults (free_arm): "
          f"{out['defaults_on_all']:.3f}")
    return out


def ablation_table(df) -> dict:
    """free_arm with one choice undone, beside free_arm itself (6-axis, the clipped joint apart)."""
    key = ["motion", "rate", "profile", "wobble", "seed", "cal", "axes", "segment"]
    d = df[df["axes"] == "6D"]
    vqf = d[d.estimator == "VQF"].set_index(key).inclination
    print("\n## free_arm with one choice undone (6-axis): inclination after / VQF, geometric mean (the paper's "
          "clipped joint apart) and worst group; median inclination (deg) and bias error (deg/s)\n")
    print("| settings | raw | calibrated | worst group | clipped joint | inclination | bias error |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    out = {}
    variants = [("free_arm", d[d.estimator == "after"])] + [
        (name, d[(d.estimator == "ablation") & (d.point == name)]) for name in ABLATIONS]
    for name, e in variants:
        lr = np.log(e.inclination.to_numpy() / vqf.reindex(e.set_index(key).index).to_numpy())
        e = e.assign(lr=lr)
        free = ~e.apply(lambda r: clipped(r.profile, r.motion), axis=1)
        groups = e[free].groupby(["motion", "rate", "profile", "cal", "segment"]).lr.median()
        row = {c: float(np.exp(e[free & (e.cal == cal)].lr.mean())) for c, cal in (("raw", False), ("calibrated", True))}
        row.update(worst_group=float(np.exp(groups.max())), clipped=float(np.exp(e[~free].lr.mean())),
                   inclination=float(e[free].inclination.median()), bias=float(e[free].bias.median()))
        out[name] = row
        print(f"| {name} | {row['raw']:.3f} | {row['calibrated']:.3f} | {row['worst_group']:.2f} | "
              f"{row['clipped']:.3f} | {row['inclination']:.2f} | {row['bias']:.3f} |")
    return out


def issue_cases(duration: float = 120.0) -> list[dict]:
    """The issue's two recordings (joint, 120 s, modern, seed 1, raw, 6-axis): inclination and bias."""
    rows = []
    for c in ISSUE_CASES:
        case = dict(motion="joint", profile="modern", seed=1, duration=duration, **c)
        rows += [r for r in run_recording(case) if not r["cal"] and r["axes"] == "6D"]
    print(f"\n## The issue's cases (joint, {duration:g} s, modern, seed 1, raw, 6-axis): inclination RMSE (deg) / "
          f"bias error after 10 s (deg/s), VQF | before | after\n")
    print("| rate, wobble | upper arm | forearm |\n| --- | ---: | ---: |")
    for c in ISSUE_CASES:
        cells = []
        for seg in SEGMENTS:
            got = {r["estimator"]: r for r in rows if r["rate"] == c["rate"] and r["segment"] == seg}
            cells.append(" / ".join(f"{got[e]['inclination']:.2f}" for e in ("VQF", "before", "after")) + " | "
                         + " / ".join(f"{got[e]['bias']:.2f}" for e in ("VQF", "before", "after")))
        print(f"| {c['rate']:g} Hz, {c['wobble']:g} deg | {cells[0]} | {cells[1]} |")
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4])
    p.add_argument("--duration", type=float, default=60.0, help="s per recording")
    p.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1), help="recordings at a time")
    p.add_argument("--json", default=None, metavar="OUT", help="write the results as JSON")
    p.add_argument("--no-cv", action="store_true", help="skip the cross-validation's grid and the ablation")
    p.add_argument("--quick", action="store_true", help="seed 1, joint and fast, 100 Hz, no cross-validation")
    args = p.parse_args(argv)

    import multiprocessing as mp
    from importlib.metadata import version

    import pandas as pd

    motions, rates, seeds = (("joint", "fast"), (100.0,), [1]) if args.quick else (MOTIONS, RATES, args.seeds)
    cv = not (args.no_cv or args.quick)
    cases = [dict(motion=m, rate=r, profile=pr, wobble=w, seed=s, duration=args.duration, cv=cv, ablation=cv)
             for m, r, pr, w, s in itertools.product(motions, rates, PROFILES, WOBBLES, seeds)]
    print(f"command: {' '.join([os.path.basename(sys.executable)] + sys.argv)}")
    print(f"{len(cases)} recordings of {args.duration:g} s, each raw / calibrated, 6 / 9 axes; vqf {version('vqf')}, "
          f"armtrack {version('armtrack')}, numpy {np.__version__}, Python {platform.python_version()}, "
          f"{platform.machine()}, {os.cpu_count()} CPUs, {args.jobs} jobs")
    t0 = time.perf_counter()
    rows = []
    with mp.get_context("spawn").Pool(args.jobs) as pool:
        for got in pool.imap_unordered(run_recording, cases):
            rows += got
    df = pd.DataFrame(rows)
    print(f"{time.perf_counter() - t0:.0f} s")
    doc = {"summary": print_tables(df[~df.estimator.isin(["grid", "ablation"])])}
    if cv:
        doc["cross_validation"] = cross_validate(df)
        doc["ablation"] = ablation_table(df)
    doc["issue_cases"] = issue_cases()
    if args.json:
        tmp = args.json + ".tmp"
        with open(tmp, "w") as f:
            json.dump({**doc, "rows": df.to_dict("records")}, f, indent=1, default=str)
        os.replace(tmp, args.json)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
