"""Simulated BROAD-like classes: armtrack's forward filter and smoother beside VQF and offlineVQF on
single-sensor cases with exact truth, one class of disturbance at a time.

    cd /tmp && python3 /path/to/armtrack/bench/bench_sim_classes.py [--seeds 4] [--duration 60] [--json OUT]

Each case is the forearm's module of ``armtrack simulate --motion joint --profile modern --rate
285.714 --mag-rate 285.714`` (BROAD's rate, its magnetometer resampled to it as BROAD's is), seed
1..--seeds, with the modern profile's sensor errors: the gyroscope raw (its bias left in, as
BROAD's is), the accelerometer and magnetometer corrected with the true calibration (BROAD's
magnetometer is off by about 0.5 uT of hard iron), per class:

- ``undisturbed``: the motion alone;
- ``tapping/vibration``: ``--impacts 0.5 --vibration 0.05`` (the taps and stretches of both
  modules; the forearm has about half);
- ``magnet``: ``--magnets 0.05 --attached-magnets 0.02``.

The estimators are bench_broad.py's (the same calls and settings: ``FusionSettings.free_imu()``),
and so is the score: total / heading / inclination RMSE, deg, of e = q_est (x) q_gt^-1, over the
samples after the first SETTLE_S seconds (BROAD's ``movement`` samples leave out the start's rest).
A class's figure is the median over its cases; the ratios are of the class medians.

``--set translation``: instead, translation_cases.py's hand-held translation (BROAD's "fast
translation" class): in a homogeneous field, and in a field that changes with the position (the
motion lifted into a gradient), scored over the motion.

``--room-gradient UT_PER_M``: every arm case in a room whose field changes with position
(``armtrack simulate --field-gradient``; a real room's few to 10 uT/m, BROAD's about 10 near
trial 15's path): the field's heading then differs by a few degrees from place to place, as
indoors, where the homogeneous field of the classes above is a lab's ideal.

``--set start``: the undisturbed cases started in motion (:func:`started_in_motion`): cut at
1.6 s (the first sample 0.1 s into the first movement, after the cases' 1.5 s of rest) and at
3.0 s (1.5 s into it), scored from 5 s after the new start.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_broad import estimators, fmt, score  # noqa: E402
from translation_cases import MOVE_S, REST_S  # noqa: E402

from armtrack.units import MICROTESLA  # noqa: E402

RATE_HZ = 285.714
SEGMENT = "forearm"
#: the first seconds are left out of the score, s
SETTLE_S = 5.0
#: class -> SimulationSettings fields
CLASSES = {
    "undisturbed": {},
    "tapping/vibration": {"impact_rate_per_s": 0.5, "vibration_rate_per_s": 0.05},
    "magnet": {"magnet_rate_per_s": 0.05, "attached_magnet_rate_per_s": 0.02},
}


def simulated_case(kind: str, seed: int, duration_s: float, room_gradient: float = 0.0) -> dict:
    """One single-sensor case in bench_broad's trial form (mag in uT, as BROAD's files);
    room_gradient: the room's field gradient, T/m."""
    from armtrack.simulation.simulator import SimulationSettings, simulate

    sim = simulate(SimulationSettings(motion="joint", duration_s=duration_s, rate_hz=RATE_HZ, mag_rate_hz=RATE_HZ,
                                      profile="modern", seed=seed, field_gradient=room_gradient, **CLASSES[kind]))
    rec, truth = sim.recordings[SEGMENT], sim.truth.sensors[SEGMENT]
    cal = sim.calibration_truth["segments"][SEGMENT]
    acc = (rec.accel - cal["accelerometer"]["bias"]) @ np.asarray(cal["accelerometer"]["matrix"]).T
    mag = (rec.mag - cal["magnetometer"]["hard_iron"]) @ np.asarray(cal["magnetometer"]["soft_iron"]).T
    t_s = rec.t_ns / 1e9
    return {"t_s": t_s, "t_ns": rec.t_ns, "Ts": 1.0 / RATE_HZ, "gyr": np.ascontiguousarray(rec.gyro),
            "acc": np.ascontiguousarray(acc), "mag": np.ascontiguousarray(mag / MICROTESLA),
            "q_gt": truth.orientation, "movement": t_s >= SETTLE_S}


#: --set start: s cut from the undisturbed cases' start (their motion starts at 1.5 s)
START_CUTS_S = (1.6, 3.0)


def started_in_motion(tr: dict, cut_s: float) -> dict:
    """The case from ``cut_s`` s on: the motion is under way at the first sample (the cases start
    with 1.5 s of rest), scored from 5 s after the new start."""
    t = tr["t_s"] - tr["t_s"][0]
    keep = t >= cut_s
    out = {k: (np.ascontiguousarray(v[keep]) if isinstance(v, np.ndarray) and len(v) == len(t) else v)
           for k, v in tr.items()}
    out["movement"] = out["t_s"] - out["t_s"][0] >= 5.0
    return out


def run(seeds: int, duration_s: float, case_set: str = "classes", room_gradient: float = 0.0) -> dict:
    """class -> estimator -> [score per seed]."""
    from armtrack.fusion import FusionSettings
    from translation_cases import FIELDS, translation_case

    est = estimators(FusionSettings.free_imu())
    kinds = {"classes": list(CLASSES), "translation": [f"translation, {f} field" for f in FIELDS],
             "start": [f"started {cut - 1.5:g} s into the motion" for cut in START_CUTS_S]}[case_set]
    out = {}
    for i, kind in enumerate(kinds):
        out[kind] = {name: [] for name in est}
        for seed in range(1, seeds + 1):
            if case_set == "classes":
                tr = simulated_case(kind, seed, duration_s, room_gradient)
            elif case_set == "start":
                tr = started_in_motion(simulated_case("undisturbed", seed, duration_s, room_gradient), START_CUTS_S[i])
            else:
                tr = translation_case(kind.split(", ")[1].split()[0], seed)
            for name, fn in est.items():
                out[kind][name].append(score(np.asarray(fn(tr), float), tr))
            print(f"  {kind} seed {seed}: " + "; ".join(f"{e} {fmt(out[kind][e][-1])}" for e in est), flush=True)
    return out


def medians(rows: list[dict]) -> dict:
    return {k: float(np.median([r[k] for r in rows])) for k in ("total", "heading", "inclination")}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=4, help="cases per class (seeds 1..N)")
    p.add_argument("--duration", type=float, default=60.0, help="seconds per case (classes; translation's are fixed)")
    p.add_argument("--set", dest="case_set", choices=("classes", "translation", "start"), default="classes",
                   help="BROAD's three classes on the simulated arm, hand-held translation (translation_cases.py), "
                        "or the undisturbed cases started in motion")
    p.add_argument("--room-gradient", type=float, default=0.0, metavar="UT_PER_M",
                   help="the arm cases in a room whose field changes by this much per metre (simulate --field-gradient)")
    p.add_argument("--json", type=Path, default=None, metavar="OUT", help="write the results as JSON")
    args = p.parse_args(argv)
    if not 0 <= args.room_gradient < np.inf:
        p.error(f"--room-gradient {args.room_gradient:g}: give uT/m, 0 or more")
    if args.room_gradient and args.case_set == "translation":
        p.error("--room-gradient is for the arm's cases; --set translation has its own gradient cases")
    from importlib.metadata import version

    print(f"command: {' '.join([os.path.basename(sys.executable)] + sys.argv)}")
    length = 2 * REST_S + MOVE_S if args.case_set == "translation" else args.duration
    room = f", room gradient {args.room_gradient:g} uT/m" if args.room_gradient else ""
    print(f"simulated {args.case_set}{room}, {args.seeds} seeds x {length:g} s, {'hand-held' if args.case_set == 'translation' else SEGMENT}, {RATE_HZ} Hz; vqf {version('vqf')}, "
          f"armtrack {version('armtrack')}, numpy {np.__version__}, Python {platform.python_version()}")
    res = run(args.seeds, args.duration, args.case_set, args.room_gradient * MICROTESLA)
    names = list(next(iter(res.values())))
    print("\n## Total / heading / inclination RMSE (deg), median over seeds\n")
    print("| class | " + " | ".join(names) + " | fwd / VQF | smo / offlineVQF | smo - fwd worst case |")
    print("| --- |" + " ---: |" * (len(names) + 3))
    for kind, rows in res.items():
        m = {e: medians(rows[e]) for e in names}
        worst = max(s["total"] - f["total"] for f, s in zip(rows["armtrack forward"], rows["armtrack smoother"]))
        print(f"| {kind} | " + " | ".join(fmt(m[e]) for e in names)
              + f" | {m['armtrack forward']['total'] / m['VQF']['total']:.2f} | "
              f"{m['armtrack smoother']['total'] / m['offlineVQF']['total']:.2f} | {worst:+.2f} deg |")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"seeds": args.seeds, "duration_s": args.duration, "results": res}, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
