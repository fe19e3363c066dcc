"""The filter's tuning: what a user may set, in SI units, kept apart from the filter state.

The coefficients derived from these settings are computed in :mod:`.filter`, and the state lives
only inside the kernel (:mod:`.kernel`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from armtrack.errors import ArmtrackError
from armtrack.units import DEG, STANDARD_GRAVITY


#: how a gyro sample was made (FusionSettings.gyro_sampling)
SAMPLING = ("average", "instant")
#: where the specific force's low-pass is kept (FusionSettings.acc_lowpass_frame)
LOWPASS_FRAMES = ("world", "strapdown")
#: m/s^3, a change of the specific force that no body motion makes and an impact does
#: (FusionSettings.impact_jerk of free_imu): 2000 g/s, almost three times BROAD's fastest motions
IMPACT_JERK = 2000.0 * STANDARD_GRAVITY
#: T: the norms a field can have that is the Earth's (FusionSettings.earth_field of fuse, whose
#: fields are in T): the geomagnetic field is 22-67 uT at the surface, and a building's steel
#: moves it by up to about a third; a magnet near the sensor gives more, a steel cabinet's
#: shielding less
EARTH_FIELD_T = (15e-6, 100e-6)
#: rad per m/s^2: the tilt of a low-pass per m/s^2 of motion acceleration it has not averaged
#: out (FusionSettings.start_tilt_sigma_per_eps of free_imu): 1/g, the small angle of e normal to g
LOWPASS_TILT_PER_EPS = 1.0 / STANDARD_GRAVITY
#: s: how long the low-pass's error from the motion's unaveraged acceleration stays correlated, a
#: movement's time (0.1-0.2 s measured on the simulated arm's joint, fast and session motions):
#: free_arm's tilt_tau_s and free_imu's start_tilt_tau_s
MOTION_CORRELATION_S = 0.2


@dataclass(frozen=True)
class FusionSettings:
    """Tuning of the filter. Units are SI; every figure is per axis.

    gyro_noise_density: rad/s/sqrt(Hz), white rate noise (Q of the attitude error).
    bias_random_walk: rad/s/sqrt(s), drift of the gyro bias (Q of the bias error).
    gyro_scale_sigma: fraction, 1-sigma scale-factor error of the gyro: each step adds
        (sigma |w| dt)^2 to the attitude variance, so fast rotation trusts the gyro less ...
    gyro_scale_tau_s: s, ... or, > 0, the time over which that error's angle is correlated (a
        scale or cross-axis error is systematic: over a turn it adds up, it does not average
        out): each step then adds its white equivalent sigma^2 |w|^2 2 tau dt.
    bias_tau_s: s, correlation time of the bias (eq. 6-b); inf: a pure random walk.
    tilt_sigma: rad, accelerometer tilt observation noise at rest ...
    tilt_tau_s: s, ... or, > 0, the time over which the tilt observation's error is correlated
        (a low-pass's error is the motion's acceleration that has not averaged out yet, and lasts
        about a movement): each sample's noise is then its white equivalent tilt_sigma^2 2 tau / dt,
        so that the filter draws the same information per second from the tilt at any rate.
    tilt_sigma_per_eps: rad per m/s^2 of |epsilon|: the observation noise grows with the motion
        acceleration left in the measurement (0: the paper's fixed R).
    start_tilt_sigma_per_eps: rad per m/s^2 of |epsilon|, more of it while the gyro's bias is
        still unknown, times the share of the bias's initial variance left, trace(P_bias) / (3
        init_bias_sigma^2) (at most 1; 0: none). The part of the motion's acceleration a low-pass
        has not averaged out tilts it by about its size over g, rad; |epsilon| shows its part along
        gravity, and the part normal to it is of the same size. Left out of the noise, it is taken
        for attitude and, through their correlation, for bias: a motion that starts before the
        bias is learned turned the low-pass's tilt residuals of the first movements into bias
        (1-3 deg/s, for 10-30 s). Once the bias is known, the tilt errs only while the motion
        lasts, and the fixed noise does (a rest learns the bias within its window: BROAD's
        trials, which start at rest, are not changed). The initial attitude, when taken from
        samples in motion, is tilted by their acceleration as much: its variance gains
        start_tilt_sigma_per_eps^2 times the mean |epsilon|^2 of its window.
    start_tilt_tau_s: s, the time over which that error is correlated: > 0, the term is taken as
        its white equivalent, 2 tau / dt per sample (as tilt_tau_s does for the fixed noise); 0,
        per sample (a sample-to-sample independence the low-pass's error does not have: trusted
        285 times a second, it was taken for bias all the same).
    acc_lowpass_tau_s: s; > 0 observes the direction of the specific force low-passed in the
        world frame instead of each sample's (robust to translational acceleration); 0: the
        paper's per-sample observation.
    motion_lever_m: m, how far the sensor sits from the joint that turns it, typically (0: not
        used): its speed is then about |w| r, and the low-pass's error (the part of the velocity
        that has not averaged out, over tau) about |w| r / (tau g) rad, which adds to the tilt
        noise (as tilt_sigma does: with tilt_tau_s, its white equivalent).
    acc_lowpass_frame: where that low-pass is kept, one of LOWPASS_FRAMES. ``world``: each
        sample rotated into the world with the attitude of its time, the low-pass left as it
        is when the filter corrects the attitude (the correction reaches it only through the
        samples after it, which holds the tilt back for about the low-pass's time);
        ``strapdown``: in the frame the gyro integrates, as VQF keeps it (a correction turns
        the low-pass with the attitude).
    acc_lowpass_turns_at_start: in the ``world`` frame, the low-pass turns with each correction
        by the share of the bias's initial variance left (as for start_tilt_sigma_per_eps; the
        ``strapdown`` frame turns it fully). Until the bias is learned the corrections are mostly
        the start's errors (an attitude taken in motion, the bias's drift), with which the samples
        already in the low-pass were rotated into the world; held back by them, a filter started
        in motion diverged (simulated forearms started 0.1 s into the motion: inclination RMSE
        4-33 deg, 1.4-6.6 with it). Once the bias is known, the world frame, which smooths the
        tilt more (BROAD).
    impact_jerk: m/s^3; a specific force that changes faster than this from one sample to the
        next is an impact (a tap, a knock), not a motion of the body: that sample and those of the
        next impact_s (s), its ringing, give no tilt and do not enter the low-pass (inf: none). A
        body's motion changes its acceleration smoothly (BROAD's fastest trials: at most 7.3e3
        m/s^3, though they reach 10.7 g), an impact steps it by tens of g within a sample and clips
        a consumer accelerometer (BROAD's at 16 g), so what the low-pass would keep of it is not a
        velocity change that averages out but the part of its impulse the rail cut off. The
        smoother takes the same decisions, so it carries no impact into the samples beside it.
    heading_sigma: rad, magnetometer heading observation noise.
    heading_steers_bias: the field's heading also corrects the gyro's bias (and, through their
        correlations, the inclination), as the optimal gain would; False: it turns the heading
        only (a Schmidt update: the gain's other parts left at zero, the covariance kept true to
        that gain). A field turned by steel near one sensor, slowly and by a few degrees inside
        the gates, otherwise leaves a bias that tilts the inclination as the sensor turns.
    heading_tilt_coupling: the forward filter takes the heading residual's dependence on the tilt
        as well: the field's large vertical part, tilted by an error about north, turns its
        horizontal part by that error times tan(dip) (3x at BROAD's dip of 72 deg), so that a tilt
        error reads as a heading error when the residual is taken for the heading's alone (h = g,
        False). With it, h is the residual's whole Jacobian: the optimal update then shares the
        residual between heading, tilt and bias by their spreads (with ``heading_steers_bias``
        False, the tilt is a consider state: in the residual's variance, with no gain). On in
        :meth:`free_imu`, whose tilt comes from a low-pass; off where lever arms are compensated
        (the tilt is known to 0.1 deg there, and the coupling only lets the field's own errors in:
        upper arm 0.21 -> 0.24 deg). The smoother keeps h = g: with the gyro noise it measures,
        the field's location-dependent heading would tilt it (BROAD 1.66 -> 1.73 deg).
    heading_gate: innovations of the heading beyond this many of their sigmas are held out (a
        disturbance that turned the field but kept its norm and dip), for at most heading_gate_s
        (s) at a time, so that a true drift is caught up; 0: no gate.
    smoother_heading_factor: the smoother takes each field sample's heading noise as this many
        times heading_sigma. It weighs every sample with the information from both sides of it,
        so an error of the field that lasts seconds (its direction changes as the sensor moves
        about) would count twice. On BROAD both halves of the cross-validation chose 2 (mean total
        1.733 deg against 1.754 at 1.25), but at 2 a field that varies across the room (trial 30)
        smooths worse than it filters (+0.14 deg); 1.25 keeps every trial within 0.02 deg.
    smoother_measured_gyro_noise: the smoother takes the gyro's white noise density as the
        recording shows it where the sensor is quietest (:mod:`.gyro_noise`), if less than
        gyro_noise_density. The forward filter keeps gyro_noise_density, which is a margin for what
        its model lacks (the bias it has not learned yet, scale errors) more than the sensor's
        noise; the smoother, which has both sides of each sample, does better with the noise as it is.
    field_norm_tol: fraction of the reference field norm beyond which the magnetometer is not
        used (disturbance gating); dip_tol_deg: the same for the dip angle, deg.
    earth_field: (least, greatest) norm of a field that can be the Earth's, in the
        magnetometer's unit (EARTH_FIELD_T where it is T, as in ``fuse``), or None where the unit
        is not known: a sample beyond it never steers the heading and never becomes the
        reference, whatever the reference is (one the first samples gave, next to a magnet).
    init_attitude_sigma_deg, init_bias_sigma: 1-sigma of the initial errors (deg, rad/s).
    init_window_s: s of data averaged for the initial attitude.
    gravity: m/s^2.
    reinit_gap_s: a sampling gap longer than this reinitialises the attitude.
    saturated_rate_sigma: rad/s, how far the true rate may lie beyond a clipped gyro sample:
        each clipped step adds (sigma dt)^2 to that axis's attitude variance, so that the observations
        take over until the attitude is known again ...
    saturated_rate_tau_s: s, ... or, > 0, the time over which that excess is correlated (the rate
        stays beyond the rail for the rest of a fast movement): each clipped step then adds its
        white equivalent sigma^2 2 tau dt.

    gyro_sampling: ``average`` (a digital gyro: each sample is the mean rate over the period
        before it) or ``instant`` (an analog gyro read by an ADC, as the paper's): how the
        strapdown integrates (:mod:`.strapdown`).

    Rest (the gyro reads its bias; :mod:`.rest`):
    rest_window_s: s, how long the sensor must lie still (0: no rest detection);
    rest_rate: rad/s, the most the low-passed rate may be then; rest_rate_spread: rad/s, the most
    a sample may deviate from it (at least 3 sqrt(3) times one sample's noise, from
    gyro_noise_density); rest_acc_spread: m/s^2, the same for the specific force;
    rest_mean: at rest the gyro reads its bias: each sample's rate (False), or the mean rate since
    the sensor became still (True): the first samples of a motion that starts smoothly pass the
    thresholds before the detector can tell them from rest, and each sample's rate, trusted to
    its white noise, then takes the onset for bias (0.5 deg/s from a few samples).

    The magnetometer (:mod:`.magnetic`):
    mag_delay_s: s, how late the magnetometer reads against the gyro; None: estimated from the
        recording (the forward filter from the samples before each, the smoother from all).
    mag_settle_s: s, online: a field back inside the gates steers the heading only after this long,
        or after as long as the disturbance lasted, up to mag_settle_max_s (s).
    field_ref_tau_s: s, online: time constant with which the reference field follows slow changes.
    new_field_s: s, online: a field outside the gates that keeps its own norm and dip this long ...
    new_field_rate_deg_s: deg/s, ... while the sensor turns at least this fast on average (a
        turn in proportion to the hold: 360 deg over new_field_s's 20 s), is the new reference
        (a homogeneous field elsewhere in a room; a magnet carried on the sensor never qualifies).
        VQF's magNewMinGyr, 20 deg/s, is the same test.
    new_field_first_s: s, online: how long a new field must hold instead while nothing vouches
        for the reference the filter started with (the first samples' field): until that has held
        inside its gates this long while the sensor turned as fast. VQF's magNewFirstTime, 5 s: a
        magnet near the sensor at the start would else give a reference that the room's field
        never matches again.
    disturbance_band: offline, a disturbance extends in both directions while the field stays
        beyond this fraction of the gates; disturbance_margin_s: s, and then this much further;
        disturbance_island_s: s, undisturbed stretches shorter than this between two
        disturbances count as disturbed.
    """

    gyro_noise_density: float = 0.035 * DEG
    bias_random_walk: float = 0.002 * DEG
    gyro_scale_sigma: float = 0.005
    gyro_scale_tau_s: float = 0.0
    bias_tau_s: float = float("inf")
    tilt_sigma: float = 0.5 * DEG
    tilt_tau_s: float = 0.0
    tilt_sigma_per_eps: float = 4.0 * DEG
    start_tilt_sigma_per_eps: float = 0.0
    start_tilt_tau_s: float = 0.0
    acc_lowpass_tau_s: float = 0.0
    motion_lever_m: float = 0.0
    acc_lowpass_frame: str = "world"
    acc_lowpass_turns_at_start: bool = False
    impact_jerk: float = float("inf")
    impact_s: float = 0.02
    heading_sigma: float = 3.0 * DEG
    heading_steers_bias: bool = True
    heading_tilt_coupling: bool = False
    smoother_heading_factor: float = 1.25
    smoother_measured_gyro_noise: bool = False
    heading_gate: float = 3.0
    heading_gate_s: float = 5.0
    field_norm_tol: float = 0.15
    dip_tol_deg: float = 10.0
    earth_field: tuple[float, float] | None = None
    init_attitude_sigma_deg: float = 10.0
    init_bias_sigma: float = 1.0 * DEG
    init_window_s: float = 0.2
    gravity: float = STANDARD_GRAVITY
    reinit_gap_s: float = 1.0
    saturated_rate_sigma: float = 0.5
    saturated_rate_tau_s: float = 0.0
    gyro_sampling: str = "average"
    rest_window_s: float = 1.5
    rest_rate: float = 2.0 * DEG
    rest_rate_spread: float = 2.0 * DEG
    rest_acc_spread: float = 0.5
    rest_mean: bool = False
    mag_delay_s: float | None = None
    mag_settle_s: float = 0.5
    mag_settle_max_s: float = 10.0
    field_ref_tau_s: float = 20.0
    new_field_s: float = 20.0
    new_field_rate_deg_s: float = 18.0
    new_field_first_s: float = 5.0
    disturbance_band: float = 0.5
    disturbance_margin_s: float = 0.5
    disturbance_island_s: float = 2.0

    def __post_init__(self):
        if self.acc_lowpass_frame not in LOWPASS_FRAMES:
            raise ArmtrackError(f"acc_lowpass_frame must be one of {', '.join(LOWPASS_FRAMES)}, "
                                f"not {self.acc_lowpass_frame!r}")
        if self.earth_field is not None:
            lo, hi = self.earth_field
            if not 0 <= lo < hi:  # NaN too
                raise ArmtrackError(f"earth_field must be (least, greatest) with 0 <= least < greatest, "
                                    f"not {self.earth_field!r}")

    @classmethod
    def paper(cls) -> "FusionSettings":
        """The paper's filter as published: fixed observation noise R (no adaptation to
        |epsilon|), no gyro scale-factor term; for the comparison beside ours."""
        return cls(tilt_sigma_per_eps=0.0, gyro_scale_sigma=0.0)

    def uncompensated(self) -> "FusionSettings":
        """These settings for an arm segment fused without lever-arm compensation (the baseline
        of ``fuse --compensation off|both``): the tilt observed as for a free IMU.

        Each sample's specific force is gravity only once the lever-arm terms are taken out. Left
        in, their part normal to gravity tilts the observation by atan(a / g) while |epsilon|
        (which sees, to first order, only the part along gravity) stays small: a swing's
        tangential acceleration of 3 m/s^2 tilts it by 17 deg and makes |epsilon| 0.45 m/s^2. The
        filter trusted it, the field's dip then left the gate so that the heading lost its
        observation, and the gyro bias took up the tilt residuals (up to 29 deg/s): the heading
        spun (105 deg RMS in ``swing+fast``). A filter that knows nothing of lever arms relies on
        the motion's acceleration averaging out (the sensor's velocity stays bounded): the
        world-frame low-pass of :meth:`free_imu`, kept in the frame the gyro integrates
        (``acc_lowpass_frame="strapdown"``; in the estimate's frame it lags the corrections and,
        started in motion, diverged: 43 deg on the forearm in ``fast``). docs/fusion.md has the
        figures.
        """
        free = FusionSettings.free_imu()
        return replace(self, tilt_sigma=free.tilt_sigma, tilt_sigma_per_eps=free.tilt_sigma_per_eps,
                       acc_lowpass_tau_s=free.acc_lowpass_tau_s, acc_lowpass_frame="strapdown")

    @classmethod
    def free_imu(cls) -> "FusionSettings":
        """For an IMU with no known lever arm (hand-held, as in BROAD): observe the tilt from
        the world-frame low-pass of the specific force (tau 1 s), with looser fixed noise.

        Measured on the six BROAD trials here (bench/bench_broad.py): mean total / heading /
        inclination RMSE 2.29 / 2.05 / 0.94 deg, against 16.1 / 11.3 / 10.7 deg with the arm
        settings. On the simulated arm with lever-arm compensation the arm settings are better
        (0.19 deg against 0.69 deg RMSE, upper arm). The smoother takes the gyro's noise as the
        recording shows it at rest (BROAD's twelve dev trials: smoother 1.75 -> 1.68 deg, issue 26).
        An impact, a specific force stepping faster than IMPACT_JERK, gives no tilt
        (``impact_jerk``; on BROAD only the tapping trial has one). Until the gyro's bias is
        learned, the low-pass's |epsilon| adds LOWPASS_TILT_PER_EPS to the tilt noise
        (``start_tilt_sigma_per_eps``, as its white equivalent over MOTION_CORRELATION_S, and to
        the initial attitude's variance where that was taken in motion) and the corrections turn the low-pass
        (``acc_lowpass_turns_at_start``; issue 26: on simulated single sensors whose motion starts
        before the bias is known, docs/fusion.md has the figures). The heading's residual is taken
        with its dependence on the tilt (``heading_tilt_coupling``: BROAD forward 2.07 -> 2.03 deg,
        the simulated classes' undisturbed 1.40 -> 1.08).
        """
        return cls(tilt_sigma=3.0 * DEG, heading_sigma=10.0 * DEG, tilt_sigma_per_eps=0.0,
                   start_tilt_sigma_per_eps=LOWPASS_TILT_PER_EPS, start_tilt_tau_s=MOTION_CORRELATION_S,
                   acc_lowpass_tau_s=2.0,
                   acc_lowpass_turns_at_start=True, heading_gate=0.0, smoother_measured_gyro_noise=True,
                   impact_jerk=IMPACT_JERK, heading_tilt_coupling=True)

    @classmethod
    def free_arm(cls) -> "FusionSettings":
        """For an arm segment's IMU whose lever arms nobody measured (two sensors on an arm
        without arm.json): :meth:`free_imu`'s low-pass and heading, with the noise an arm's
        motion and an uncalibrated consumer gyro make. Each figure, and why:

        - the low-pass kept in the frame the gyro integrates (``strapdown``; in the world frame
          a correction is pulled back by the samples before it and, started in motion, it
          diverged: 43 deg on the forearm);
        - the tilt noise as a density (``tilt_tau_s``): the low-pass's error is the part of the
          sensor's velocity that has not averaged out, (v - LP(v)) / tau, and lasts about a
          movement (its correlation time 0.1-0.2 s on the simulated arm's joint, fast and session
          motions, 1-3 s on swing), so each sample carries less the faster the rate; the
          hand-held settings take 3 deg per sample at any rate, and so trust the low-pass five
          times more at 200 Hz than at 40 Hz;
        - that error grows with the sensor's speed, about |w| r, and is small at the turns of a
          movement and while the arm holds still: a fixed noise is too loose in slow motion and
          too tight in fast. ``motion_lever_m`` 0.7 m: a sensor on an arm moves at |w| times
          0.15-0.45 m (its own segment's lever and the segments above it), and the figure also
          covers the low-pass's blur when the gyro's scale error turns the frame it is kept in;
        - the gyro's scale and cross-axis error (1 % of the rate, uncalibrated consumer MEMS) as
          systematic over a movement (``gyro_scale_tau_s`` 0.3 s): at 700 deg/s it is several
          deg/s, which the filter would otherwise read as bias;
        - clipped rates (``saturated_rate_tau_s``): the true rate stays beyond the rail for the
          rest of the movement, up to 2 rad/s beyond it;
        - the bias's drift 0.01 deg/s/sqrt(s) (the paper's analog gyros; a BMI270 drifts a
          fifth of that);
        - no extra tilt noise while the bias is unknown (``start_tilt_sigma_per_eps`` 0): the
          noise already grows with the sensor's speed (``motion_lever_m``), the same unaveraged
          motion, and on the raw paper-profile gyros (1 deg/s bias) the tilt must hold the
          attitude while the bias is learned: with free_imu's term, ``fast`` at 100 Hz, seed 1,
          upper arm 4.58 -> 5.76 deg inclination RMSE (issue 26);
        - rest: the bias read from the mean rate since the sensor became still (``rest_mean``),
          and a raw gyro's bias up to 3.5 deg/s allowed (a bias of 1 deg/s 1-sigma on each axis
          exceeds it 0.7 % of the time, and 2 deg/s a quarter of the time: such a gyro never
          rests).

        Chosen on simulated arm recordings without lever arms (bench/bench_free_arm.py, with its
        cross-validation); docs/fusion.md has the figures. BROAD keeps :meth:`free_imu` (forward
        2.09 against 2.85 deg mean total RMSE with these: hand-held, its translations are not
        turns about a joint).
        """
        return replace(cls.free_imu(), acc_lowpass_frame="strapdown", tilt_sigma=1.5 * DEG, tilt_tau_s=MOTION_CORRELATION_S,
                       motion_lever_m=0.7, gyro_scale_sigma=0.01, gyro_scale_tau_s=0.3, bias_random_walk=0.01 * DEG,
                       saturated_rate_sigma=2.0, saturated_rate_tau_s=0.3, rest_rate=3.5 * DEG, rest_mean=True,
                       heading_steers_bias=False, smoother_measured_gyro_noise=False, start_tilt_sigma_per_eps=0.0)
