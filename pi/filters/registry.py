"""Every estimator, written once: name, factory, settings section, what pi.tune can fit (host).

Each row of MODELS is a Model; everything that picks an estimator by name (the supervisor, pi.replay,
pi.tune, the simulator's report, the benches) goes through here, so a new estimator is one row.
"""

from pi import settings
from pi.filters.baselines import ImuOnly, VisionOnly
from pi.filters.ekf import Ekf
from pi.filters.pf import ParticleFilter
from pi.filters.thesis import ThesisEkf
from pi.filters.ukf import Ukf
from pi.settings import FILTER, PF, SECTIONS, THESIS, UKF, SettingsError, section
from portable.settings import Settings


class Model:
    """One estimator: build(settings) -> Filter; its settings section (TOML name and table).

    tunable: {setting: (lower, upper, log scale)} that pi.tune may fit; tune_default: the names it
    fits when --params is not given; tune_fixed: settings forced while tuning (a gate would make
    the criterion jump). uses_imu: False if the estimator ignores the IMU (the supervisor need not
    hold the robot when the IMU stream is lost). base: another section whose settings the model
    also reads (the UKF and the PF read [filter]: same robot, camera delay and noises).
    """

    def __init__(self, name, build, section, table, tunable=None, tune_default=(), tune_fixed=None,
                 uses_imu=True, base=None):  # fmt: skip
        self.name = name
        self.base = base
        self.uses_imu = uses_imu
        self.build = build
        self.section = section
        self.table = table
        self.tunable = dict(tunable or {})
        self.tune_default = tuple(tune_default)
        self.tune_fixed = dict(tune_fixed or {})


# fmt: off
_TABLE = (
    Model("ekf", Ekf, "filter", FILTER,
          tunable={
              "cam_delay": (0.0, 0.6, False),
              "accel_noise": (2.0, 2000.0, True),
              "cam_sigma_scale": (0.1, 20.0, True),
              "cam_time_sigma": (0.001, 0.2, True),
              "slip_frac": (0.01, 2.0, True),
              "imu_yaw_noise": (1e-4, 0.1, True),
          },
          tune_default=("cam_delay", "accel_noise", "cam_sigma_scale", "cam_time_sigma"),
          tune_fixed={"gate": 100.0, "reinit_after": 1000, "delay_learn": 0,
                      "stamp_learn": 0}),
    Model("ekf_thesis", ThesisEkf, "thesis", THESIS,
          tunable={
              "q_pos": (1e-4, 1e3, True),
              "q_vel": (1e-4, 1e3, True),
              "r_loc": (0.1, 1e4, True),
              "r_rot": (1e-7, 1e-1, True),
          },
          tune_default=("q_pos", "q_vel", "r_loc", "r_rot")),
    Model("ukf", Ukf, "ukf", UKF, base="filter"),
    Model("pf", ParticleFilter, "pf", PF, base="filter"),
    Model("vision_only", lambda s: VisionOnly(), "filter", FILTER, uses_imu=False),
    Model("imu_only", lambda s: ImuOnly(s.imu_x, s.imu_y), "filter", FILTER),
)
# fmt: on

BY_NAME = {m.name: m for m in _TABLE}
MODELS = tuple(m.name for m in _TABLE)


def get(name):
    """The Model called name; ValueError naming the choices otherwise."""
    try:
        return BY_NAME[name]
    except KeyError:
        raise ValueError("unknown model %r (one of %s)" % (name, ", ".join(MODELS))) from None


def check_config(cfg):
    """pi.settings.check_config (every section and key) and the [supervisor] model a known name;
    the supervisor settings. Raises SettingsError."""
    s = settings.check_config(cfg)
    if s.model not in MODELS:
        raise SettingsError("[supervisor] setting model must be one of %s" % ", ".join(MODELS))
    return s


def section_of(name):
    """The TOML section (e.g. 'filter', 'thesis') holding model name's settings."""
    return get(name).section


def settings_for(name, overrides=None):
    """Validated settings of model name; overrides: a dict (one TOML section, or for a model with
    a base section the keys of both, as a log or pi.tune holds them)."""
    m = get(name)
    if m.base is None:
        return section(m.table, overrides, m.section)
    if overrides is not None and not isinstance(overrides, dict):
        raise ValueError("[%s] must be a section (a table of settings)" % m.section)
    own = {row[0] for row in m.table}
    ov = dict(overrides or {})
    section(SECTIONS[m.base], {k: v for k, v in ov.items() if k not in own}, m.base)
    section(m.table, {k: v for k, v in ov.items() if k in own}, m.section)
    return Settings(SECTIONS[m.base] + m.table, ov)


def overrides_of(name, cfg):
    """The settings of model name in a parsed TOML config (dict of sections), as one flat dict."""
    cfg = cfg or {}
    m = get(name)
    out = {}
    for sec in (m.base, m.section):
        if sec is not None and isinstance(cfg.get(sec), dict):
            out.update(cfg[sec])
        elif sec is not None and sec in cfg:
            raise ValueError("[%s] must be a section (a table of settings)" % sec)
    return out if (m.section in cfg or (m.base and m.base in cfg)) else None


def from_config(name, cfg):
    """Validated settings of model name from a parsed TOML config (dict of sections)."""
    return settings_for(name, overrides_of(name, cfg))


def shared_settings(name, log_model, log_settings):
    """The logged settings model name shares with the model that wrote the log (a UKF or PF
    replay of an EKF log runs with the EKF's robot, camera delay and noises); {} if none."""
    if name == log_model or log_model not in BY_NAME:
        return {}
    m, lm = get(name), get(log_model)
    common = ({m.section, m.base} & {lm.section, lm.base}) - {None}
    keys = {row[0] for sec in common for row in SECTIONS[sec]}
    return {k: v for k, v in (log_settings or {}).items() if k in keys}


def make(name, overrides=None):
    """A fresh estimator; raises ValueError for an unknown name or a bad setting."""
    return get(name).build(settings_for(name, overrides))


def settings_dict(s):
    """The plain values of a Settings object, for logs and tuned-parameter files."""
    return {row[0]: getattr(s, row[0]) for row in s._table}
