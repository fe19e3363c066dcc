"""Kinematics accuracy through the whole pipeline, from the raw sensors, against the simulator's truth.

    cd /tmp && python3 /path/to/armtrack/bench/kinematics_accuracy.py [--seed 1] [--duration 60]

Paper profile; motion ``calibration+alignment+fast`` (the calibration routine, an N-pose with
elbow bends and forearm turns, then the paper's fast random motion). For sensors mounted along
the bone and for sensors 15 and 18 deg off it:

    simulate -> calibrate fit -> calibrate apply -> fuse (--compensation on | off)
             -> kinematics --align npose [-> fuse again with the aligned arm.json -> kinematics]

and, for the elbow constraint, the same with the forearm's magnetometer removed. Prints the wrist
and elbow position RMSE (cm) and the joint-angle RMSE (deg) of each case, and the ratio to the
issue's targets (wrist <= 1 cm, elbow flexion <= 1.5 deg).
"""

from __future__ import annotations

import argparse
import os
import tempfile

import numpy as np

JOINTS = ("elbow_flexion", "forearm_pronation", "shoulder_isb_elevation", "shoulder_flexion", "shoulder_abduction")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--duration", type=float, default=60.0)
    args = p.parse_args(argv)

    from armtrack.arm import ArmGeometry
    from armtrack.pipeline.calibrate.run import apply_file, fit_file
    from armtrack.pipeline.evaluate import evaluate_file
    from armtrack.pipeline.fuse import fuse_file
    from armtrack.pipeline.kinematics import kinematics_file
    from armtrack.formats.mcap.reader import read_mcap
    from armtrack.pipeline.recordings.simulate import write_simulation
    from armtrack.formats.mcap.writer import McapWriter
    from armtrack.quaternion import quaternion_from_rotation_vector
    from armtrack.simulation.simulator import SimulationSettings, simulate

    def mount(axis, deg):
        a = np.asarray(axis, float)
        return tuple(quaternion_from_rotation_vector(np.radians(deg) * a / np.linalg.norm(a)).tolist())

    misaligned = ArmGeometry(upper_mount=mount([1, 0.3, 1], 15), forearm_mount=mount([0.2, 1, 0.8], 18))
    rows = []
    with tempfile.TemporaryDirectory() as d:
        plain = os.path.join(d, "plain_arm.json")
        with open(plain, "w") as f:
            f.write(ArmGeometry().to_json())

        def path(name):
            return os.path.join(d, name)

        def score(name, kin_file):
            ev = evaluate_file(kin_file)
            pos = dict(ev.positions)
            joints = dict(ev.joints)
            rows.append((name, pos["/arm/wrist"].rmse_m * 100, pos["/arm/elbow"].rmse_m * 100,
                         [joints[j].rmse_deg for j in JOINTS]))

        for label, geometry in (("along the bone", ArmGeometry()), ("15/18 deg off", misaligned)):
            sim = simulate(SimulationSettings(motion="calibration+alignment+fast", duration_s=args.duration,
                                              seed=args.seed, geometry=geometry))
            raw = path("raw.mcap")
            write_simulation(sim, raw)
            fit_file(raw, path("cal.json"))
            apply_file(raw, path("calibrated.mcap"), path("cal.json"))
            for comp in ("on", "off"):
                fuse_file(path("calibrated.mcap"), path("f1.mcap"), compensation=comp, arm_file=plain)
                kinematics_file(path("f1.mcap"), path("k1.mcap"), arm_file=plain, align_pose="npose",
                                arm_out=path("arm1.json"))
                fuse_file(path("calibrated.mcap"), path("f2.mcap"), compensation=comp, arm_file=path("arm1.json"))
                kinematics_file(path("f2.mcap"), path("k2.mcap"), arm_file=path("arm1.json"), align_pose="npose")
                score(f"{label}, compensation {comp}, one pass", path("k1.mcap"))
                score(f"{label}, compensation {comp}, aligned and fused again", path("k2.mcap"))
            if geometry is misaligned:
                continue
            # the elbow constraint: the forearm without its magnetometer
            rec = read_mcap(path("calibrated.mcap"), (), raw=True)
            with open(path("nomag.mcap"), "wb") as f:
                w = McapWriter(f)
                w.copy_recording(rec, skip_topics={"/forearm/mag", "/forearm/mag/calibrated"})
                w.finish()
            fuse_file(path("nomag.mcap"), path("f6.mcap"), compensation="on", arm_file=path("arm1.json"))
            kinematics_file(path("f6.mcap"), path("k6.mcap"), arm_file=path("arm1.json"))
            score("forearm without magnetometer", path("k6.mcap"))
            kinematics_file(path("f6.mcap"), path("k6c.mcap"), arm_file=path("arm1.json"), elbow_constraint=True)
            score("forearm without magnetometer, elbow constraint", path("k6c.mcap"))

    print(f"simulated paper profile, calibration+alignment+fast ({args.duration:g} s of fast motion), seed {args.seed}; "
          "raw sensors through calibrate, fuse and kinematics\n")
    print("| case | wrist RMSE (cm) | elbow RMSE (cm) | " + " | ".join(f"{j} (deg)" for j in JOINTS) + " |")
    print("| --- | ---: | ---: |" + " ---: |" * len(JOINTS))
    for name, wrist, elbow, joints in rows:
        print(f"| {name} | {wrist:.2f} | {elbow:.2f} | " + " | ".join(f"{v:.2f}" for v in joints) + " |")
    print("\ntargets (compensated): wrist <= 1 cm, elbow flexion <= 1.5 deg; misaligned within 0.5 deg of aligned")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
