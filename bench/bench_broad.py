"""BROAD benchmark: armtrack's forward filter and smoother beside VQF and offlineVQF, with cross-validation.

    cd /tmp && python3 /path/to/armtrack/bench/bench_broad.py [--data DIR] [--repeat 3] [--json OUT]

Every ``*.csv.gz`` trial of ``../shared/data/broad`` (relative to the repository; ``--data``
overrides) is read with pandas, and these estimators run on its raw gyroscope (rad/s),
accelerometer (m/s^2) and magnetometer (uT; armtrack takes tesla) data, in the same run:

- ``VQF``: ``vqf.VQF(Ts).updateBatch(gyr, acc, mag)["quat9D"]`` (online, causal);
- ``offlineVQF``: ``vqf.offlineVQF(gyr, acc, mag, Ts)["quat9D"]`` (acausal, whole record);
- ``armtrack forward``: ``armtrack.fusion.estimate_orientation(t, gyr, acc, mag,
  settings=FusionSettings.free_imu())``, causal in everything it uses;
- ``armtrack smoother``: the same with ``smoother=True`` (offline, RTS).

Errors follow the benchmark (``armtrack.metrics``): e = q_est (x) q_gt^-1, total / heading /
inclination RMSE in degrees over the ``movement`` samples with a reference; a class's figure is
the mean of its trials' (undisturbed 01-23, tapping and vibration 24-27, magnet 28-39).

Cross-validation: a small grid of the settings one would tune (GRID) is run on every trial, and
each trial's total is reported four ways side by side: at the defaults (themselves chosen on
these trials), held-in (the grid's best on all trials), leave-one-trial-out (the best on the
other trials) and leave-one-class-out (the best on the trials of the other classes). Issue 26's
goals are checked on each. Speeds: samples per second of the estimator call alone, median of
``--repeat`` runs, taken in rounds of the four estimators in turn (median over trials, the goal's
figure; and pooled, all the trials' samples over all their time, which does not jump as the
median trial changes between the smoother's one and two forward passes).

``--gyro-offset X Y Z`` (deg/s) adds a constant to every trial's gyroscope: the zero-rate offset
of an uncalibrated consumer gyro, which an estimator must learn (VQF clips its estimate at 2
deg/s).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from armtrack.units import DEG

DEFAULT_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "broad"
CLASSES = (("undisturbed", 1, 23), ("tapping/vibration", 24, 27), ("magnet", 28, 39))
#: the settings tuned in the cross-validation (FusionSettings fields), per estimator
GRID = {
    "forward": {"heading_sigma": [7.5 * DEG, 10 * DEG, 15 * DEG], "acc_lowpass_tau_s": [1.0, 2.0, 3.0]},
    "smoother": {"heading_sigma": [7.5 * DEG, 10 * DEG, 15 * DEG], "acc_lowpass_tau_s": [1.0, 2.0, 3.0],
                 "smoother_heading_factor": [1.0, 1.25, 1.5, 2.0]},
}
PUBLISHED = {  # BROAD paper, all 39 trials, parameters tuned over all trials: total/heading/incl deg
    "Madgwick": (4.96, 3.92, 2.71),
    "Mahony": (7.49, 6.30, 3.70),
}


def trial_class(name: str) -> str:
    number = int(name[:2])
    return next(c for c, lo, hi in CLASSES if lo <= number <= hi)


def trial_paths(data: Path) -> list[Path]:
    """The BROAD trials (*.csv.gz) in ``data``, sorted; none: an Error: line on stderr, and []."""
    paths = sorted(data.glob("*.csv.gz"))
    if not paths:
        print(f"Error: no BROAD trials (*.csv.gz) in {data} (use --data DIR)", file=sys.stderr)
    return paths


def load_trial(path: Path) -> dict:
    import pandas as pd

    d = pd.read_csv(path)
    c = lambda *cols: np.ascontiguousarray(d[list(cols)].to_numpy(dtype=float))  # noqa: E731
    t_s = d["t"].to_numpy(dtype=float)
    return {
        "t_s": t_s,
        "t_ns": np.rint(t_s * 1e9).astype(np.int64),
        "Ts": float(np.median(np.diff(t_s))),
        "gyr": c("gyr_x", "gyr_y", "gyr_z"),
        "acc": c("acc_x", "acc_y", "acc_z"),
        "mag": c("mag_x", "mag_y", "mag_z"),
        "q_gt": c("gt_qw", "gt_qx", "gt_qy", "gt_qz"),
        "movement": d["movement"].to_numpy() > 0.5,
    }


def estimators(settings) -> dict:
    from vqf import VQF, offlineVQF

    from armtrack.fusion import estimate_orientation

    def ours(smoother):
        return lambda tr: estimate_orientation(tr["t_s"], tr["gyr"], tr["acc"], tr["mag"] * 1e-6, settings=settings,
                                               smoother=smoother).q
    return {
        "VQF": lambda tr: VQF(tr["Ts"]).updateBatch(tr["gyr"], tr["acc"], tr["mag"])["quat9D"],
        "offlineVQF": lambda tr: offlineVQF(tr["gyr"], tr["acc"], tr["mag"], tr["Ts"])["quat9D"],
        "armtrack forward": ours(False),
        "armtrack smoother": ours(True),
    }


def score(q: np.ndarray, tr: dict) -> dict:
    from armtrack.metrics import evaluate_orientation

    e = evaluate_orientation(tr["t_ns"], q, tr["t_ns"], tr["q_gt"], mask=tr["movement"])
    return {"total": e.total_rmse_deg, "heading": e.heading_rmse_deg, "inclination": e.inclination_rmse_deg}


def timed(fns: dict, tr: dict, repeat: int) -> dict:
    """{name: (q, median s)} of each estimator's call on the trial, ``repeat`` runs each, in rounds
    of all of them in turn, so that a slow spell of the machine falls on every estimator alike."""
    head = {k: (v[:2000] if isinstance(v, np.ndarray) else v) for k, v in tr.items()}
    for fn in fns.values():
        fn(head)  # warm-up: imports, JIT
    times, q = {name: [] for name in fns}, {}
    for _ in range(repeat):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            q[name] = fn(tr)
            times[name].append(time.perf_counter() - t0)
    return {name: (np.asarray(q[name], float), statistics.median(times[name])) for name in fns}


def means(rows: dict, trials: list[str]) -> dict:
    return {k: float(np.mean([rows[t][k] for t in trials])) for k in ("total", "heading", "inclination")}


def fmt(r: dict) -> str:
    return f"{r['total']:.2f} / {r['heading']:.2f} / {r['inclination']:.2f}"


def run_grid(trials: dict, base, smoother: bool) -> list[tuple[dict, dict]]:
    """Every point of GRID (the estimator's axes) on every trial: [(setting, {trial: total})]."""
    from armtrack.fusion import estimate_orientation

    axes = GRID["smoother" if smoother else "forward"]
    grid = []
    for values in itertools.product(*axes.values()):
        s = replace(base, **dict(zip(axes, values)))
        totals = {t: score(estimate_orientation(tr["t_s"], tr["gyr"], tr["acc"], tr["mag"] * 1e-6, settings=s,
                                                smoother=smoother).q, tr)["total"] for t, tr in trials.items()}
        grid.append((dict(zip(axes, values)), totals))
    return grid


def cross_validate(grid: list[tuple[dict, dict]], names: list[str]) -> dict:
    """Held-in and held-out figures of a grid: held-in, the point best (mean total) on all trials,
    measured on each; leave-one-trial-out, the point best on the other trials, measured on the one
    left out; leave-one-class-out, the point best on the other classes, measured on the class."""
    best = lambda ts: min(grid, key=lambda g: float(np.mean([g[1][t] for t in ts])))  # noqa: E731
    held_in = best(names)
    loo, loo_pick = {}, {}
    for t in names:
        g = best([u for u in names if u != t])
        loo[t], loo_pick[t] = g[1][t], g[0]
    loco, loco_pick = {}, {}
    for c, _, _ in CLASSES:
        inside = [t for t in names if trial_class(t) == c]
        if inside and len(inside) < len(names):
            g = best([t for t in names if trial_class(t) != c])
            loco_pick[c] = g[0]
            loco.update({t: g[1][t] for t in inside})
    return {"held_in": {t: held_in[1][t] for t in names}, "held_in_setting": held_in[0],
            "loo": loo, "loo_settings": loo_pick, "loco": loco, "loco_settings": loco_pick,
            "grid": [{"settings": g, "mean_total": float(np.mean([tot[t] for t in names]))} for g, tot in grid]}


def shown(setting: dict) -> str:
    """A grid point with its units (angles in deg)."""
    return ", ".join(f"{k} {v / DEG:g} deg" if k.endswith("sigma") else f"{k} {v:g}" + (" s" if k.endswith("_s") else "")
                     for k, v in sorted(setting.items()))


def goals(vqf: dict, off: dict, fwd: dict, smo: dict, groups: list) -> dict:
    """Issue 26's goals on per-trial totals (deg): class means against VQF / offlineVQF, per-trial
    ratios, and the smoother against the forward filter."""
    m = lambda r, ts: float(np.mean([r[t] for t in ts]))  # noqa: E731
    names = groups[-1][1]
    return {
        "forward <= 0.85 x VQF, all and each class": all(m(fwd, ts) <= 0.85 * m(vqf, ts) for _, ts in groups),
        "smoother <= 0.75 x offlineVQF, all and each class": all(m(smo, ts) <= 0.75 * m(off, ts) for _, ts in groups),
        "no trial forward > 1.25 x VQF": all(fwd[t] <= 1.25 * vqf[t] for t in names),
        "no trial smoother > 1.1 x offlineVQF": all(smo[t] <= 1.1 * off[t] for t in names),
        "smoother <= forward + 0.05 deg on every trial": all(smo[t] <= fwd[t] + 0.05 for t in names),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, default=DEFAULT_DATA, help="directory of the BROAD *.csv.gz trials")
    p.add_argument("--repeat", type=int, default=3, help="timed runs per estimator and trial (median)")
    p.add_argument("--json", type=Path, default=None, metavar="OUT", help="write the results as JSON")
    p.add_argument("--no-cv", action="store_true", help="skip the cross-validation")
    p.add_argument("--gyro-offset", type=float, nargs=3, default=None, metavar=("X", "Y", "Z"),
                   help="deg/s added to every trial's gyroscope (an uncalibrated gyro's offset)")
    args = p.parse_args(argv)

    from importlib.metadata import version

    from armtrack.fusion import FusionSettings

    paths = trial_paths(args.data)
    if not paths:
        return 1
    print(f"command: {' '.join([os.path.basename(sys.executable)] + sys.argv)}")
    print(f"BROAD, {len(paths)} trials from {args.data}; vqf {version('vqf')}, armtrack {version('armtrack')}, "
          f"numpy {np.__version__}, Python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} CPUs; "
          f"median of {args.repeat} runs")
    settings = FusionSettings.free_imu()
    est = estimators(settings)
    trials, rows, speed = {}, {name: {} for name in est}, {name: [] for name in est}
    spent = {name: [] for name in est}  # (samples, s) per trial
    for path in paths:
        name = path.name[: -len(".csv.gz")]
        tr = trials[name] = load_trial(path)
        if args.gyro_offset is not None:
            tr["gyr"] = tr["gyr"] + np.radians(args.gyro_offset)
        for e_name, (q, dt) in timed(est, tr, args.repeat).items():
            rows[e_name][name] = score(q, tr)
            speed[e_name].append(len(tr["t_s"]) / dt)
            spent[e_name].append((len(tr["t_s"]), dt))
        print(f"  {name}: " + "; ".join(f"{e} {fmt(rows[e][name])}" for e in est), flush=True)

    names = sorted(trials)
    print("\n## Total / heading / inclination RMSE (deg), per trial\n")
    print("| trial | " + " | ".join(est) + " |")
    print("| --- |" + " ---: |" * len(est))
    for t in names:
        print(f"| {t} | " + " | ".join(fmt(rows[e][t]) for e in est) + " |")
    groups = [(c, [t for t in names if trial_class(t) == c]) for c, _, _ in CLASSES] + [("all", names)]
    for c, ts in groups:
        if ts:
            print(f"| **mean, {c} ({len(ts)})** | " + " | ".join(fmt(means(rows[e], ts)) for e in est) + " |")
    # the median over trials is the goal's figure; the pooled rate (all samples over all the time)
    # does not jump when the median trial changes between the smoother's one and two forward passes
    pooled = {e: sum(n for n, _ in spent[e]) / sum(dt for _, dt in spent[e]) for e in est}
    print("\n| estimator | samples/s (median over trials) | samples/s (pooled) |\n| --- | ---: | ---: |")
    for e in est:
        print(f"| {e} | {statistics.median(speed[e]) / 1e6:.2f} M | {pooled[e] / 1e6:.2f} M |")

    total = {e: {t: rows[e][t]["total"] for t in names} for e in est}
    vqf, off = total["VQF"], total["offlineVQF"]
    print(f"\nthroughput: forward / VQF {statistics.median(speed['armtrack forward']) / statistics.median(speed['VQF']):.2f}x, "
          f"smoother / offlineVQF {statistics.median(speed['armtrack smoother']) / statistics.median(speed['offlineVQF']):.2f}x "
          "(goal >= 1.4x); pooled: forward / VQF "
          f"{pooled['armtrack forward'] / pooled['VQF']:.2f}x, smoother / offlineVQF "
          f"{pooled['armtrack smoother'] / pooled['offlineVQF']:.2f}x")
    variants = {"defaults": (total["armtrack forward"], total["armtrack smoother"])}
    cv = None
    if not args.no_cv:
        cv = {key: cross_validate(run_grid(trials, settings, key == "smoother"), names)
              for key in ("forward", "smoother")}
        for v in ("held_in", "loo", "loco"):
            variants[v] = (cv["forward"][v], cv["smoother"][v])
        print("\n## Cross-validation: total RMSE (deg); grids: "
              + "; ".join(f"{k} {len(list(itertools.product(*g.values())))} settings of {', '.join(g)}"
                          for k, g in GRID.items()))
        print("held-in: the grid's best on all trials; LOO: best on the other trials; LOCO: best on the other "
              "classes (the defaults were chosen on all of them)\n")
        cols = [("fwd", "forward", v) for v in variants] + [("smo", "smoother", v) for v in variants]
        print("| trial | VQF | offlineVQF | " + " | ".join(f"{a} {v}" for a, _, v in cols) + " |")
        print("| --- | ---: | ---: |" + " ---: |" * len(cols))
        fig = lambda key, v, t: variants[v][key == "smoother"][t]  # noqa: E731
        for t in names:
            print(f"| {t} | {vqf[t]:.2f} | {off[t]:.2f} | " + " | ".join(f"{fig(k, v, t):.2f}" for _, k, v in cols) + " |")
        m = lambda r, ts: float(np.mean([r[t] for t in ts]))  # noqa: E731
        for c, ts in groups:
            if ts:
                print(f"| **mean, {c} ({len(ts)})** | {m(vqf, ts):.2f} | {m(off, ts):.2f} | "
                      + " | ".join(f"{m(variants[v][k == 'smoother'], ts):.2f}" for _, k, v in cols) + " |")
        print("\n| class | " + " | ".join(f"fwd/VQF {v}" for v in variants) + " | "
              + " | ".join(f"smo/offlineVQF {v}" for v in variants) + " |")
        print("| --- |" + " ---: |" * (2 * len(variants)))
        for c, ts in groups:
            if ts:
                print(f"| {c} | " + " | ".join(f"{m(variants[v][0], ts) / m(vqf, ts):.2f}" for v in variants) + " | "
                      + " | ".join(f"{m(variants[v][1], ts) / m(off, ts):.2f}" for v in variants) + " |")
        for key in ("forward", "smoother"):
            r = cv[key]
            picks = {}
            for t, g in r["loo_settings"].items():
                picks.setdefault(shown(g), []).append(t[:2])
            print(f"{key}: held-in ({shown(r['held_in_setting'])}); LOO picks "
                  + "; ".join(f"({g}) for {' '.join(ts)}" for g, ts in picks.items()) + "; LOCO "
                  + "; ".join(f"{c} ({shown(g)})" for c, g in r["loco_settings"].items()))
    groups = [(c, ts) for c, ts in groups if ts]
    checks = {v: goals(vqf, off, f, s_, groups) for v, (f, s_) in variants.items()}
    print("\n## Issue 26's goals\n")
    print("| goal | " + " | ".join(variants) + " |\n| --- |" + " --- |" * len(variants))
    for g in checks["defaults"]:
        print(f"| {g} | " + " | ".join("yes" if checks[v][g] else "NO" for v in variants) + " |")
    for v, (f, s_) in variants.items():
        worst_f = max(names, key=lambda t: f[t] / vqf[t])
        worst_s = max(names, key=lambda t: s_[t] / off[t])
        worst_d = max(names, key=lambda t: s_[t] - f[t])
        print(f"{v}: worst forward / VQF {worst_f} {f[worst_f] / vqf[worst_f]:.2f}x; worst smoother / offlineVQF "
              f"{worst_s} {s_[worst_s] / off[worst_s]:.2f}x; worst smoother - forward {worst_d} "
              f"{s_[worst_d] - f[worst_d]:+.2f} deg")

    print("\nPublished (BROAD paper, all 39 trials, tuned over all): "
          + "; ".join(f"{k} {a:.2f} / {b:.2f} / {c:.2f}" for k, (a, b, c) in PUBLISHED.items()))
    if args.json:
        doc = {"data": str(args.data), "repeat": args.repeat, "trials": rows,
               "means": {e: {c: means(rows[e], ts) for c, ts in groups if ts} for e in est},
               "samples_per_s": {e: statistics.median(v) for e, v in speed.items()}, "samples_per_s_pooled": pooled,
               "checks": checks, "cross_validation": cv}
        args.json.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.json.with_name(args.json.name + ".tmp")
        tmp.write_text(json.dumps(doc, indent=2))
        tmp.replace(args.json)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
