"""The study's pieces: bootstrap medians and gains, the plateau rule, the recipe's reward scale and schedule,
the grid, and a tiny study killed mid-way and re-run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


# -- stats -------------------------------------------------------------------------------------
def test_median_gain_by_hand():
    from corl_warp.study.stats import median_gain

    assert median_gain(np.array([1.0, 2.0, 3.0]), np.array([0.5, 1.5, 9.0])) == pytest.approx(25.0)  # (2 - 1.5) / 2
    assert median_gain(np.array([]), np.array([1.0])) is None


def test_bootstrap_separates_a_real_difference_and_not_a_null_one():
    from corl_warp.study.stats import bootstrap_median, bootstrap_median_gain, resample

    rng = np.random.default_rng(0)
    # 3 seeds x 5 runs x 3 segments; arm b 40% lower than arm a
    a = [[list(1.0 + 0.05 * rng.standard_normal(3)) for _ in range(5)] for _ in range(3)]
    b = [[list(0.6 + 0.05 * rng.standard_normal(3)) for _ in range(5)] for _ in range(3)]
    same = [[list(1.0 + 0.05 * rng.standard_normal(3)) for _ in range(5)] for _ in range(3)]
    g = bootstrap_median_gain(a, b)
    assert g.significant and g.low < 40.0 < g.high and g.value == pytest.approx(40.0, abs=5.0)
    n = bootstrap_median_gain(a, same)
    assert not n.significant and n.low < 0 < n.high
    # one seed, one run: every replicate is the data itself -> a degenerate interval at the median
    one = bootstrap_median([[[1.0, 2.0, 7.0]]])
    assert one.value == one.low == one.high == 2.0
    # a replicate draws whole seeds and whole runs: its size is the data's when runs are equal in size
    assert len(resample(a, np.random.default_rng(1))) == 45


# -- plateau rule and recipe -----------------------------------------------------------------------
def test_plateau_rule():
    from corl_warp.study.plateau import plateaued
    from corl_warp.study.recipe import Plateau

    p = Plateau(patience=3, min_gain=0.01)
    assert not plateaued([0.5, 0.6, 0.7], p)  # too few
    assert not plateaued([0.5, 0.6, 0.7, 0.9], p)  # still rising
    assert plateaued([0.9, 0.85, 0.9, 0.905], p)  # 3 validations without +1 point over 0.9
    assert not plateaued([0.9, 0.85, 0.9, 0.92], p)
    assert plateaued([0.5, 1.0, 1.0], p)  # two perfect validations in a row


def test_reward_scale_puts_every_reward_at_the_main_jobs_peak():
    """max_reward is the reward's value at the goal, at rest, without thrust (every term at its peak; the
    survey reward's negative terms at 0), checked against the numpy reference reward."""
    from corl_warp.study.recipe import REFERENCE_MAX_REWARD, max_reward, reward_overrides
    from corl_warp.train.rewards import reward_numpy, reward_spec

    q = np.array([[0.0, 0.0, 0.0, 1.0]])
    z = np.zeros((1, 3))
    for name in ("conservative", "balanced", "aggressive", "survey"):
        spec = reward_spec(name, reward_overrides(name))
        peak = float(reward_numpy(spec, z, q, q, z, z, np.zeros((1, 6)))[0])
        assert max_reward(spec) == pytest.approx(peak)
    assert max_reward(reward_spec("balanced", reward_overrides("balanced"))) == pytest.approx(REFERENCE_MAX_REWARD)
    assert max_reward(reward_spec("survey")) == pytest.approx(27.0)


def test_train_config_of_a_cell():
    from corl_warp.study.recipe import CPU_RECIPE, train_config
    from corl_warp.train.config import MAIN_JOB_SHAPING

    cfg = train_config("assets/models/box.toml", "survey", 2, CPU_RECIPE, "/tmp/x", "cpu", payload_range=True)
    assert cfg.env.reward == "survey" and cfg.env.reward_overrides == "lambda_pw=5.0,pw_scale=4.0"
    assert cfg.env.reward_scale == pytest.approx(3 / 32)  # the paper's 27 per step plus the wide term's 5
    assert (cfg.env.dr_volume_frac, cfg.env.dr_cob_radius) == (0.02, 0.02) and cfg.env.seed == 2
    assert (cfg.env.success_pos, cfg.env.success_ori_deg) == (0.5, 180.0)
    tank = train_config("assets/models/box.toml", "balanced", 0, CPU_RECIPE, "/tmp/x", "cpu")
    assert tank.env.reward_overrides == MAIN_JOB_SHAPING and tank.env.reward_scale == pytest.approx(1.0)
    assert (tank.env.dr_volume_frac, tank.env.dr_cob_radius) == (0.01, 0.01)
    assert (tank.policy.std_anneal_start, tank.policy.std_anneal_end) == (0.5, 1.0)  # the main job's schedule
    assert tank.iterations == 700 and tank.ppo.desired_kl == 0.02 and tank.save_interval == 50
    # validated: from 75% of the plan on, every 50 iterations on a grid through the plan's last one, and the
    # last one allowed
    its = [it for it in range(CPU_RECIPE.max_iterations + 100) if CPU_RECIPE.validates(it)]
    assert its == list(range(549, 1100, 50))
    assert its[:4] == [549, 599, 649, 699] and its[-1] == 1099


# -- the grid ----------------------------------------------------------------------------------------
def test_grid_cells_and_the_best_tank_reward():
    from corl_warp.study.grid import StudySettings, best_tank_reward, payload_cells, study_cells

    full = study_cells(StudySettings(out="x"))
    assert len(full) == (9 + 3) * 3 and len({c.name for c in full}) == len(full)
    quick = study_cells(StudySettings(out="x", quick=True))
    assert [c.name for c in quick] == ["tank-box-balanced-s0", "tank-linear-balanced-s0", "tank-sdm-balanced-s0"]

    def res(drag, reward, seed, reached, err):
        return {"cell": {"group": "tank", "drag": drag, "reward": reward, "seed": seed}, "status": "done",
                "mission": {"summary": {"waypoints_reached": reached, "median_mean_cross_track_m": err}}}

    results = [res("box", "balanced", 0, 3, 0.2), res("box", "balanced", 1, 2, 0.2), res("box", "aggressive", 0, 5, 0.3),
               res("box", "conservative", 0, 5, 0.1), res("sdm", "balanced", 0, 1, 0.1)]
    assert best_tank_reward(results, "box") == "conservative"  # 5 reached ties aggressive; lower error
    assert best_tank_reward(results, "sdm") == "balanced" and best_tank_reward(results, "linear") is None
    cells = payload_cells(StudySettings(out="x", seeds=2), results)
    assert [c.name for c in cells] == ["payload-box-conservative-s0", "payload-box-conservative-s1",
                                       "payload-sdm-balanced-s0", "payload-sdm-balanced-s1"]


def test_markdown_report_to_html():
    from corl_warp.study.report import markdown_to_html

    page = markdown_to_html("# T\n\ntext **b**\n\n| a | b |\n|---|---|\n| 1 | 2 |\n\n- x\n\n![f](figures/p.png)\n", "t")
    assert "<h1>T</h1>" in page and "<b>b</b>" in page and "<th>a</th>" in page and "<td>2</td>" in page
    assert "<li>x</li>" in page and 'src="figures/p.png"' in page


# -- kill and re-run ----------------------------------------------------------------------------------
TINY = ["--device", "cpu", "study", "--quick", "--only", "box,linear", "--envs", "16", "--iterations", "12",
        "--validate-every", "4", "--episodes", "4", "--runs", "1", "--timeout", "0.5"]


def _study(out: Path, **kw):
    env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "corl_warp.cli", *TINY, "--out", str(out)], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kw)


def test_a_killed_study_finishes_only_what_was_left(tmp_path):
    """A tiny quick study (two cells) is killed (SIGKILL) once its first cell is done and the second has a
    checkpoint; the same command then skips the first cell and resumes the second from that checkpoint."""
    from corl_warp.study.plateau import latest_checkpoint

    out = tmp_path / "study"
    first = out / "cells" / "tank-box-balanced-s0"
    second = out / "cells" / "tank-linear-balanced-s0"
    proc = _study(out, start_new_session=True)
    deadline = time.time() + 1500
    ckpt = None
    try:
        while time.time() < deadline and proc.poll() is None:
            if (first / "result.json").is_file():
                ckpt, it = latest_checkpoint(second / "train")
                if ckpt is not None and it >= 4:
                    break
            time.sleep(0.2)
        assert proc.poll() is None, proc.stdout.read()
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert ckpt is not None and not (second / "result.json").exists()
    done_before = (first / "result.json").read_text()
    mtime = (first / "result.json").stat().st_mtime_ns

    rerun = _study(out)
    log, _ = rerun.communicate(timeout=1500)
    assert rerun.returncode == 0, log
    assert "tank-box-balanced-s0 skipped (done before)" in log
    assert (first / "result.json").read_text() == done_before and (first / "result.json").stat().st_mtime_ns == mtime
    cell_log = (second / "cell.log").read_text()
    assert f"resumed from {ckpt}" in cell_log
    after = cell_log.split(f"resumed from {ckpt}")[1]
    assert "it 1/" not in after  # not trained again from the start
    result = json.loads((second / "result.json").read_text())
    # planned 12, most 18 (1.5 x); validated at 11 (the plan's end), then, with no plateau after one
    # validation, at 15 and at 17 (the last allowed)
    assert result["status"] == "done" and [v["it"] for v in result["validations"]] == [11, 15, 17]
    assert result["plateau"]["iterations_run"] == 18 and result["plateau"]["stopped_by"] == "budget"
    assert (out / "report.md").is_file() and (out / "report.html").is_file()
    assert "tank-linear-balanced-s0" in (out / "report.md").read_text()


def test_cells_run_in_spawned_processes_and_a_failing_cell_does_not_stop_the_others(tmp_path, capsys):
    """run_cells with 2 jobs (spawned workers): a finished cell is skipped, a cell whose model does not load
    fails with its error reported, and every cell gets its result; the same with 1 job, in process."""
    from dataclasses import asdict

    from corl_warp.study.grid import Cell, StudySettings, run_cells

    bad = tmp_path / "broken.toml"
    bad.write_text("vehicle = 3\n")
    settings = StudySettings(out=str(tmp_path / "s"), quick=True, models={"box": "assets/models/box.toml",
                                                                         "broken": str(bad)})
    done = Cell("tank", "box", "balanced", 0)
    cdir = tmp_path / "s" / "cells" / done.name
    cdir.mkdir(parents=True)
    marker = {"cell": asdict(done), "name": done.name, "status": "done", "eval_own": {"success_rate": 1.0},
              "mission": {"summary": {"waypoints_reached": 3, "reported_segments": 3}}}
    (cdir / "result.json").write_text(json.dumps(marker))
    cells = [done, Cell("tank", "broken", "balanced", 0)]
    for jobs in (2, 1):
        lines = []
        res = run_cells(cells, settings, jobs, say=lines.append)
        assert [r["name"] for r in res] == [c.name for c in cells]
        assert res[0]["status"] == "done" and res[0]["skipped"]
        assert res[1]["status"] == "failed" and "broken.toml" in res[1]["error"]
        assert (tmp_path / "s" / "cells" / cells[1].name / "error.txt").is_file()
        assert any("skipped (done before)" in m for m in lines) and any("failed" in m for m in lines)


def test_plant_file_is_the_documented_plant():
    """The shipped plant: hull_drag without its own potential-flow share, Lamb's added mass of the hull's
    inscribed ellipsoid (the one hull_drag uses), a 0.1 s thruster lag and a 0.05 m/s current."""
    from corl_warp.assets import PLANT_MODEL
    from corl_warp.effects.hull_drag import ellipsoid_added_mass
    from corl_warp.model import load_model

    plant = load_model(PLANT_MODEL)
    assert plant.effect_names == ["buoyancy", "hull_drag", "added_mass", "thruster_lag", "current"]
    v = plant.vehicle
    ext = v.hull_vertices.max(0) - v.hull_vertices.min(0)
    lamb = ellipsoid_added_mass(*(ext / 2), v.water_density)
    np.testing.assert_allclose(plant.effect("added_mass").values["m_a"].reshape(-1), lamb, rtol=5e-3)
    assert float(plant.effect("hull_drag").values["k_pot"].reshape(-1)[0]) == 0.0
    assert float(plant.effect("thruster_lag").values["tau_lag"].reshape(-1)[0]) == pytest.approx(0.1)
    assert np.linalg.norm(plant.effect("current").values["v_c"].reshape(-1)) == pytest.approx(0.05)


def test_report_names_the_cells_that_did_not_learn(tmp_path):
    """write_report lists every done cell whose own-model held-out success is below NOT_LEARNED, and no other."""
    from corl_warp.study.report import NOT_LEARNED, write_report

    def result(drag, seed, success):
        ev = {"success_rate": success, "successes": int(500 * success), "episodes": 500, "return_mean": 1.0,
              "final_pos_err_median_m": 0.1}
        return {"cell": {"group": "tank", "drag": drag, "reward": "balanced", "seed": seed, "payload": False},
                "name": f"tank-{drag}-balanced-s{seed}", "status": "done",
                "plateau": {"iterations_run": 700, "planned": 700, "budget": 1000, "best_success": success,
                            "best_iteration": 699, "stopped_by": "plateau", "plateau": True},
                "eval_own": ev, "eval_own_nominal": ev, "eval_own_payload": None, "eval_plant": ev,
                "mission": {"summary": {"waypoints_reached": 0, "reported_segments": 3}}}

    cells = [result("box", 0, 0.0), result("box", 1, 0.98), result("sdm", 0, NOT_LEARNED),
             result("sdm", 1, NOT_LEARNED - 0.002)]
    write_report(tmp_path, cells, {"device": "cpu", "jobs": 1, "plant": "plant.toml", "models": {}})
    md = (tmp_path / "report.md").read_text()
    line = next(ln for ln in md.splitlines() if ln.startswith("**Did not learn**"))
    assert line.split(": ", 1)[1].startswith("tank-box-balanced-s0, tank-sdm-balanced-s1.")
    for name in ("tank-box-balanced-s1", "tank-sdm-balanced-s0"):
        assert name not in line
    write_report(tmp_path, cells[1:3], {"device": "cpu", "jobs": 1, "plant": "plant.toml", "models": {}})
    assert "Did not learn" not in (tmp_path / "report.md").read_text()


def test_default_cells_at_once(monkeypatch):
    """--jobs unset: one cell at a time on the CPU, CELLS_PER_GPU per GPU on CUDA (all visible GPUs unless one is
    pinned); --jobs given: that number, and below 1 refused."""
    from corl_warp.errors import InputError
    from corl_warp.study import grid

    monkeypatch.setattr(grid, "_gpu_count", lambda device: 3)
    assert grid._jobs(grid.StudySettings(out="x"), "cpu") == 1
    assert grid._jobs(grid.StudySettings(out="x", device="cuda"), "cuda:0") == 3 * grid.CELLS_PER_GPU == 24
    assert grid._jobs(grid.StudySettings(out="x", device="cuda:1"), "cuda:1") == 8
    assert grid._jobs(grid.StudySettings(out="x", jobs=2, device="cuda"), "cuda:0") == 2
    with pytest.raises(InputError, match="--jobs"):
        grid._jobs(grid.StudySettings(out="x", jobs=0), "cpu")
