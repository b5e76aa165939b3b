"""Settings of the filters and the supervisor: one table each, units and bounds (host).

Read from one TOML file (`[filter]`, `[thesis]`, `[supervisor]` sections); a bad value fails at start
with a message that names the section, the key and the allowed range; an unknown section or key
fails naming the closest known one. check_config() checks every section whatever the model.
"""

import difflib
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
    ("cam_delay", 0.150, 0.0, 1.0, "s", "capture-to-arrival delay not in the datagram's age"),
    ("delay_learn", 0, 0, 1, "0/1", "1: learn the camera delay online (a filter state), from cam_delay"),
    ("delay_sigma", 0.08, 0.001, 0.5, "s", "1-sigma doubt of cam_delay at the start (delay_learn)"),
    ("delay_walk", 0.004, 0.0, 0.1, "s/sqrt(s)", "random walk of the camera delay (load, Wi-Fi)"),
    ("delay_max", 0.5, 0.0, 1.0, "s", "largest camera delay learnt; the horizon stays long enough for it"),
    ("cam_sigma_scale", 1.0, 0.1, 100.0, "", "multiplies the camera's own sigmas"),
    ("cam_time_sigma", 0.015, 0.0, 0.5, "s", "1-sigma jitter of the camera delay: x speed, added to the sigma"),
    ("cam_sigma_min", 1.0, 0.01, 1000.0, "mm", "floor of the camera position sigma"),
    ("cam_theta_sigma_min", 0.005, 1e-5, 1.0, "rad", "floor of the camera yaw sigma"),
    ("gate", 5.0, 1.0, 100.0, "sigma", "camera poses farther than this (Mahalanobis) are rejected"),
    ("reinit_after", 10, 1, 1000, "poses", "consecutive rejections before the filter re-initialises"),
    ("horizon_margin", 0.1, 0.01, 1.0, "s", "fusion horizon = cam_delay + this (room for the age and jitter)"),
    ("ekf_hz", 100.0, 10.0, 1000.0, "Hz", "covariance propagation rate (IMU samples are averaged)"),
    ("slip_frac", 0.15, 0.0, 2.0, "", "commanded-twist prior: 1-sigma as a fraction of speed"),
    ("slip_floor", 30.0, 0.1, 10000.0, "mm/s", "commanded-twist prior: 1-sigma floor"),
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
    ("model", "ekf", None, None, "", "estimator: a name in pi.models.MODELS (ekf, ekf_thesis, ...)"),
    ("log_dir", "logs", None, None, "", "event logs are written here, one file per start"),
    ("log_flush_s", 1.0, 0.05, 60.0, "s", "fsync the log at least this often"),
    ("cmd_hz", 50.0, 5.0, 500.0, "Hz", "chassis command rate"),
    ("cmd_timeout_s", 0.5, 0.05, 10.0, "s", "a robot program's velocity lapses after this"),
    ("heartbeat_hz", 5.0, 1.0, 50.0, "Hz", "heartbeats to the boards"),
    ("reopen_s", 1.0, 0.1, 60.0, "s", "retry period for a missing serial port"),
    ("stop_on_imu_loss", 1, 0, 1, "0/1", "1: hold the robot still while the IMU stream is gone"),
    ("imu_lost_s", 0.2, 0.01, 5.0, "s", "no IMU sample this long: the IMU stream is gone"),
    ("accel_lin", 1500.0, 10.0, 20000.0, "mm/s^2", "the chassis' ramp (mirror of its setting)"),
    ("accel_ang", 8.0, 0.1, 100.0, "rad/s^2", "the chassis' angular ramp"),
    ("motor_lag_s", 0.06, 0.0, 1.0, "s", "time constant of the wheels behind the ramp (motor + link)"),
    ("speed_limit", 1500.0, 10.0, 30000.0, "mm/s", "API velocities are clamped to this"),
    ("omega_limit", 10.0, 0.1, 30.0, "rad/s", "API yaw rates are clamped to this"),
    ("max_clients", 16, 1, 1000, "", "API connections; at the cap the longest-idle one is closed"),
    ("client_idle_s", 60.0, 1.0, 86400.0, "s", "a client silent this long is closed (not subscribers)"),
    ("imu_lost_s", 0.2, 0.01, 5.0, "s", "no IMU sample this long: IMU lost (robot held, imu_stale)"),
    ("health_s", 5.0, 0.5, 600.0, "s", "period of the health summary line on stdout (the journal)"),
    ("camera_warn_s", 1.0, 0.1, 60.0, "s", "warn when our camera pose has been silent this long"),
    ("imu_warn_hz", 100.0, 1.0, 2000.0, "Hz", "warn when the IMU rate over the last second falls below this"),
)
# fmt: on


SECTIONS = {"supervisor": SUPERVISOR, "filter": FILTER, "thesis": THESIS}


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
    filter_settings(cfg.get("filter"))
    thesis_settings(cfg.get("thesis"))
    return supervisor_settings(cfg.get("supervisor"))


def supervisor_settings(overrides=None):
    from pi.models import MODELS  # pi.models builds on this module

    s = section(SUPERVISOR, overrides, "supervisor")
    if s.model not in MODELS:
        raise SettingsError("[supervisor] setting model must be one of %s" % ", ".join(MODELS))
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
