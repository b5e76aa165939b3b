"""Settings of the filters and the supervisor: one table each, units and bounds (host).

Read from one TOML file (`[filter]`, `[thesis]`, `[ukf]`, `[pf]`, `[supervisor]`, `[motion]`
sections); a bad value fails at start with a message that names the section, the key and the allowed
range; an unknown section or key fails naming the closest known one. check_config() checks every
section whatever the model (pi.filters.registry.check_config also checks the model's name).
"""

import difflib
import os
import tomllib

from portable.settings import Settings, SettingsError

# fmt: off
FILTER = (
    ("imu_x", 120.0, -1000.0, 1000.0, "mm", "IMU position in the body frame, +x forward"),
    ("imu_y", 140.0, -1000.0, 1000.0, "mm", "IMU position in the body frame, +y left"),
    ("imu_yaw", 0.0, -3.1416, 3.1416, "rad", "IMU x axis relative to the body x axis"),
    ("accel_noise", 40.0, 0.1, 10000.0, "mm/s^2", "1-sigma acceleration noise (BNO086 ~26 at 400 Hz + margin)"),
    ("alpha_noise", 6.0, 0.01, 1000.0, "rad/s^2", "1-sigma angular acceleration (process)"),
    ("bias_walk", 2.0, 0.0, 1000.0, "mm/s^2/sqrt(s)", "accelerometer bias random walk"),
    ("bias_init", 100.0, 0.0, 10000.0, "mm/s^2", "1-sigma initial accelerometer bias"),
    ("yaw_walk", 0.002, 0.0, 1.0, "rad/sqrt(s)", "IMU yaw offset random walk (game-RV drift)"),
    ("imu_yaw_noise", 0.003, 1e-5, 1.0, "rad", "1-sigma IMU yaw"),
    ("cam_delay", 0.200, 0.0, 1.0, "s", "capture to arrival, less the age (a phone: 0.165-0.27)"),
    ("delay_learn", 1, 0, 1, "0/1", "1: learn the camera delay online (a filter state), from cam_delay"),
    ("delay_hold", 1, 0, 1, "0/1", "1: cam_delay holds until the poses show it wrong; 0: learnt at once"),
    ("delay_sigma", 0.08, 0.001, 0.5, "s", "1-sigma doubt of cam_delay at the start (delay_learn)"),
    ("delay_walk", 0.001, 0.0, 0.1, "s/sqrt(s)", "random walk of the delay (slow drift; steps: delay_step_h)"),
    ("delay_step_h", 5.0, 0.0, 1000.0, "sigma", "delay step declared: CUSUM of its updates (0: never)"),
    ("delay_step_k", 0.25, 0.0, 10.0, "sigma", "that CUSUM's allowance per pose (half the shift it looks for)"),
    ("delay_step_sigma", 0.03, 0.001, 0.5, "s", "1-sigma the delay's doubt grows to when a step is declared"),
    ("delay_excite", 200.0, 0.0, 100000.0, "mm/s^2", "delay learnt 0.5 s after the twist changes this fast"),
    ("delay_max", 0.5, 0.0, 1.0, "s", "largest camera delay learnt; the horizon stays long enough for it"),
    ("cam_sigma_scale", 1.0, 0.1, 100.0, "", "multiplies the camera's own sigmas"),
    ("cam_time_sigma", 0.025, 0.0, 0.5, "s", "1-sigma stamp jitter (x speed, in R); stamp_learn: its floor"),
    ("stamp_learn", 1, 0, 1, "0/1", "1: learn the stamps' jitter from the innovations"),
    ("cam_sigma_min", 1.0, 0.01, 1000.0, "mm", "floor of the camera position sigma"),
    ("cam_theta_sigma_min", 0.005, 1e-5, 1.0, "rad", "floor of the camera yaw sigma"),
    ("gate", 5.0, 1.0, 100.0, "sigma", "camera poses farther than this (Mahalanobis) are rejected"),
    ("reinit_after", 10, 1, 1000, "poses", "consecutive rejections before the filter re-initialises"),
    ("horizon_margin", 0.05, 0.01, 1.0, "s", "fusion horizon = cam_delay + this (room for the age and jitter)"),
    ("ekf_hz", 100.0, 10.0, 1000.0, "Hz", "covariance propagation rate (IMU samples are averaged)"),
    ("slip_frac", 0.15, 0.0, 2.0, "", "commanded-twist prior: 1-sigma as a fraction of speed"),
    ("slip_floor", 30.0, 0.1, 10000.0, "mm/s", "commanded-twist prior: 1-sigma floor"),
    ("slip_mean", 0.03, 0.0, 0.5, "", "commanded-twist prior: mean share of speed lost to slip (thesis: 3 %)"),
    ("slip_omega", 0.3, 0.001, 100.0, "rad/s", "commanded-twist prior: 1-sigma yaw rate"),
    ("cmd_timing", 0.05, 0.0, 1.0, "s", "commanded-twist prior: timing doubt (x the twist's rate of change)"),
    ("zupt_sigma", 2.0, 0.01, 1000.0, "mm/s", "zero-velocity update 1-sigma"),
    ("zupt_after", 0.25, 0.0, 10.0, "s", "commanded zero this long before standstill is declared"),
    ("zupt_omega_sigma", 0.002, 1e-5, 10.0, "rad/s", "zero-velocity update 1-sigma of the yaw rate"),
    ("zupt_accel", 150.0, 1.0, 10000.0, "mm/s^2", "IMU quieter than this (recent peak) for standstill"),
    ("zupt_accel_tau", 0.1237458, 0.001, 10.0, "s", "decay time of that peak (0.98/sample at 400 Hz)"),
    ("imu_timeout", 0.05, 0.005, 5.0, "s", "no IMU this long: predict blind (IMU blackout)"),
    ("cam_timeout", 1.0, 0.05, 60.0, "s", "no camera pose this long: degraded"),
    ("init_sigma_xy", 20.0, 0.1, 10000.0, "mm", "1-sigma position at (re-)initialisation"),
    ("init_sigma_theta", 0.05, 1e-4, 3.2, "rad", "1-sigma yaw at (re-)initialisation"),
    ("init_sigma_v", 50.0, 0.1, 10000.0, "mm/s", "1-sigma velocity at (re-)initialisation"),
    ("init_sigma_omega", 0.2, 1e-4, 100.0, "rad/s", "1-sigma yaw rate at (re-)initialisation"),
    ("init_sigma_psi", 2.0, 1e-4, 10.0, "rad", "1-sigma IMU yaw offset when no IMU yaw is known yet"),
    ("odo_kind", "none", None, None, "", "'none', 'wheels' or 'tracking': what the chassis' encoders measure"),
    ("odo_wheel_radius", 30.0, 5.0, 200.0, "mm", "drive-wheel encoders: the wheels' radius"),
    ("odo_half_wheelbase", 110.0, 10.0, 1000.0, "mm", "drive-wheel encoders: centre to front axle"),
    ("odo_half_track", 130.0, 10.0, 1000.0, "mm", "drive-wheel encoders: centre to wheel contact, sideways"),
    ("odo_tracking", ((0.0, 100.0, 0.0, 19.0), (0.0, -100.0, 0.0, 19.0), (-80.0, 0.0, 90.0, 19.0)),
     None, None, "mm, mm, deg, mm", "tracking wheels: (x, y, rolling direction, radius) each, body frame"),
    ("odo_sigma", 0.03, 0.0, 1.0, "", "odometry 1-sigma per wheel, share of its speed (tracking: ~0.005)"),
    ("odo_floor", 3.0, 0.01, 1000.0, "mm/s", "odometry 1-sigma floor per wheel (quantisation)"),
    ("odo_slip_mean", 0.03, 0.0, 0.5, "", "share of the wheels' speed the body loses (drive wheels only)"),
    ("odo_learn_slip", 0, 0, 1, "0/1", "drive wheels: learn their slip from the camera (experimental)"),
    ("odo_gate", 5.0, 1.0, 100.0, "sigma", "odometry innovation beyond this (Mahalanobis): the wheels slip"),
    ("odo_slip_dv", 40.0, 1.0, 10000.0, "mm/s", "wheels and IMU disagree on the velocity by this: they slip"),
    ("odo_slip_dw", 0.3, 0.01, 100.0, "rad/s", "wheels and IMU yaw rate disagree by this: they slip"),
    ("odo_slip_hold", 0.3, 0.0, 10.0, "s", "slipping lasts this long after the last sign of it"),
    ("odo_slip_inflate", 1e4, 1.0, 1e8, "", "odometry variance x this while the wheels slip (the IMU carries)"),
    ("odo_drift_tau", 60.0, 0.0, 10000.0, "s", "IMU yaw drift learnt against the wheels' yaw over (0: off)"),
)

THESIS = (
    # The thesis gives no values. These follow from physics: an acceleration noise of 60
    # mm/s^2 at 400 Hz gives q_vel = (60 * 0.0025)^2 per step; R_loc from the thesis' measured 3.5 mm
    # mean camera error; R_rot from a 0.01 rad IMU yaw.
    ("imu_x", 120.0, -1000.0, 1000.0, "mm", "IMU position in the body frame"),
    ("imu_y", 140.0, -1000.0, 1000.0, "mm", "IMU position in the body frame"),
    ("q_pos", 0.01, 1e-6, 1e6, "mm^2", "Q: position variance per step"),
    ("q_theta", 1e-6, 1e-12, 1.0, "rad^2", "Q: yaw variance per step"),
    ("q_vel", 0.0225, 1e-6, 1e6, "(mm/s)^2", "Q: velocity variance per step"),
    ("r_loc", 12.0, 1e-6, 1e6, "mm^2", "R_loc: camera position variance"),
    ("r_rot", 1e-4, 1e-12, 1.0, "rad^2", "R_rot: IMU yaw variance"),
    ("b_half", 0, 0, 1, "0/1", "0: B holds dt^2 as in the thesis; 1: dt^2/2"),
)
UKF = (
    # The unscented filter (pi/filters/ukf.py) also reads every [filter] setting (same model, same noises).
    ("alpha", 1.0, 1e-3, 1.0, "", "sigma-point spread: sqrt(alpha^2 (N + kappa)) sigmas (N = 9 states)"),
    ("beta", 2.0, 0.0, 10.0, "", "prior-shape weight of the central point (2: Gaussian)"),
    ("kappa", 0.0, -8.0, 100.0, "", "secondary spread; lambda = alpha^2 (N + kappa) - N must exceed -N"),
)
PF = (
    # The particle filter (pi/filters/pf.py) also reads [filter]: the robot, the camera delay and sigmas, the
    # horizon, the standstill detector and the initial sigmas.
    ("particles", 500, 20, 20000, "", "particles over x, y, theta (+ velocity, IMU yaw offset)"),
    ("seed", 1, 0, 2147483647, "", "random seed (a replay draws the same particles)"),
    ("accel_sigma", 300.0, 0.1, 10000.0, "mm/s^2", "proposal: 1-sigma acceleration (velocity diversity)"),
    ("cmd_tau", 0.5, 0.01, 100.0, "s", "proposal: velocity relaxes to the commanded twist in this time"),
    ("bias_from_ekf", 60.0, 0.0, 1e4, "mm/s^2", "bias: the side EKF's once its sigma is below this (0: never)"),
    ("bias_tau", 0.5, 0.01, 1000.0, "s", "bias = mean IMU acceleration at standstill, this time constant"),
    ("psi_walk", 0.003, 0.0, 1.0, "rad/sqrt(s)", "proposal: IMU yaw offset random walk"),
    ("pos_walk", 5.0, 0.0, 1000.0, "mm/sqrt(s)", "proposal: position jitter (keeps the cloud diverse)"),
    ("outlier", 1e-3, 1e-9, 0.5, "", "likelihood floor: chance that a camera pose is not ours"),
    ("resample_below", 0.5, 0.0, 1.0, "", "resample (systematic) when N_eff / particles drops below this"),
    ("collapse_sigma", 5.0, 1.0, 100.0, "sigma", "a pose farther than this from every particle is unexplained"),
    ("inject_after", 3, 1, 1000, "poses", "unexplained poses in a row before particles are drawn at the pose"),
    ("inject_frac", 0.5, 0.01, 1.0, "", "fraction of the particles re-drawn around the camera pose"),
)
SUPERVISOR = (
    ("chassis_port", "/dev/ttyAMA3", None, None, "", "serial port of the chassis board"),
    ("lift_port", "/dev/ttyAMA4", None, None, "", "serial port of the lift/IMU board"),
    ("baud", 460800, 9600, 4000000, "bit/s", "both board links"),
    ("udp_bind", "0.0.0.0", None, None, "", "address to receive camera poses on (the Wi-Fi side's, or all)"),
    ("udp_port", 5005, 0, 65535, "", "camera pose port (0: any free port)"),
    ("api_host", "127.0.0.1", None, None, "", "robot-program API address (keep it local)"),
    ("api_port", 5006, 0, 65535, "", "robot-program API port, JSON lines over TCP (0: any free)"),
    ("marker_id", 1, 0, 1000, "", "our robot's ArUco id; other ids are opponents"),
    ("hmac_key_file", "", None, None, "", "file with the camera datagrams' shared key (python -m pi.keygen)"),
    ("insecure_udp", False, None, None, "", "true: accept unsigned poses (no key; trusted network only)"),
    ("max_pose_age_ms", 400.0, 1.0, 5000.0, "ms", "camera poses older than this are stale"),
    ("model", "ekf", None, None, "", "estimator: ekf, ukf, pf, ekf_thesis, vision_only or imu_only"),
    ("log_dir", "logs", None, None, "", "event logs are written here, one file per start"),
    ("log_flush_s", 1.0, 0.05, 60.0, "s", "fsync the log at least this often"),
    ("log_keep_mb", 2000.0, 1.0, 1e6, "MB", "older runs in log_dir are deleted beyond this total"),
    ("log_keep_days", 30.0, 0.01, 3650.0, "days", "runs older than this are deleted from log_dir"),
    ("log_min_free_mb", 50.0, 0.0, 1e6, "MB", "below this free space in log_dir the run stops logging"),
    ("cmd_hz", 50.0, 5.0, 500.0, "Hz", "chassis command rate"),
    ("cmd_timeout_s", 0.5, 0.05, 10.0, "s", "a robot program's velocity lapses after this"),
    ("heartbeat_hz", 5.0, 1.0, 50.0, "Hz", "heartbeats to the boards"),
    ("reopen_s", 1.0, 0.1, 60.0, "s", "retry period for a missing serial port"),
    ("board_silent_s", 0.25, 0.05, 5.0, "s", "a board not heard this long is down, its port open or not"),
    ("verdict_timeout_s", 0.3, 0.05, 5.0, "s", "a lift or gripper command unanswered this long fails"),
    ("stop_on_imu_loss", 1, 0, 1, "0/1", "1: hold the robot still while the IMU stream is gone"),
    ("accel_lin", 1500.0, 10.0, 20000.0, "mm/s^2", "the chassis' ramp (mirror of its setting)"),
    ("accel_ang", 8.0, 0.1, 100.0, "rad/s^2", "the chassis' angular ramp"),
    ("motor_lag_s", 0.06, 0.0, 1.0, "s", "time constant of the wheels behind the ramp (motor + link)"),
    ("brake_lag_s", 0.03, 0.0, 1.0, "s", "time constant of the wheels stopping, ramp at 0 (motors shorted)"),
    ("speed_limit", 1500.0, 10.0, 30000.0, "mm/s", "API velocities are clamped to this"),
    ("omega_limit", 10.0, 0.1, 30.0, "rad/s", "API yaw rates are clamped to this"),
    ("max_clients", 16, 1, 1000, "", "API connections; at the cap the longest-idle one is closed"),
    ("client_idle_s", 60.0, 1.0, 86400.0, "s", "a client silent this long is closed (not subscribers)"),
    ("imu_lost_s", 0.2, 0.01, 5.0, "s", "no IMU sample this long: IMU lost (robot held, imu_stale)"),
    ("health_s", 5.0, 0.5, 600.0, "s", "period of the health summary line on stdout (the journal)"),
    ("camera_warn_s", 1.0, 0.1, 60.0, "s", "warn when our camera pose has been silent this long"),
    ("imu_warn_hz", 100.0, 1.0, 2000.0, "Hz", "warn when the IMU rate over the last second falls below this"),
    ("match_s", 100.0, 1.0, 600.0, "s", "match length the boards are armed with (Eurobot: 100 s)"),
    # live view and MCAP recordings (pi/logs/live.py, pi/logs/mcap_log.py)
    ("log_format", "csv", None, None, "", "csv | mcap | both: the event log's file format(s)"),
    ("live", 0, 0, 1, "0/1", "1: serve the Foxglove live view (needs the foxglove-sdk package)"),
    ("live_host", "0.0.0.0", None, None, "", "live view WebSocket address"),
    ("live_port", 8765, 0, 65535, "", "live view WebSocket port, ws://HOST:PORT (0: any free)"),
    ("live_compat_port", 8766, -1, 65535, "", "the live view for viewers speaking only "
     "foxglove.websocket.v1 (Foxglove Studio 1.x, Lichtblick <= 1.21); -1: off, 0: any free"),
    ("live_hz", 20.0, 1.0, 100.0, "Hz", "rate of the scene, pose and time series (live and MCAP)"),
    ("live_backlog", 64, 1, 100000, "messages", "queue per viewer; a slow viewer loses the oldest"),
    ("live_field", "", None, None, "", "field TOML for the table markers; '' = the 2025/26 rules"),
)
MOTION = (
    # Mirrors of the chassis board's geometry and wheel limit (firmware/chassis_esp32/chassis_settings.py):
    # the planner shares wheel_max between translation and rotation through the inverse kinematics.
    ("wheel_radius", 30.0, 5.0, 200.0, "mm", "mecanum wheel radius r (mirror of the chassis')"),
    ("half_wheelbase", 110.0, 10.0, 1000.0, "mm", "lx (mirror of the chassis')"),
    ("half_track", 130.0, 10.0, 1000.0, "mm", "ly (mirror of the chassis')"),
    ("wheel_max", 21.0, 1.0, 200.0, "rad/s", "wheel speed at duty 1 (mirror of the chassis')"),
    ("wheel_frac", 0.8, 0.1, 1.0, "", "share of wheel_max the plan may use (the rest is feedback's)"),
    ("accel_frac", 0.6, 0.05, 1.0, "", "share of the chassis ramp (accel_lin, accel_ang) the plan uses"),
    ("v_max", 1000.0, 10.0, 5000.0, "mm/s", "planned linear speed cap (a request may ask less)"),
    ("w_max", 3.0, 0.1, 20.0, "rad/s", "planned yaw rate cap (a request may ask less)"),
    ("a_corner", 600.0, 10.0, 20000.0, "mm/s^2", "path corners: sideways acceleration (corner speed)"),
    ("blend_mm", 150.0, 0.0, 2000.0, "mm", "path corners are rounded from this far before the waypoint"),
    ("kp_lin", 10.0, 0.0, 50.0, "1/s", "feedback gain on the position error"),
    ("kp_ang", 10.0, 0.0, 50.0, "1/s", "feedback gain on the yaw error"),
    ("fb_max_lin", 150.0, 0.0, 2000.0, "mm/s", "feedback speed clamp"),
    ("fb_max_ang", 1.0, 0.0, 20.0, "rad/s", "feedback yaw-rate clamp"),
    ("lead_s", 0.06, 0.0, 0.5, "s", "feedforward taken this far ahead (the wheels' lag behind commands)"),
    ("approach_s", 0.3, 0.0, 5.0, "s", "the final approach takes over this long before the profile ends"),
    ("approach_accel", 800.0, 1.0, 20000.0, "mm/s^2", "final approach: speed <= sqrt(2 a d), no overshoot"),
    ("approach_alpha", 4.0, 0.01, 100.0, "rad/s^2", "final approach: yaw rate <= sqrt(2 alpha e)"),
    ("stop_s", 0.03, 0.0, 1.0, "s", "final approach: the robot rolls speed x this after a zero command"),
    ("v_min", 18.0, 0.0, 200.0, "mm/s", "final approach: slowest wheel-rim speed sent (above the dead band)"),
    ("pos_tol", 2.0, 0.1, 100.0, "mm", "arrived: position error within this"),
    ("yaw_tol", 0.005, 0.0001, 0.5, "rad", "arrived: yaw error within this"),
    # Longer than the fusion horizon (cam_delay + horizon_margin, 0.2 s by default): a camera pose of the robot
    # standing at the target is fused before the arrival is declared (0.15 s left yaw 0.6 deg off).
    ("settle_s", 0.35, 0.0, 5.0, "s", "arrived: both tolerances held this long"),
    ("still_mm", 0.5, 0.01, 50.0, "mm", "arrived: the estimated position moved at most this over settle_s"),
    ("still_rad", 0.002, 0.0001, 0.5, "rad", "arrived: the estimated yaw moved at most this over settle_s"),
    ("settle_max_s", 2.0, 0.0, 60.0, "s", "arrived: this long after first in both tolerances, moving or not"),
    ("margin_mm", 180.0, 0.0, 1000.0, "mm", "targets this close to the table edge are refused (robot size)"),
    ("table_x", 3000.0, 100.0, 20000.0, "mm", "table length along x"),
    ("table_y", 2000.0, 100.0, 20000.0, "mm", "table width along y"),
    ("timeout_factor", 2.0, 1.0, 100.0, "", "a motion fails after factor x its profile time + timeout_s"),
    ("timeout_s", 3.0, 0.0, 600.0, "s", "see timeout_factor (a request's own timeout wins)"),
    ("track_max", 150.0, 1.0, 10000.0, "mm", "following error beyond this fails the motion (blocked)"),
    ("link_timeout_s", 0.5, 0.05, 10.0, "s", "no chassis status this long: the link is down, motion fails"),
    ("max_waypoints", 64, 1, 1000, "", "longest path accepted"),
    # Giving way (pi/clearance.py): goto and path keep clearance_mm between our footprint and an
    # opponent's along the way they are about to drive, stand while it is taken, go on once it is free.
    ("give_way", 1, 0, 1, "0/1", "1: goto and path slow down and stand for opponents (0: drive through)"),
    ("clearance_mm", 100.0, 0.0, 1000.0, "mm", "goto and path keep this between our footprint and an opponent"),
    ("footprint_length_mm", 300.0, 50.0, 2000.0, "mm", "our footprint along the body x, centred on the robot"),
    ("footprint_width_mm", 300.0, 50.0, 2000.0, "mm", "our footprint along the body y, centred on the robot"),
    ("opponent_radius_mm", 220.0, 10.0, 1000.0, "mm", "radius of the disc an opponent is (300 x 300 mm: 212)"),
    ("lookahead_mm", 300.0, 0.0, 5000.0, "mm", "the way is checked this far beyond the stopping distance"),
    ("opponent_predict_s", 2.0, 0.0, 5.0, "s", "an opponent takes the way its velocity gives it in this"),
    ("opponent_stale_s", 1.0, 0.05, 10.0, "s", "an opponent is forgotten this long after its last pose"),
    ("wait_timeout_s", 5.0, 0.1, 600.0, "s", "a motion standing for an opponent this long fails (says who)"),
)
# fmt: on


SECTIONS = {"supervisor": SUPERVISOR, "filter": FILTER, "thesis": THESIS, "ukf": UKF, "pf": PF,
            "motion": MOTION}  # fmt: skip


def _closest(name, known):
    near = difflib.get_close_matches(str(name), sorted(known), n=1, cutoff=0.5)
    return " (did you mean %r?)" % near[0] if near else " (known: %s)" % ", ".join(sorted(known))


def check_config(cfg):
    """The supervisor settings of a parsed TOML config, after checking every section (whatever
    the model): unknown sections and keys, types, integers and bounds. Raises SettingsError."""
    if not isinstance(cfg, dict):
        raise SettingsError("the configuration must be a TOML table")
    for name, value in cfg.items():
        if name not in SECTIONS:
            raise SettingsError("unknown section [%s]%s" % (name, _closest(name, SECTIONS)))
        if not isinstance(value, dict):
            raise SettingsError(
                "[%s] must be a section (a table of settings), not %r" % (name, value)
            )
    for name, table in SECTIONS.items():
        if name != "supervisor":
            section(table, cfg.get(name), name)
    return supervisor_settings(cfg.get("supervisor"))


def motion_settings(overrides=None):
    return section(MOTION, overrides, "motion")


def supervisor_settings(overrides=None):
    """The [supervisor] section (its model's name is checked by pi.filters.registry.check_config)."""
    s = section(SUPERVISOR, overrides, "supervisor")
    if s.log_format not in ("csv", "mcap", "both"):
        raise SettingsError("[supervisor] setting log_format must be csv, mcap or both")
    for key in ("chassis_port", "lift_port"):
        if os.path.isdir(getattr(s, key)):
            raise SettingsError("[supervisor] %s = %r is a directory, not a serial port"
                                % (key, getattr(s, key)))  # fmt: skip
    if os.path.realpath(s.chassis_port) == os.path.realpath(s.lift_port):
        raise SettingsError(
            "[supervisor] chassis_port and lift_port are the same device (%s): each board needs its "
            "own serial port" % s.chassis_port
        )
    return s


def load_toml(path):
    """Parsed TOML file; SettingsError with the path if missing or invalid."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise SettingsError("config file %s not found" % path) from None
    except tomllib.TOMLDecodeError as e:
        raise SettingsError("config file %s is not valid TOML: %s" % (path, e)) from None


def section(table, values, name):
    """Settings of one section; errors name it ('[filter] gate = ...') and the closest known key."""
    if values is not None and not isinstance(values, dict):
        raise SettingsError("[%s] must be a section (a table of settings)" % name)
    known = [row[0] for row in table]
    for key in values or {}:
        if key not in known:
            raise SettingsError("[%s] unknown setting %r%s" % (name, key, _closest(key, known)))
    try:
        return Settings(table, values or {})
    except SettingsError as e:
        raise SettingsError("[%s] %s" % (name, e)) from None


def filter_settings(overrides=None):
    return section(FILTER, overrides, "filter")


def thesis_settings(overrides=None):
    return section(THESIS, overrides, "thesis")
