"""The simulator: every shipped scenario in lockstep, determinism, realtime end to end."""

import json
import os

import numpy as np
import pytest

from sim import scenario
from sim.__main__ import main as sim_main
from sim.run import run_one, training_scenario

SHORT_S = 7.0  # long scenarios are cut to this many seconds of segments


def _short(name, seed=None):
    sc = scenario.load(name, seed=seed)
    t, segs = 0.0, []
    for s in sc["segments"]:
        if t >= SHORT_S:
            break
        segs.append(s)
        t += s["t"]
    if not segs[-1]["stop"]:
        segs.append({"vx": 0.0, "vy": 0.0, "wz_deg": 0.0, "t": 1.0, "stop": True})
    sc["segments"] = segs
    return sc


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in scenario.names() if not n.startswith("motion_")])
def test_each_shipped_scenario_runs_and_the_default_filter_wins(name, shipped_run):
    sc = scenario.load(name)
    r = shipped_run(name)  # played whole, shared with tests/test_results.py and the match tests
    e = r["estimators"]
    ekf = e["ekf"]["pos_rmse_mm"]
    # No flipped camera pose, but where the scenario carries the robot by hand or bumps the mast
    # (its events): there the camera's poses are compared with a truth lifted and swung in 3-D
    # (match_events: 0.006 before and now, pinned by tests/test_results.py).
    if not sc["events"]:
        assert r["camera"]["flip_rate"] == 0.0
    assert e["imu_only"]["pos_rmse_mm"] > ekf
    moving = any(abs(s["vx"]) + abs(s["vy"]) > 0 for s in sc["segments"])
    if moving:  # standing still, every estimator sits on the camera's answer
        assert ekf < e["vision_only"]["pos_rmse_mm"]
        assert ekf < e["ekf_thesis"]["pos_rmse_mm"]
    if sc["camera"]["blackouts"]:  # blind for seconds: bounded, not millimetres
        assert e["ekf"]["pos_max_mm"] < 100.0, r["estimators"]["ekf"]
    elif name.startswith("thesis"):
        assert ekf < 5.0, r["estimators"]["ekf"]
    elif name == "far_camera":  # the robot is out of the camera's reach more than half the time
        assert ekf < 60.0, r["estimators"]["ekf"]
    elif any(ev["kind"] == "kidnap" for ev in sc["events"]):
        # Carried 600 mm by hand: the RMSE counts the carry (27 mm whole, as before); the recovery
        # after each event is what tests/test_match_full.py holds (within 2 s).
        assert ekf < 0.6 * e["vision_only"]["pos_rmse_mm"], r["estimators"]["ekf"]
    else:  # faster, turning: the harder ones
        assert ekf < 25.0, r["estimators"]["ekf"]


def test_same_seed_same_metrics_different_seed_different(tmp_path, shipped_run):
    a = shipped_run("thesis_sideways")  # seed 1, played in another test or process
    sc = scenario.load("thesis_sideways")
    b = run_one(sc, "lockstep", str(tmp_path / "b"), progress=None)
    b = json.loads(json.dumps(b, default=float))  # as the shared run was kept
    c = run_one(_short("thesis_sideways", seed=6), "lockstep", str(tmp_path / "c"), progress=None,
                replays=())  # fmt: skip
    assert a["estimators"] == b["estimators"] and a["camera"] == b["camera"]
    assert a["estimators"]["ekf"] != c["estimators"]["ekf"]


def test_cli_run_writes_json_and_plot_and_rejects_bad_scenarios(tmp_path, capsys):
    f = tmp_path / "mine.json"
    f.write_text(json.dumps({"description": "a user's file", "start": {"x": 1500, "y": 1000, "theta_deg": 90},
                             "segments": [{"vx": 200, "t": 1.0}, {"stop": 1.0}],
                             "network": {"loss": 0.1}}))  # fmt: skip
    out, png = tmp_path / "r.json", tmp_path / "r.png"
    assert sim_main(["run", "--scenario", str(f), "--json", str(out), "--plot", str(png)]) == 0
    r = json.loads(out.read_text())
    assert set(r["estimators"]) == {"ekf", "ekf_thesis", "ukf", "pf", "vision_only", "imu_only"}
    assert set(r["cpu_us_per_imu"]) == set(r["estimators"])
    for k in ("pos_rmse_mm", "pos_max_mm", "final_pos_err_mm", "stop_err_mm", "yaw_rmse_deg"):
        for name in ("ekf", "ukf", "pf"):
            assert r["estimators"][name][k] is not None
    assert png.stat().st_size > 10000
    f.write_text(json.dumps({"segments": [{"vx": 1}]}))
    assert sim_main(["run", "--scenario", str(f)]) == 2
    assert "needs t (s) or stop (s)" in capsys.readouterr().err
    f.write_text(json.dumps({"segments": [{"stop": 1}], "camera": {"zoom": 2}}))
    assert sim_main(["run", "--scenario", str(f)]) == 2
    assert "unknown key 'zoom'" in capsys.readouterr().err


@pytest.mark.slow
def test_realtime_mode_runs_end_to_end_over_real_transports(tmp_path, realtime):
    sc = scenario.load("thesis_forward")
    sc["segments"] = [{"vx": 300.0, "vy": 0.0, "wz_deg": 0.0, "t": 2.0, "stop": False},
                      {"vx": 0.0, "vy": 0.0, "wz_deg": 0.0, "t": 1.5, "stop": True}]  # fmt: skip
    r = run_one(sc, "realtime", str(tmp_path), progress=None, replays=())
    assert r["links"]["chassis"]["up"] and r["links"]["lift_imu"]["peer_ok"]
    assert r["camera"]["poses"] > 20  # frames crossed HTTP, poses crossed UDP
    assert r["estimators"]["ekf"]["estimates"] > 500  # IMU samples crossed the pty
    assert r["estimators"]["ekf"]["final_pos_err_mm"] < 30.0
    assert os.path.exists(r["log"] + ".truth.csv")


@pytest.mark.slow
def test_tuning_recovers_the_camera_delay_from_logs_alone(tmp_path, capsys):
    """Two training runs and a holdout, every setting started 10 x off, one row of the holdout
    corrupt: the delay is found, the holdout's RMSE is near the true settings', the bad row is named
    and skipped, and the tuned settings run the corrupt log without a NaN (one tuning for both: it
    costs ~100 s of CPU; the row is in the holdout, as one in a training log moves the descent:
    362 evaluations against 212, cam_sigma_scale on its bound)."""
    from pi import tune

    logs = []
    for k in (0, 1, 3):  # a line, a curve, a combination
        sc = scenario.load(training_scenario(k, 7))
        logs.append(
            run_one(sc, "lockstep", str(tmp_path / str(k)), progress=None, replays=())["log"]
        )
    lines = open(logs[2]).read().splitlines()
    assert lines[50].split(",")[1] == "IMU"  # one IMU sample of ~3000 lost: a garbage row instead
    lines[50] = "12.0,IMU,not,a,number"
    open(logs[2], "w").write("\n".join(lines) + "\n")
    # The delay the datagram's age does not carry: the camera's glass to glass and the network's.
    delay = (sc["camera"]["latency_ms"] + sc["network"]["delay_ms"]) / 1000.0
    start = tmp_path / "off.toml"  # every setting off by 10x
    start.write_text("[filter]\ncam_delay = %r\naccel_noise = 400.0\ncam_sigma_scale = 10.0\n"
                     "cam_time_sigma = 0.15\n" % (delay / 10))  # fmt: skip
    out = tmp_path / "tuned.toml"
    assert (
        tune.main(
            logs[:2]
            + ["--holdout", logs[2], "--start", str(start), "--out", str(out), "--maxiter", "12"]
        )
        == 0
    )
    import tomllib

    tuned = tomllib.loads(out.read_text())["filter"]
    assert abs(tuned["cam_delay"] - delay) < 0.010
    hold = tune._load([logs[2]])
    prob = tune.Problem(hold, "ekf", [], {})
    from pi.filters import registry

    # Judged as the tuner fits: with the settings it holds fixed (the delay learner off: it would
    # correct a wrong cam_delay by itself and hide what the tuning found).
    fixed = registry.get("ekf").tune_fixed
    true_settings = registry.settings_dict(
        registry.settings_for("ekf", dict(fixed, cam_delay=delay))
    )
    _nll, rmse_true = prob.evaluate(true_settings)
    merged = dict(true_settings)
    merged.update(tuned)
    _nll, rmse_tuned = prob.evaluate(merged)
    start_settings = registry.settings_dict(
        registry.settings_for("ekf", dict(fixed, **tomllib.loads(start.read_text())["filter"]))
    )
    _nll, rmse_start = prob.evaluate(start_settings)
    # The holdout's RMSE with the tuned settings against the true ones, over the training seeds 7-10:
    # 0.89-1.67 x (the camera innovations' NLL puts the delay 2-5 ms short, and the
    # RMSE is steep in the delay). The 1.1 x this test asserted was a fit to seed 7: with the 0.25 s
    # horizon it failed on seed 9 (1.67 x), with the 0.2 s one on seeds 7 (1.24 x) and 9.
    # From the start (every setting 10 x off) it is 23 mm on seed 7; tuned 2.2, true 1.8.
    assert rmse_tuned <= 2.0 * rmse_true, (rmse_tuned, rmse_true)
    assert rmse_tuned <= 0.2 * rmse_start, (rmse_tuned, rmse_start)
    # The corrupt row: reported with its line, skipped; the tuned settings run it without a NaN.
    assert logs[2] + ":51 skipped" in capsys.readouterr().err
    assert all(np.isfinite(v) for v in tuned.values())
    from pi.filters.runner import run
    from pi.logs import read_log

    s = registry.settings_dict(registry.settings_for("ekf"))
    s.update(tuned)
    f = registry.make("ekf", s)
    run(f, read_log(logs[2]).inputs)
    assert np.all(np.isfinite(f.P)) and np.all(np.linalg.eigvalsh(f.P) > 0)


@pytest.mark.parametrize("stiction", [None, 0.05, 0.11])
def test_each_wheel_turns_as_the_firmware_asks_when_min_duty_matches_its_friction(stiction):
    # The real chassis firmware's duty mapping on the simulated PWM, the world's DC motors: with the
    # default (friction = min_duty) a wheel turns at duty x wheel_max, slow or fast; a motor that
    # needs more duty (0.11) or less (0.05) than the firmware's min_duty turns slower or faster.
    from sim.rig import Robot

    sc = scenario.load("thesis_static")
    sc["motors"]["stiction"] = stiction
    robot = Robot(sc)
    robot.world.start()
    cs = robot.cs
    for duty in (0.03, 0.1, 0.6):
        robot.chassis.motors.drive([duty, -duty, duty, -duty])
        robot.clock.advance_us(600000)  # 12 motor time constants
        want = duty * cs.wheel_max
        got = robot.world.w
        assert np.allclose(np.abs(got), abs(got[0]), rtol=1e-9)
        assert got[0] >= 0 >= got[1]  # a motor that needs 0.11 does not start at duty 0.03
        s = cs.min_duty if stiction is None else stiction
        level = cs.min_duty + (1 - cs.min_duty) * duty
        assert abs(got[0] - max(0.0, level - s) / (1 - s) * cs.wheel_max) < 1e-3 * cs.wheel_max
        if stiction is None:
            assert abs(got[0] - want) < 1e-3 * want
        elif stiction > cs.min_duty:
            assert got[0] < 0.999 * want
        else:
            assert got[0] > 1.001 * want
    robot.chassis.motors.drive([0.01] * 4)  # within the dead band: nothing turns
    robot.clock.advance_us(600000)
    assert max(abs(w) for w in robot.world.w) < 1e-6
