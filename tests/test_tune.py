"""pi.tune on the thesis model: its camera-innovation likelihood is fitted (CPython, short logs)."""

import tomllib

import numpy as np
import pytest

from pi import tune
from pi.filters import registry
from pi.filters.runner import run
from pi.logs.eventlog import EventLog
from sim.trajectory import Segment, events, generate

PATH = [Segment(t=0.5), Segment(300, 100, 0.5, 2.0), Segment(0, -250, 0, 1.5), Segment(t=0.5)]


def _log(tmp_path, seed):
    filt = registry.make("ekf")
    path = tmp_path / ("run%d.csv" % seed)
    log = EventLog(str(path), "ekf", registry.settings_dict(filt.s))
    run(filt, events(generate(PATH, seed=seed)), log=log)
    log.close()
    return str(path)


def test_the_thesis_model_has_a_likelihood():
    f = registry.make("ekf_thesis")
    run(f, events(generate(PATH, seed=3)))
    assert f.nll_count > 50 and np.isfinite(f.nll)


def test_tuning_the_thesis_model_changes_q_r_and_lowers_its_loss(tmp_path):
    logs = [_log(tmp_path, 3), _log(tmp_path, 4)]
    out = tmp_path / "thesis.toml"
    png = tmp_path / "loss.png"
    argv = logs + ["--model", "ekf_thesis", "--out", str(out), "--maxiter", "6", "--plot", str(png)]
    assert tune.main(argv) == 0
    assert png.stat().st_size > 1000
    tuned = tomllib.loads(out.read_text())["thesis"]
    default = registry.settings_dict(registry.settings_for("ekf_thesis"))
    assert set(tuned) == set(registry.get("ekf_thesis").tune_default)
    assert any(abs(tuned[k] / default[k] - 1.0) > 0.05 for k in tuned), tuned
    prob = tune.Problem(tune._load(logs), "ekf_thesis", [], default)
    before, _ = prob.evaluate(default)
    after, _ = prob.evaluate(dict(default, **tuned))
    assert np.isfinite(before) and after < before - 0.1, (before, after)


def test_a_model_without_a_likelihood_is_refused(tmp_path, capsys):
    log = _log(tmp_path, 5)
    with pytest.raises(SystemExit) as e:
        tune.main([log, "--model", "vision_only", "--out", str(tmp_path / "x.toml")])
    assert e.value.code == 2 and "invalid choice" in capsys.readouterr().err
