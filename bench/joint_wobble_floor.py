"""The flexion a perfect tracker would report when the strap wobbles: a floor for bench_joint.

    cd /tmp && python3 /path/to/armtrack/bench/joint_wobble_floor.py [--seeds 1 2 3 4] [--wobble 8]

A sensor strapped on soft tissue turns about its mean mount (``simulate --wobble``). A tracker
that knew each sensor's orientation exactly and the mean mounts exactly (the simulator's
``truth_arm.json``) still reports the sensors' relative turn, not the bones': its flexion errs
by the wobble's share in the flexion. This prints that error (offset-free RMSE after the first
5 s, deg) for bench_joint's strapped chains, from the true sensor orientations through the true
mean mounts. The wobble does not depend on the rate, so one rate is enough.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile

import numpy as np

SKIP_S = 5.0


def floor_deg(path: str) -> float:
    from armtrack.arm import ArmGeometry
    from armtrack.formats.mcap.reader import read_mcap
    from armtrack.kinematics.joint_angles import JOINT_NAMES
    from armtrack.kinematics.positions import arm_kinematics
    from armtrack.quaternion import quaternion_interpolate

    rec = read_mcap(path, ["/truth/upper_arm/orientation", "/truth/forearm/orientation", "/truth/arm/joint_angles"])
    geometry = ArmGeometry.from_json(rec.attachment("truth_arm.json").data.decode())
    up, fore = rec.topic("/truth/upper_arm/orientation"), rec.topic("/truth/forearm/orientation")
    kin = arm_kinematics(up.t / 1e9, up["quaternion"], quaternion_interpolate(up.t, fore.t, fore["quaternion"]), geometry)
    truth = rec.topic("/truth/arm/joint_angles")
    true = np.interp(up.t, truth.t, truth["position"][:, list(truth.strings["name"]).index("elbow_flexion")])
    err = np.degrees(kin.joints.angles[:, list(JOINT_NAMES).index("elbow_flexion")] - true)[(up.t - up.t[0]) / 1e9 > SKIP_S]
    return float(np.sqrt(np.mean((err - err.mean()) ** 2)))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4])
    p.add_argument("--wobble", type=float, default=8.0)
    p.add_argument("--duration", type=float, default=120.0)
    args = p.parse_args(argv)
    from armtrack.cli.main import cli
    print("| joint | seed | flexion floor, deg |\n| --- | ---: | ---: |")
    with tempfile.TemporaryDirectory() as work:
        for kind in ("hinge", "elbow"):
            for seed in args.seeds:
                path = os.path.join(work, "raw.mcap")
                cli(["simulate", "--motion", "joint", "--duration", str(args.duration), "--rate", "100", "--profile",
                     "modern", "--seed", str(seed), "--joint", kind, "--mounts", "random", "--geometry", "unknown",
                     "--wobble", str(args.wobble), "--six-axis", "-q", "-o", path], standalone_mode=False)
                print(f"| {kind} | {seed} | {floor_deg(path):.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
