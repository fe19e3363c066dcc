"""``armtrack simulate``: a physically exact two-IMU arm recording with ground truth."""

import json
import math

import click

from armtrack.arm import JOINT_KINDS, ArmGeometry
from armtrack.cli.options import FINITE
from armtrack.cli.progress import Progress
from armtrack.device.profiles import PROFILES
from armtrack.pipeline.recordings.simulate import TAP_MARGIN_S, add_taps, write_simulation, write_split_simulation
from armtrack.simulation.motion import MOTIONS
from armtrack.errors import ArmtrackError
from armtrack.units import MICROTESLA
from armtrack.simulation.simulator import MOUNT_CHOICES, SEGMENTS, SimulationSettings, mount_from_xyz_angles, simulate


def _load_arm(path: str) -> ArmGeometry:
    try:
        with open(path) as f:
            return ArmGeometry.from_json(f.read())
    except (OSError, json.JSONDecodeError, TypeError) as e:
        raise ArmtrackError(f"cannot read arm geometry {path}: {e}") from None


@click.command("simulate")
@click.option("--motion", default="session", show_default=True,
              help=f"One of {', '.join(MOTIONS)}, or several joined with + (calibration+fast).")
@click.option("--duration", type=FINITE, default=60.0, show_default=True, help="Seconds per motion part.")
@click.option("--rate", type=FINITE, help="IMU rate, Hz (default: the profile's).")
@click.option("--mag-rate", type=FINITE, help="Magnetometer rate, Hz (default: the profile's).")
@click.option("--profile", type=click.Choice(sorted(PROFILES)), default="paper", show_default=True,
              help="Device profile: paper (ADXL330, LPR530AL/LY530ALH, HMC5843) or modern.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Seeds motion, errors and noise.")
@click.option("--ideal", is_flag=True, help="Ideal sensors: no bias, scale, noise or drift.")
@click.option("--dropouts", type=FINITE, default=0.0, help="Lost-sample bursts per second.")
@click.option("--jitter", type=FINITE, default=0.0, help="Header stamp jitter, s (standard deviation).")
@click.option("--disturbances", type=FINITE, default=0.0,
              help="Magnetic disturbances per second (20 uT bumps of about 3 s).")
@click.option("--local-disturbances", type=FINITE, default=0.0,
              help="Magnetic disturbances per second seen by one sensor only (a magnet or steel near one module).")
@click.option("--magnets", type=FINITE, default=0.0,
              help="Magnets fixed in the room, per second of recording, each 3-10 cm from where a sensor passes: "
                   "a dipole whose strongest field at a sensor is 50-500 uT.")
@click.option("--attached-magnets", type=FINITE, default=0.0,
              help="Stretches per second with a magnet stuck to one module (20-100 uT fixed in its frame, about 12 s).")
@click.option("--field-gradient", type=FINITE, default=0.0,
              help="A room whose field changes with position, uT/m (its largest change per metre; indoors a "
                   "few to 10): a random gradient, the Earth's field where the sensors start.")
@click.option("--impacts", type=FINITE, default=0.0,
              help="Taps per second, each on one module: a 20-150 m/s^2 spike of 2-10 ms with its ringing "
                   "(60-150 Hz, 30-200 deg/s).")
@click.option("--vibration", type=FINITE, default=0.0,
              help="Stretches of vibration per second, each of one module (about 6 s at 10-45 Hz: 1-5 m/s^2, 0.5-5 deg/s).")
@click.option("--joint", type=click.Choice(JOINT_KINDS),
              help="elbow: flexion and pronation; hinge: flexion only, pronation held at 0 [default: arm.json's, "
                   "else elbow].")
@click.option("--mounts", type=click.Choice(MOUNT_CHOICES),
              help="The sensors' mounts: aligned with their segments, or each a uniformly random rotation drawn "
                   "from the seed [default: arm.json's, else aligned].")
@click.option("--mount", "mount_values", multiple=True, metavar="SEG=RX,RY,RZ",
              help="One sensor's mount, deg, intrinsic x-y-z angles: R_seg<-S = Rx Ry Rz (over --mounts and arm.json).")
@click.option("--wobble", type=FINITE, default=0.0, show_default=True,
              help="Soft tissue: each mount wobbles about its mean by up to this angle, deg (0.3-3 Hz).")
@click.option("--six-axis", is_flag=True, help="Six-axis modules: no magnetometer topics.")
@click.option("--geometry", type=click.Choice(["known", "unknown"]), default="known", show_default=True,
              help="unknown: the true geometry is attached as truth_arm.json, not arm.json (nobody measured it).")
@click.option("--heading", type=FINITE, default=0.0, show_default=True, help="Subject heading, deg (0: north).")
@click.option("--arm", "arm_file", type=click.Path(dir_okay=False, exists=True),
              help="arm.json with the geometry (lengths, sensor positions, mounting rotations).")
@click.option("--upper-arm-length", type=FINITE, default=ArmGeometry.upper_arm_length, show_default=True, help="m")
@click.option("--forearm-length", type=FINITE, default=ArmGeometry.forearm_length, show_default=True, help="m")
@click.option("--split-clocks", is_flag=True,
              help="One file per sensor module, each on its own clock (-o is then a folder: upper_arm.mcap, "
                   "forearm.mcap), as two wireless IMUs log; armtrack merge puts them together.")
@click.option("--clock", "clocks", multiple=True, metavar="SEG=OFFSET_S,DRIFT_PPM",
              help="A module's clock with --split-clocks: t_file = OFFSET + t (1 + DRIFT) [default: "
                   "forearm=2.5,50; others 0,0].")
@click.option("--sync-taps", is_flag=True,
              help=f"Knock the two modules together {TAP_MARGIN_S} s after the start and before the end "
                   f"(for merge --sync tap).")
@click.option("-o", "--output", required=True, type=click.Path(allow_dash=True),
              help="Output MCAP file (- for stdout); a folder with --split-clocks.")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
def command(motion, duration, rate, mag_rate, profile, seed, ideal, dropouts, jitter, disturbances,
            local_disturbances, magnets, attached_magnets, field_gradient, impacts, vibration, joint, mounts, mount_values, wobble, six_axis, geometry, heading, arm_file,
            upper_arm_length, forearm_length, split_clocks, clocks, sync_taps, output, quiet) -> None:
    """Simulate both arm IMUs, exactly, with the device's errors and full ground truth.

    \b
    Example:
      armtrack simulate --motion fast --duration 60 --rate 200 --profile paper --seed 1 -o out.mcap
    """
    if arm_file:
        arm = _load_arm(arm_file)
    else:
        arm = ArmGeometry.with_lengths(upper_arm_length, forearm_length, heading=math.radians(heading))
    if wobble < 0:
        raise ArmtrackError(f"--wobble {wobble:g}: give the wobble's peak angle in deg, 0 or more")
    if field_gradient < 0:
        raise ArmtrackError(f"--field-gradient {field_gradient:g}: give the field's change per metre in uT/m, "
                            f"0 or more")
    settings = SimulationSettings(motion=motion, duration_s=duration, rate_hz=rate, mag_rate_hz=mag_rate,
                                  profile=profile, seed=seed, sensor_errors=not ideal,
                                  dropout_rate_per_s=dropouts, jitter_s=jitter,
                                  disturbance_rate_per_s=disturbances, local_disturbance_rate_per_s=local_disturbances,
                                  magnet_rate_per_s=magnets, attached_magnet_rate_per_s=attached_magnets,
                                  field_gradient=field_gradient * MICROTESLA,
                                  impact_rate_per_s=impacts, vibration_rate_per_s=vibration,
                                  joint=joint, mounts=mounts, mount=_mounts(mount_values), wobble_rad=math.radians(wobble),
                                  six_axis=six_axis, geometry_known=geometry == "known", geometry=arm)
    progress = Progress("simulate", quiet)
    progress("simulating")
    sim = simulate(settings)
    extra = {}
    if sync_taps:
        taps = [TAP_MARGIN_S, sim.duration_s - TAP_MARGIN_S]
        add_taps(sim, taps, PROFILES[profile].accel.range)
        extra["sync_taps_s"] = taps
    progress("writing")
    if split_clocks:
        chosen = _clocks(clocks, list(sim.recordings))
        paths = write_split_simulation(sim, output, chosen, {**extra, "split_clocks": chosen})
        if not quiet:
            for seg, path in paths.items():
                offset, drift = chosen.get(seg, (0.0, 0.0))
                click.echo(f"{path}: {seg}, clock offset {offset:+g} s, drift {drift:+g} ppm", err=True)
        return
    if clocks:
        raise ArmtrackError("--clock sets the modules' clocks of --split-clocks; add --split-clocks")
    counts = write_simulation(sim, output, extra)
    if not quiet:
        imu = counts["/upper_arm/imu"]
        click.echo(f"simulated {sim.duration_s:.2f} s of {motion} ({profile} profile, seed {seed}): "
                   f"{imu} IMU samples per segment, {len(counts)} topics", err=True)


def _mounts(values) -> dict[str, tuple[float, float, float, float]]:
    out = {}
    for v in values:
        seg, _, rest = v.partition("=")
        try:
            angles = [math.radians(float(x)) for x in rest.split(",")]
        except ValueError:
            angles = []
        if len(angles) != 3 or not all(math.isfinite(a) for a in angles):
            raise ArmtrackError(f"--mount {v}: give SEGMENT=RX,RY,RZ in deg, e.g. forearm=0,90,0")
        if seg not in SEGMENTS:
            raise ArmtrackError(f"--mount {v}: no segment {seg!r} (the segments are {', '.join(SEGMENTS)})")
        out[seg] = mount_from_xyz_angles(angles)
    return out


#: the clocks of --split-clocks without --clock
DEFAULT_CLOCKS = {"forearm": (2.5, 50.0)}


def _clocks(values, segments: list[str]) -> dict[str, tuple[float, float]]:
    if not values:
        return dict(DEFAULT_CLOCKS)
    out = {}
    for v in values:
        seg, _, rest = v.partition("=")
        try:
            offset, drift = (float(x) for x in rest.split(","))
        except ValueError:
            raise ArmtrackError(f"--clock {v}: give SEGMENT=OFFSET_S,DRIFT_PPM, e.g. forearm=2.5,50") from None
        if seg not in segments:
            raise ArmtrackError(f"--clock {v}: no segment {seg!r} (the modules are {', '.join(segments)})")
        out[seg] = (offset, drift)
    return out
