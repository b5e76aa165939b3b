"""Event log and replay: bit-for-bit reproduction, corrupt rows reported by line (CPython)."""

import numpy as np
import pytest

from pi import replay
from pi.filters import registry
from pi.filters.runner import UnknownKind, run
from pi.logs import read_log
from pi.logs.eventlog import EventLog
from sim.trajectory import Segment, events, generate

PATH = [Segment(t=0.5), Segment(300, 100, 0.5, 2.0), Segment(t=1.0)]


def _logged_run(tmp_path, model):
    d = generate(PATH, seed=21)
    filt = registry.make(model)
    path = tmp_path / ("%s.csv" % model)
    log = EventLog(str(path), model, registry.settings_dict(filt.s))
    est = run(filt, events(d), log=log)
    log.close()
    return path, est


def test_replay_reproduces_the_logged_estimates_bit_for_bit(tmp_path):
    for model in ("ekf", "ekf_thesis", "ukf", "pf"):
        path, est = _logged_run(tmp_path, model)
        log = read_log(str(path))
        assert not log.problems and log.model == model
        again = replay.replay(log)
        assert np.array_equal(again, np.asarray(log.estimates))
        assert np.array_equal(again, est)
        assert replay.main([str(path)]) == 0


def test_another_model_replays_a_log_with_the_settings_it_shares_with_the_logs_model(tmp_path):
    d = generate(PATH, seed=21)
    path = tmp_path / "ekf.csv"
    filt = registry.make("ekf", {"cam_delay": 0.15, "imu_x": 100.0})
    log = EventLog(str(path), "ekf", registry.settings_dict(filt.s))
    run(filt, events(d), log=log)
    log.close()
    log = read_log(str(path))
    for name in ("ukf", "pf"):  # [filter] is theirs too: the EKF's robot and delay carry over
        shared = registry.shared_settings(name, "ekf", log.settings)
        assert shared["cam_delay"] == 0.15 and shared["imu_x"] == 100.0
        assert np.array_equal(
            replay.replay(log, name), run(registry.make(name, shared), log.inputs)
        )
    assert registry.shared_settings("ekf_thesis", "ekf", log.settings) == {}


def test_replay_with_other_settings_differs_and_says_so(tmp_path, capsys):
    path, _est = _logged_run(tmp_path, "ekf")
    cfg = tmp_path / "c.toml"
    cfg.write_text("[filter]\ngate = 3.0\naccel_noise = 400.0\n")
    assert replay.main([str(path), "--config", str(cfg)]) == 0
    out = capsys.readouterr().out
    assert "largest difference" in out and "difference from the log: 0\n" not in out


def test_corrupt_rows_are_reported_with_their_line_and_the_rest_is_used(tmp_path, capsys):
    path, _est = _logged_run(tmp_path, "ekf")
    lines = path.read_text().splitlines()
    lines[10] = "garbage,row"
    lines[20] = lines[20].split(",")[0] + ",IMU,nan,0.0,0.1"
    path.write_text("\n".join(lines) + "\n")
    log = read_log(str(path))
    assert [n for n, _why in log.problems] == [11, 21]
    assert len(log.inputs) > 1000
    assert replay.main([str(path)]) in (0, 1)
    err = capsys.readouterr().err
    assert ":11 skipped" in err and ":21 skipped" in err


def test_a_missing_log_is_a_clear_error(tmp_path, capsys):
    assert replay.main([str(tmp_path / "nope.csv")]) == 2
    assert "cannot read" in capsys.readouterr().err


def test_old_logs_with_gps_rows_replay_the_same(tmp_path):
    path, est = _logged_run(tmp_path, "ekf")
    text = path.read_text()
    assert ",CAMERA," in text and ",GPS," not in text
    old = tmp_path / "old.csv"
    old.write_text(text.replace(",CAMERA,", ",GPS,"))  # the camera pose's name before one name
    new_log, old_log = read_log(str(path)), read_log(str(old))
    assert not old_log.problems and old_log.inputs == new_log.inputs
    assert sum(1 for _t, k, _r in old_log.inputs if k == "camera") > 10
    assert np.array_equal(replay.replay(old_log), est)


def test_the_runner_refuses_an_unknown_input_kind():
    d = generate(PATH, seed=21)
    stream = events(d)
    cam = next(e for e in stream if e[1] == "camera")
    bad = [(cam[0], "cam", cam[2])]  # the camera pose's old runner name: not guessed any more
    filt = registry.make("ekf")
    with pytest.raises(UnknownKind, match="cam"):
        run(filt, bad)
    refused = {}
    clean = run(registry.make("ekf"), stream, refused=refused)
    mixed = run(registry.make("ekf"), stream[:500] + bad * 3 + stream[500:], refused=refused)
    assert refused == {"cam": 3}
    assert np.array_equal(clean, mixed)  # the refused rows changed nothing


def test_a_log_cut_between_an_imu_row_and_its_estimate_replays_to_the_last_step(tmp_path, capsys):
    path, _est = _logged_run(tmp_path, "ekf")
    lines = path.read_text().splitlines(True)
    imu = [i for i, ln in enumerate(lines) if ",IMU," in ln and ",EKF," in lines[i + 1]]
    path.write_text("".join(lines[: imu[-5] + 1]))  # killed after writing an IMU row
    assert replay.main([str(path)]) == 0
    out = capsys.readouterr().out
    assert "last complete step" in out and "difference from the log: 0\n" in out
    path.write_text("".join(lines[: imu[-5] + 1]) + lines[imu[-5] + 1][:9])  # ... mid-row
    assert replay.main([str(path)]) == 0
    assert "the log was cut here" in capsys.readouterr().err
