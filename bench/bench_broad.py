"""BROAD benchmark: VQF (and armtrack, once its fusion exists) on the six development trials.

    cd /tmp && python3 /path/to/armtrack/bench/bench_broad.py [--data DIR] [--repeat 3] [--json OUT]

For each trial of ``../shared/data/broad`` (relative to the repository; ``--data`` overrides) the
CSV is read with pandas and these estimators run on the raw gyroscope (rad/s), accelerometer
(m/s^2) and magnetometer (uT, as in the file; VQF takes the field in arbitrary units) data:

- ``VQF 9D``: ``vqf.VQF(Ts).updateBatch(gyr, acc, mag)["quat9D"]`` (online, causal);
- ``offlineVQF 9D``: ``vqf.offlineVQF(gyr, acc, mag, Ts)["quat9D"]`` (acausal, whole record);
- ``VQF 6D`` and ``offlineVQF 6D``: the same without the magnetometer, inclination only;
- ``armtrack forward`` / ``armtrack smoother``: ``armtrack.fusion.filter.estimate_orientation(t_s, gyro,
  acc, mag_T, smoother=...)`` if that module exists (mag converted to tesla), else skipped.

VQF returns q_E<-S, Hamilton, scalar first, E = ENU with y along magnetic north: the same
convention as armtrack and the BROAD reference (checked per trial below: the estimate must rotate
the quasi-static specific force onto +z and the field onto +y/-z).

Errors follow the benchmark (``armtrack.metrics``): e = q_est (x) q_gt^-1, total / heading /
inclination RMSE in degrees over the ``movement`` samples with a reference (NaN rows skipped), and
the mean over the trials. Speeds are samples per second of the estimator call alone (median wall
time of ``--repeat`` runs, after one untimed warm-up on a short slice).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

DEFAULT_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "broad"
TRIALS = [
    "02_undisturbed_slow_rotation_B",
    "07_undisturbed_fast_rotation_B",
    "09_undisturbed_fast_rotation_with_breaks_B",
    "15_undisturbed_fast_translation_A",
    "24_disturbed_tapping_A",
    "32_disturbed_attached_magnet_1cm",
]
PUBLISHED = {  # BROAD paper, all 39 trials, parameters tuned over all trials: total/heading/incl deg
    "Madgwick": (4.96, 3.92, 2.71),
    "Mahony": (7.49, 6.30, 3.70),
}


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


def vqf_estimators():
    from vqf import VQF, offlineVQF

    return [
        ("VQF 9D", False, lambda tr: VQF(tr["Ts"]).updateBatch(tr["gyr"], tr["acc"], tr["mag"])["quat9D"]),
        ("offlineVQF 9D", False, lambda tr: offlineVQF(tr["gyr"], tr["acc"], tr["mag"], tr["Ts"])["quat9D"]),
        ("VQF 6D", True, lambda tr: VQF(tr["Ts"]).updateBatch(tr["gyr"], tr["acc"])["quat6D"]),
        ("offlineVQF 6D", True, lambda tr: offlineVQF(tr["gyr"], tr["acc"], None, tr["Ts"])["quat6D"]),
    ]


def armtrack_estimators():
    """The armtrack fusion, if it is there yet: (estimators, message).

    The intended interface is ``estimate_orientation(t_s, gyro, acc, mag=None, *, smoother=False)``
    returning q (n, 4); while the module is being written the bench also accepts a result object
    with a ``.q`` attribute, and runs the forward filter only if there is no ``smoother`` keyword.
    """
    import inspect

    try:
        fusion = importlib.import_module("armtrack.fusion.filter")
    except ImportError as exc:
        return [], f"armtrack.fusion.filter not available yet ({exc})"
    fn = getattr(fusion, "estimate_orientation", None)
    if not callable(fn):
        return [], "armtrack.fusion.filter not available yet (no estimate_orientation)"
    try:
        has_smoother = "smoother" in inspect.signature(fn).parameters
    except (TypeError, ValueError):
        has_smoother = True

    def run(smoother):
        def call(tr):
            kw = {"smoother": smoother} if has_smoother else {}
            settings = getattr(fusion, "FusionSettings", None)
            if settings is not None and hasattr(settings, "free_imu"):
                kw["settings"] = settings.free_imu()  # a hand-held IMU: no lever arm known
            res = fn(tr["t_s"], tr["gyr"], tr["acc"], tr["mag"] * 1e-6, **kw)
            return np.asarray(getattr(res, "q", res))
        return call

    est = [("armtrack forward", False, run(False))]
    note = None
    if has_smoother:
        est.append(("armtrack smoother", False, run(True)))
    else:
        note = ("armtrack.fusion.filter.estimate_orientation has no 'smoother' keyword yet: "
                "running the forward filter only")
    return est, note


def head(tr: dict, n: int) -> dict:
    out = dict(tr)
    for k in ("t_s", "t_ns", "gyr", "acc", "mag", "q_gt", "movement"):
        out[k] = np.ascontiguousarray(tr[k][:n])
    return out


def timed(fn, tr: dict, repeat: int):
    fn(head(tr, 2000))  # warm-up: imports, JIT
    times, q = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        q = fn(tr)
        times.append(time.perf_counter() - t0)
    return np.asarray(q, float), statistics.median(times)


def convention_check(q: np.ndarray, tr: dict) -> dict:
    """Does q (and, for contrast, its conjugate) map the data into the reference's ENU frame?

    Quasi-static samples (|a| within 0.3 m/s^2 of g, |gyro| < 0.3 rad/s, after the first 20 s):
    median angle between q (x) a (x) q* and +z, median world field (uT), and the median total error
    against the optical reference (all samples with a reference).
    """
    from armtrack.metrics import orientation_error
    from armtrack.quaternion import quaternion_conjugate, quaternion_rotate

    acc, gyr, mag = tr["acc"], tr["gyr"], tr["mag"]
    qs = (np.abs(np.linalg.norm(acc, axis=1) - 9.81) < 0.3) & (np.linalg.norm(gyr, axis=1) < 0.3)
    qs &= tr["t_s"] > 20.0
    res = {"samples": int(qs.sum())}
    for name, qq in (("q", q), ("conj", quaternion_conjugate(q))):
        a = quaternion_rotate(qq[qs], acc[qs])
        tilt = np.degrees(np.arccos(np.clip(a[:, 2] / np.linalg.norm(a, axis=1), -1, 1)))
        m = np.median(quaternion_rotate(qq[qs], mag[qs]), axis=0)
        err = np.degrees(np.nanmedian(orientation_error(qq, tr["q_gt"])[0]))
        res[name] = {"tilt_deg": float(np.median(tilt)), "acc_z": float(np.median(a[:, 2])),
                     "mag_uT": [float(x) for x in m], "median_total_error_deg": float(err)}
    return res


def fmt(x, nd=2):
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{nd}f}"


def print_table(name: str, rows: list[dict], six_axis: bool) -> None:
    print(f"\n### {name}" + (" (6-axis: inclination only)" if six_axis else "") + "\n")
    print("| trial | total RMSE (deg) | heading RMSE (deg) | inclination RMSE (deg) | samples/s |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(f"| {r['trial']} | {fmt(r['total_rmse_deg'])} | {fmt(r['heading_rmse_deg'])} | "
              f"{fmt(r['inclination_rmse_deg'])} | {r['samples_per_s'] / 1e6:.2f} M |")
    m = mean_of(rows)
    print(f"| **mean of {len(rows)}** | {fmt(m['total_rmse_deg'])} | {fmt(m['heading_rmse_deg'])} | "
          f"{fmt(m['inclination_rmse_deg'])} | {m['samples_per_s'] / 1e6:.2f} M |")


def mean_of(rows: list[dict]) -> dict:
    out = {}
    for k in ("total_rmse_deg", "heading_rmse_deg", "inclination_rmse_deg", "samples_per_s"):
        vals = [r[k] for r in rows if r[k] is not None]
        out[k] = float(np.mean(vals)) if vals else None
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, default=DEFAULT_DATA, help="directory of the BROAD *.csv.gz trials")
    p.add_argument("--repeat", type=int, default=3, help="timed runs per estimator and trial (median)")
    p.add_argument("--json", type=Path, default=None, metavar="OUT", help="write the results as JSON")
    p.add_argument("--no-armtrack", action="store_true", help="skip the armtrack estimator")
    args = p.parse_args(argv)

    from armtrack.metrics import evaluate_orientation

    paths = [args.data / f"{name}.csv.gz" for name in TRIALS]
    missing = [str(x) for x in paths if not x.exists()]
    if missing:
        print(f"Error: BROAD trials not found: {', '.join(missing)} (use --data DIR)", file=sys.stderr)
        return 1

    estimators = vqf_estimators()
    note = "skipped (--no-armtrack)"
    if not args.no_armtrack:
        extra, note = armtrack_estimators()
        estimators += extra
    if note:
        print(note)

    from importlib.metadata import PackageNotFoundError, version

    try:
        vqf_version = version("vqf")
    except PackageNotFoundError:
        vqf_version = "?"
    print(f"BROAD, {len(paths)} trials from {args.data}; vqf {vqf_version}, "
          f"numpy {np.__version__}, Python {platform.python_version()}, {platform.machine()}, "
          f"{os.cpu_count()} CPUs; median of {args.repeat} runs")

    results = {name: [] for name, _, _ in estimators}
    checks, failures = {}, {}
    for path, trial in zip(paths, TRIALS):
        tr = load_trial(path)
        n = len(tr["t_s"])
        ok_ref = np.all(np.isfinite(tr["q_gt"]), axis=1)
        print(f"\n{trial}: {n} samples, {tr['movement'].sum()} movement, "
              f"{(tr['movement'] & ok_ref).sum()} movement with reference, Ts {tr['Ts'] * 1e3:.3f} ms",
              flush=True)
        for name, six_axis, fn in estimators:
            try:
                q, dt = timed(fn, tr, args.repeat)
                if q.shape != (n, 4):
                    raise ValueError(f"returned shape {q.shape}, expected {(n, 4)}")
            except Exception as exc:  # an estimator under development must not stop the benchmark
                failures.setdefault(name, []).append(f"{trial}: {type(exc).__name__}: {exc}")
                print(f"  {name}: failed: {type(exc).__name__}: {exc}")
                continue
            err = evaluate_orientation(tr["t_ns"], q, tr["t_ns"], tr["q_gt"], mask=tr["movement"],
                                       six_axis=six_axis)
            results[name].append({"trial": trial, **err.as_dict(), "seconds": dt, "samples_per_s": n / dt})
            if name == "VQF 9D":
                c = convention_check(q, tr)
                checks[trial] = c
                print(f"  convention check (VQF 9D, {c['samples']} quasi-static samples): "
                      f"q(x)acc(x)q* tilt from +z {c['q']['tilt_deg']:.2f} deg, z {c['q']['acc_z']:.2f} m/s^2, "
                      f"field ({', '.join(f'{x:.1f}' for x in c['q']['mag_uT'])}) uT, median total error vs "
                      f"reference {c['q']['median_total_error_deg']:.2f} deg; with the conjugate: tilt "
                      f"{c['conj']['tilt_deg']:.2f} deg, error {c['conj']['median_total_error_deg']:.1f} deg")

    print("\n## Results (RMSE over the movement samples, degrees; speed of the estimator call)")
    for name, six_axis, _ in estimators:
        if results[name]:
            print_table(name, results[name], six_axis)

    print("\n### Published, for context (BROAD paper, all 39 trials, tuned over all; ours: 6 trials)\n")
    print("| filter | total (deg) | heading (deg) | inclination (deg) |")
    print("| --- | ---: | ---: | ---: |")
    for name, (tot, hd, inc) in PUBLISHED.items():
        print(f"| {name} | {tot:.2f} | {hd:.2f} | {inc:.2f} |")

    if failures:
        print("\nFailures:")
        for name, msgs in failures.items():
            for msg in msgs:
                print(f"  {name}: {msg}")

    if args.json:
        doc = {
            "data": str(args.data),
            "repeat": args.repeat,
            "environment": {"python": platform.python_version(), "numpy": np.__version__,
                            "vqf": vqf_version, "machine": platform.machine(),
                            "cpus": os.cpu_count()},
            "estimators": {name: {"six_axis": six, "trials": results[name], "mean": mean_of(results[name])}
                           for name, six, _ in estimators if results[name]},
            "armtrack": note or "run",
            "convention_check": checks,
            "failures": failures,
            "published_39_trials": {k: dict(zip(("total_deg", "heading_deg", "inclination_deg"), v))
                                    for k, v in PUBLISHED.items()},
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.json.with_name(args.json.name + ".tmp")
        tmp.write_text(json.dumps(doc, indent=2))
        tmp.replace(args.json)
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
