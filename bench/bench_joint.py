"""The joint without a pose: armtrack beside qmt's pipeline on two-sensor chains, in one run.

    cd /tmp && python3 /path/to/armtrack/bench/bench_joint.py [--seeds 1 2] [--duration 120] [--json OUT]
                                                              [--recording FILE.mcap ...] [--quick] [--kinds elbow]

Cases: simulated chains (``armtrack simulate --motion joint --mounts random --geometry unknown``,
modern profile, raw: no calibration), every combination of

- the joint: ``hinge`` or ``elbow`` (flexion and pronation);
- the mounts: rigid, or strapped on soft tissue (``--wobble 8``: each sensor wobbles up to 8 deg
  about its mean mount);
- the sensors: 6-axis (``--six-axis``), or 9-axis with the field disturbed near one sensor now
  and then (``--local-disturbances 0.02``, uncalibrated magnetometers; armtrack runs a 9-axis
  file twice, with its magnetometers and without (``fuse --magnetometer ignore``): a field must
  never make the joint worse; and twice more calibrated with the simulator's true calibration,
  where the fusion trusts the fields, with them and without);
- the rate: 40, 100 or 200 Hz,

and any real recording given with ``--recording`` (an MCAP file with ``/upper_arm/imu``,
``/forearm/imu`` and ``/truth/<segment>/orientation``, e.g. from ``armtrack import``).

armtrack, as a user runs it: ``fuse --compensation off``, then ``kinematics --align motion
--elbow-constraint`` (the library calls of those commands). qmt 0.2.4 (MIT; Laidig et al.), as
its examples do and as the issue measured it: VQF for each sensor (``qmt.oriEstVQF``, 6D, or 9D
where there is a field), the hinge's axes by Olsson's method (``qmt.jointAxisEstHingeOlsson``),
one sensor's frame turned so that both axes read alike, then ``qmt.headingCorrection`` (1D).
qmt has no pose-free axis estimation for a two-axis joint, so a user without a pose runs that
on an elbow too. Beside it, an oracle: qmt given the true axes (1D for a hinge, 2D for an
elbow), which no pose-free user has. Olsson's axes come with an arbitrary pair of signs: both
pairings are tried and the better one against the truth is kept (in qmt's favour).

Scores, after the first 5 s (as the issue scored): the relative orientation of the forearm
sensor in the upper-arm sensor, RMSE of the angle of q_rel_est^-1 (x) q_rel_true (deg); the
flexion's RMSE after removing its constant offset (deg; neither method knows the joint's zero
without a pose: armtrack finds one from the joint centre, whose offset is given too). Medians
over the seeds; the first half of the seeds is where settings were chosen, the second half
confirms (``--seeds`` picks them). Times: wall seconds of each side's calls.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import statistics
import sys
import tempfile
import time
import warnings

import numpy as np

KINDS = ("hinge", "elbow")
MOUNTS = {"rigid": 0.0, "strapped": 8.0}
SENSORS = ("6D", "9D")
RATES = (40.0, 100.0, 200.0)
SKIP_S = 5.0
LOCAL_DISTURBANCES = 0.02


def _truth_relative(rec, t_ns):
    from armtrack.metrics import relative_orientation
    from armtrack.quaternion import quaternion_interpolate
    q = [quaternion_interpolate(t_ns, rec.topic(f"/truth/{s}/orientation").t, rec.topic(f"/truth/{s}/orientation")["quaternion"])
         for s in ("upper_arm", "forearm")]
    return relative_orientation(*q)


def _truth_flexion(rec, t_ns):
    ja = rec.topic("/truth/arm/joint_angles")
    return np.interp(t_ns, ja.t, ja["position"][:, list(ja.strings["name"]).index("elbow_flexion")])


def _scores(t_ns, q_rel, rec, flexion, signs=(1.0,)):
    from armtrack.metrics import joint_angle_errors, relative_orientation_errors
    keep = (t_ns - t_ns[0]) / 1e9 >= SKIP_S
    rel = relative_orientation_errors(q_rel, _truth_relative(rec, t_ns), keep)
    truth = _truth_flexion(rec, t_ns)
    flex = min((joint_angle_errors(s * flexion, truth, keep) for s in signs), key=lambda e: e.offset_free_rmse_deg)
    return {"relative_deg": rel.rmse_deg, "flexion_deg": flex.offset_free_rmse_deg, "flexion_offset_deg": flex.offset_deg}


def _twist(q, axis):
    """The angle (n,) rad of the twist of q about a unit axis (swing-twist)."""
    return 2.0 * np.arctan2(q[:, 1:] @ axis, q[:, 0])


def _elbow_flexion(q_rel, j1, j2):
    """Flexion of q_rel = Rot(j1, f) C Rot(j2, p): the pronation axis seen in S1 turns about j1 by f."""
    from armtrack.quaternion import quaternion_rotate
    k = quaternion_rotate(q_rel, np.tile(j2, (len(q_rel), 1)))
    a = np.cross(j1, [1.0, 0, 0]) if abs(j1[0]) < 0.9 else np.cross(j1, [0, 1.0, 0])
    a /= np.linalg.norm(a)
    return np.arctan2(k @ np.cross(j1, a), k @ a)


def run_armtrack(raw_path, work, magnetometer="auto", cal_file=None):
    from armtrack.formats.mcap.reader import read_mcap
    from armtrack.pipeline.fuse import fuse_file
    from armtrack.pipeline.kinematics import kinematics_file
    from armtrack.quaternion import quaternion_conjugate, quaternion_interpolate, quaternion_multiply
    fused, kin = os.path.join(work, "fused.mcap"), os.path.join(work, "kin.mcap")
    t0 = time.perf_counter()
    fuse_file(raw_path, fused, compensation="off", magnetometer=magnetometer, cal_file=cal_file)
    report = kinematics_file(fused, kin, align_pose="motion", elbow_constraint=True)
    seconds = time.perf_counter() - t0
    rec = read_mcap(kin, ["/upper_arm/orientation", "/forearm/orientation/constrained", "/arm/joint_angles",
                          "/truth/upper_arm/orientation", "/truth/forearm/orientation", "/truth/arm/joint_angles"])
    up = rec.topic("/upper_arm/orientation")
    fore = rec.topic("/forearm/orientation/constrained")
    q_rel = quaternion_multiply(quaternion_conjugate(up["quaternion"]),
                                quaternion_interpolate(up.t, fore.t, fore["quaternion"]))
    ja = rec.topic("/arm/joint_angles")
    flexion = np.interp(up.t, ja.t, ja["position"][:, list(ja.strings["name"]).index("elbow_flexion")])
    out = _scores(up.t, q_rel, rec, flexion)
    out["seconds"] = seconds
    out["joint"] = report.geometry.joint
    return out


def run_qmt(raw_path, true_axes=None):
    """qmt's pipeline as a user runs it without a pose (Olsson's hinge axes from the motion, 1D
    heading correction: for a hinge and for an elbow alike), or, with ``true_axes`` = (kind, j1,
    j2), given the true axes (an oracle; an elbow's 2D heading correction)."""
    import qmt
    from armtrack.formats.mcap.reader import read_mcap
    from armtrack.quaternion import quaternion_conjugate, quaternion_multiply, quaternion_rotate
    names = ["/upper_arm/imu", "/forearm/imu", "/upper_arm/mag", "/forearm/mag", "/truth/upper_arm/orientation",
             "/truth/forearm/orientation", "/truth/arm/joint_angles"]
    rec = read_mcap(raw_path, names, require=False)
    i1, i2 = rec.topic("/upper_arm/imu"), rec.topic("/forearm/imu")
    n = min(len(i1.t), len(i2.t))
    t_ns = i1.t[:n]
    g1, a1 = i1["angular_velocity"][:n], i1["linear_acceleration"][:n]
    g2, a2 = i2["angular_velocity"][:n], i2["linear_acceleration"][:n]
    ts = float(np.median(np.diff(t_ns))) / 1e9
    t0 = time.perf_counter()
    mags = []
    for seg in ("upper_arm", "forearm"):
        name = f"/{seg}/mag"
        if name in rec.topics and len(rec.topic(name).t) > 1:
            m = rec.topic(name)
            mags.append(np.stack([np.interp(t_ns, m.t, m["magnetic_field"][:, i]) for i in range(3)], 1) * 1e6)
    if len(mags) == 2:
        q1 = qmt.oriEstVQF(g1, a1, mags[0], params={"Ts": ts})
        q2 = qmt.oriEstVQF(g2, a2, mags[1], params={"Ts": ts})
    else:
        q1 = qmt.oriEstVQF(g1, a1, params={"Ts": ts})
        q2 = qmt.oriEstVQF(g2, a2, params={"Ts": ts})
    rate = 1.0 / ts
    data_rate = next(d for d in (5.0, 4.0, 8.0, 10.0, 2.0, 1.0) if abs(rate / d - round(rate / d)) < 1e-6)
    t_s = (t_ns - t_ns[0]) / 1e9
    best = None
    if true_axes is not None and true_axes[0] == "elbow":
        _, j1, j2 = true_axes
        q2c = qmt.headingCorrection(g1, g2, q1, q2, t_s, np.stack([j1, j2]), None, estSettings={"dataRate": data_rate})[0]
        q_rel = quaternion_multiply(quaternion_conjugate(q1), q2c)
        best = _scores(t_ns, q_rel, rec, _elbow_flexion(q_rel, j1, j2), signs=(1.0, -1.0))
    else:
        if true_axes is None:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                j1, j2 = qmt.jointAxisEstHingeOlsson(a1, a2, g1, g2)
            j1, j2 = np.ravel(j1) / np.linalg.norm(j1), np.ravel(j2) / np.linalg.norm(j2)
        else:
            _, j1, j2 = true_axes
        for sign in (1.0, -1.0):
            jj2 = sign * j2
            # the frame S2' in which the forearm's axis reads as j1: q_S2<-S2' turns j1 onto jj2
            v, c = np.cross(j1, jj2), float(j1 @ jj2)
            turn = np.r_[1.0 + c, v] / np.linalg.norm(np.r_[1.0 + c, v])
            q2p = quaternion_multiply(q2, turn)
            g2p = quaternion_rotate(quaternion_conjugate(turn), g2)
            q2c = qmt.headingCorrection(g1, g2p, q1, q2p, t_s, j1, None, estSettings={"dataRate": data_rate})[0]
            q_rel_p = quaternion_multiply(quaternion_conjugate(q1), q2c)
            q_rel = quaternion_multiply(q_rel_p, quaternion_conjugate(turn))
            s = _scores(t_ns, q_rel, rec, _twist(q_rel_p, j1), signs=(1.0, -1.0))
            if best is None or s["relative_deg"] < best["relative_deg"]:
                best = s
    best["seconds"] = time.perf_counter() - t0
    return best


def _true_axes(rec, kind):
    from armtrack.arm import ArmGeometry
    from armtrack.quaternion import matrix_from_quaternion
    g = ArmGeometry.from_json(rec.attachment("truth_arm.json").data.decode())
    m1 = matrix_from_quaternion(np.asarray(g.upper_mount))
    m2 = matrix_from_quaternion(np.asarray(g.forearm_mount))
    return kind, m1[0], (m2[0] if kind == "hinge" else m2[1])


def simulate_case(path, kind, wobble, sensors, rate, seed, duration):
    from armtrack.cli.main import cli
    args = ["simulate", "--motion", "joint", "--duration", str(duration), "--rate", str(rate), "--profile", "modern",
            "--seed", str(seed), "--joint", kind, "--mounts", "random", "--geometry", "unknown", "-q", "-o", path]
    if wobble:
        args += ["--wobble", str(wobble)]
    if sensors == "6D":
        args += ["--six-axis"]
    else:
        args += ["--local-disturbances", str(LOCAL_DISTURBANCES)]
    try:
        cli(args, standalone_mode=False)
    except SystemExit as e:
        if e.code:
            raise


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4])
    p.add_argument("--duration", type=float, default=120.0)
    p.add_argument("--recording", nargs="*", default=[], help="real recordings with truth (MCAP)")
    p.add_argument("--quick", action="store_true", help="100 Hz only")
    p.add_argument("--kinds", nargs="+", choices=KINDS, default=list(KINDS), help="hinge, elbow or both")
    p.add_argument("--sensors", nargs="+", choices=SENSORS, default=list(SENSORS), help="6D, 9D or both")
    p.add_argument("--json", help="write every figure here")
    args = p.parse_args(argv)
    from armtrack.formats.mcap.reader import read_mcap
    rates = (100.0,) if args.quick else RATES
    from armtrack.errors import ArmtrackError
    rows, failed = [], []
    with tempfile.TemporaryDirectory() as work:
        for kind, (mount, wobble), sensors, rate, seed in itertools.product(args.kinds, MOUNTS.items(), args.sensors, rates, args.seeds):
            raw = os.path.join(work, "raw.mcap")
            simulate_case(raw, kind, wobble, sensors, rate, seed, args.duration)
            truth = _true_axes(read_mcap(raw, []), kind)
            try:
                row = {"kind": kind, "mounts": mount, "sensors": sensors, "rate": rate, "seed": seed,
                       "armtrack": run_armtrack(raw, work), "qmt": run_qmt(raw), "qmt_true_axes": run_qmt(raw, truth)}
                if sensors == "9D":  # the same file without its magnetometers: a field must never hurt
                    row["armtrack_no_mag"] = run_armtrack(raw, work, magnetometer="ignore")
                    # and calibrated (the simulator's true calibration): the fields are trusted
                    cal = os.path.join(work, "cal.json")
                    with open(cal, "wb") as f:
                        f.write(read_mcap(raw, []).attachment("truth_calibration.json").data)
                    row["armtrack_cal"] = run_armtrack(raw, work, cal_file=cal)
                    row["armtrack_cal_no_mag"] = run_armtrack(raw, work, magnetometer="ignore", cal_file=cal)
            except ArmtrackError as e:  # a case armtrack refuses is a result too: counted, not skipped
                failed.append((kind, mount, sensors, rate, seed, str(e)))
                print(f"{kind:5} {mount:8} {sensors} {rate:5.0f} Hz seed {seed}: armtrack refused: {e}", flush=True)
                continue
            rows.append(row)
            a, q = row["armtrack"], row["qmt"]
            o = row["qmt_true_axes"]
            print(f"{kind:5} {mount:8} {sensors} {rate:5.0f} Hz seed {seed}: relative {a['relative_deg']:6.2f} / qmt "
                  f"{q['relative_deg']:6.2f} / qmt with the true axes {o['relative_deg']:6.2f} deg; flexion "
                  f"{a['flexion_deg']:5.2f} / {q['flexion_deg']:5.2f} / {o['flexion_deg']:5.2f} deg (armtrack's "
                  f"offset {a['flexion_offset_deg']:+.1f}); joint found {a['joint']}; {a['seconds']:.1f} / "
                  f"{q['seconds']:.1f} s", flush=True)
        for path in args.recording:  # real recordings with a truth: qmt as a user runs it, no oracle
            row = {"kind": "real", "mounts": os.path.basename(path), "sensors": "real", "rate": 0, "seed": 0,
                   "armtrack": run_armtrack(path, work), "qmt": run_qmt(path)}
            row["qmt_true_axes"] = row["qmt"]
            rows.append(row)
    half = set(args.seeds[: len(args.seeds) // 2])
    print("\n| joint | mounts | sensors | Hz | relative deg, armtrack / qmt / qmt true axes | flexion deg, armtrack / "
          "qmt / qmt true axes | armtrack / qmt, held-out seeds: relative, flexion |  (medians)")
    print("| --- | --- | --- | ---: | ---: | ---: | ---: |")
    groups = {}
    for r in rows:
        groups.setdefault((r["kind"], r["mounts"], r["sensors"], r["rate"]), []).append(r)
    for (kind, mount, sensors, rate), rs in groups.items():
        med = {side: {k: statistics.median(r[side][k] for r in rs) for k in ("relative_deg", "flexion_deg")}
               for side in ("armtrack", "qmt", "qmt_true_axes")}
        out = [r for r in rs if r["seed"] not in half] or rs
        held = {side: {k: statistics.median(r[side][k] for r in out) for k in ("relative_deg", "flexion_deg")}
                for side in ("armtrack", "qmt")}
        print(f"| {kind} | {mount} | {sensors} | {rate:.0f} | {med['armtrack']['relative_deg']:.2f} / "
              f"{med['qmt']['relative_deg']:.2f} / {med['qmt_true_axes']['relative_deg']:.2f} | "
              f"{med['armtrack']['flexion_deg']:.2f} / {med['qmt']['flexion_deg']:.2f} / "
              f"{med['qmt_true_axes']['flexion_deg']:.2f} | "
              f"{held['armtrack']['relative_deg']:.2f} / {held['qmt']['relative_deg']:.2f}, "
              f"{held['armtrack']['flexion_deg']:.2f} / {held['qmt']['flexion_deg']:.2f} |")
    worse = [r for r in rows if r["armtrack"]["relative_deg"] > r["qmt"]["relative_deg"]
             or r["armtrack"]["flexion_deg"] > r["qmt"]["flexion_deg"]]
    print(f"\ncases armtrack refused: {len(failed)} of {len(rows) + len(failed)}")
    for f in failed:
        print("  " + " ".join(map(str, f[:5])) + ": " + f[5])
    print(f"cases where armtrack is behind qmt as a user runs it (relative or flexion): {len(worse)} of {len(rows)}")
    for r in worse:
        print(f"  {r['kind']} {r['mounts']} {r['sensors']} {r['rate']:.0f} Hz seed {r['seed']}: "
              f"{r['armtrack']['relative_deg']:.2f} / {r['qmt']['relative_deg']:.2f}, "
              f"{r['armtrack']['flexion_deg']:.2f} / {r['qmt']['flexion_deg']:.2f}")
    oracle = [r for r in rows if r["armtrack"]["relative_deg"] > r["qmt_true_axes"]["relative_deg"]]
    print(f"cases where qmt given the true axes is ahead in relative orientation: {len(oracle)} of {len(rows)}")
    nine = [r for r in rows if "armtrack_no_mag" in r]
    if nine:
        hurt = [r for r in nine if r["armtrack"]["relative_deg"] > r["armtrack_no_mag"]["relative_deg"] + 0.1]
        print(f"9-axis cases where the magnetometers made the joint worse by more than 0.1 deg: {len(hurt)} of {len(nine)}")
        for r in hurt:
            print(f"  {r['kind']} {r['mounts']} {r['rate']:.0f} Hz seed {r['seed']}: {r['armtrack']['relative_deg']:.2f} "
                  f"with, {r['armtrack_no_mag']['relative_deg']:.2f} without")
        print("\n| 9-axis, calibrated (fields trusted) | relative deg, with the field / without | flexion deg, with / "
              "without | (medians)\n| --- | ---: | ---: |")
        cal_groups = {}
        for r in nine:
            cal_groups.setdefault((r["kind"], r["mounts"], r["rate"]), []).append(r)
        for (kind, mount, rate), rs in cal_groups.items():
            m = {side: {k: statistics.median(r[side][k] for r in rs) for k in ("relative_deg", "flexion_deg")}
                 for side in ("armtrack_cal", "armtrack_cal_no_mag")}
            print(f"| {kind} {mount} {rate:.0f} Hz | {m['armtrack_cal']['relative_deg']:.2f} / "
                  f"{m['armtrack_cal_no_mag']['relative_deg']:.2f} | {m['armtrack_cal']['flexion_deg']:.2f} / "
                  f"{m['armtrack_cal_no_mag']['flexion_deg']:.2f} |")
        hurt = [r for r in nine if r["armtrack_cal"]["relative_deg"] > r["armtrack_cal_no_mag"]["relative_deg"] + 0.1]
        print(f"calibrated 9-axis cases where the trusted fields made the joint worse by more than 0.1 deg: "
              f"{len(hurt)} of {len(nine)}")
        for r in hurt:
            print(f"  {r['kind']} {r['mounts']} {r['rate']:.0f} Hz seed {r['seed']}: "
                  f"{r['armtrack_cal']['relative_deg']:.2f} with, {r['armtrack_cal_no_mag']['relative_deg']:.2f} without")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1, default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())
