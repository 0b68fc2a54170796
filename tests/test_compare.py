"""bench/compare_ppo.py and bench/dimension_sweep.py at tiny budgets.

The PPO comparison is skipped when the compare extra (stable-baselines3, torch,
matplotlib) is missing; the message for a missing extra is tested either way.
"""
import csv
import importlib.util
import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def load_bench(name):
    spec = importlib.util.spec_from_file_location(name, os.path.join(ROOT, "bench", f"{name}.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_missing_compare_extra_is_one_line():
    # Hide stable_baselines3 even where it is installed.
    code = ("import sys, runpy; sys.modules['stable_baselines3'] = None; "
            f"sys.argv = ['compare_ppo.py', '--env', 'InvertedPendulum-v4', '--steps', '100', "
            f"'--out', 'unused']; runpy.run_path({os.path.join(ROOT, 'bench', 'compare_ppo.py')!r},"
            f" run_name='__main__')")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       cwd=ROOT)
    assert p.returncode == 1
    assert "Traceback" not in p.stderr
    # The line names every missing module (torch and matplotlib too where they are absent).
    last = p.stderr.strip().splitlines()[-1]
    assert last.startswith("compare_ppo needs ") and "stable_baselines3" in last
    assert last.endswith(': pip install "hdpg[compare]"')
    assert not os.path.exists(os.path.join(ROOT, "unused"))


def test_value_at_equal_wall_clock():
    cmp = load_bench("compare_ppo")
    curve = [dict(wall_s=1.0, mean_return_100=10.0), dict(wall_s=2.0, mean_return_100=20.0)]
    assert cmp.value_at(curve, "wall_s", 0.5) != cmp.value_at(curve, "wall_s", 0.5)  # nan
    assert cmp.value_at(curve, "wall_s", 1.5) == 10.0
    assert cmp.value_at(curve, "wall_s", 2.0) == 20.0


def test_compare_ppo_tiny(tmp_path):
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("matplotlib")
    cmp = load_bench("compare_ppo")
    out = str(tmp_path / "cmp")
    env = "InvertedPendulum-v4"
    assert cmp.main(["--env", env, "--steps", "6000", "--seed", "0", "--dim", "64",
                     "--out", out]) == 0
    for name in ("summary.csv", "summary.md", "results.json", "curves_steps.png",
                 "curves_wall.png", "update_cost.png", f"{env}-s0-hdpg.csv", f"{env}-s0-ppo.csv"):
        assert os.path.getsize(os.path.join(out, name)) > 0, name
    rows = {r["method"]: r for r in read_csv(os.path.join(out, "summary.csv"))}
    assert set(rows) == {"hdpg", "ppo"}
    for m, r in rows.items():
        assert int(r["steps"]) == 6000, m
        assert float(r["final_mean_return_100"]) > 0, m        # pendulum returns are positive
        assert int(r["episodes"]) > 10, m
        for k in ("actor_s_per_batch", "critic_s_per_batch", "update_s_per_batch", "wall_s",
                  "steps_per_s"):
            assert float(r[k]) > 0, (m, k)
        # equal wall-clock = the shorter run's wall time
        assert float(r["equal_wall_s"]) == pytest.approx(
            min(float(x["wall_s"]) for x in rows.values()), rel=1e-5)
    # PPO's actor/critic split (replay) is of the order of its measured combined update
    p = rows["ppo"]
    split = float(p["actor_s_per_batch"]) + float(p["critic_s_per_batch"])
    assert 0.2 < split / float(p["update_s_per_batch"]) < 5.0, (split, p)  # shared machine
    for m in ("hdpg", "ppo"):
        curve = read_csv(os.path.join(out, f"{env}-s0-{m}.csv"))
        assert [int(c["env_steps"]) for c in curve] == [3000, 6000], m
        walls = [float(c["wall_s"]) for c in curve]
        assert walls == sorted(walls) and walls[-1] == pytest.approx(float(rows[m]["wall_s"]))
    md = open(os.path.join(out, "summary.md")).read()
    assert "HDPG D=64" in md and "SB3 PPO +VecNormalize" in md
    results = json.load(open(os.path.join(out, "results.json")))
    assert {r["method"] for r in results} == {"hdpg", "ppo"}
    # --only hdpg reuses PPO's curve from the folder
    assert cmp.main(["--env", env, "--steps", "3000", "--dim", "64", "--only", "hdpg",
                     "--out", out]) == 0
    rows2 = {r["method"]: r for r in read_csv(os.path.join(out, "summary.csv"))}
    assert rows2["hdpg"]["steps"] == "3000" and rows2["ppo"]["steps"] == "6000"


def test_dimension_sweep_tiny(tmp_path):
    dim = load_bench("dimension_sweep")
    out = str(tmp_path / "dim")
    assert dim.main(["--env", "InvertedPendulum-v4", "--dims", "16", "48", "--seeds", "0", "1",
                     "--steps", "1000", "--out", out]) == 0
    rows = read_csv(os.path.join(out, "dimension.csv"))
    assert [int(r["dim"]) for r in rows] == [16, 48]
    for r in rows:
        assert int(r["seeds"]) == 2 and int(r["steps"]) == 1000
        assert float(r["mean_return_100"]) > 0 and float(r["wall_s"]) > 0
        assert float(r["std_return_100"]) >= 0
    assert len(os.listdir(os.path.join(out, "trials"))) == 4 + 2  # 4 trials, sweep.json, summary
    assert "| 48 | 2 | 1000 |" in open(os.path.join(out, "dimension.md")).read()
    # rerun: resumes, nothing trained again, same table
    assert dim.main(["--env", "InvertedPendulum-v4", "--dims", "16", "48", "--seeds", "0", "1",
                     "--steps", "1000", "--out", out]) == 0
    assert read_csv(os.path.join(out, "dimension.csv")) == rows
