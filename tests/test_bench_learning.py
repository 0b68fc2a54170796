"""bench/learning.py: the statistics over seeds on known numbers, --summarise on a
fabricated output folder, and a tiny run end to end (two seeds as processes, resumed)."""
import csv
import importlib.util
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

from hdpg.callbacks import PROGRESS_COLUMNS

SCRIPT = os.path.join(os.path.dirname(__file__), "..", "bench", "learning.py")
spec = importlib.util.spec_from_file_location("bench_learning", SCRIPT)
learning = importlib.util.module_from_spec(spec)
spec.loader.exec_module(learning)


def test_iqm_of_known_numbers_and_its_interval():
    iqm, lo, hi = learning.iqm_ci([1, 2, 3, 4, 100])
    assert iqm == 3.0  # int(0.25 * 5) = 1 trimmed from each end: mean of 2, 3, 4
    assert lo <= 3.0 <= hi and lo >= 1 and hi <= 100
    assert learning.iqm_ci([1, 2, 3, 4, 100]) == (iqm, lo, hi)  # a fixed generator
    assert learning.iqm_ci([4, 1, 100, 3, 2]) == (iqm, lo, hi)  # order does not matter
    assert learning.iqm_ci([1.0, 2.0])[0] == 1.5  # nothing trimmed from 2 (or 3) seeds
    one = learning.iqm_ci([7.0])
    assert one[0] == 7.0 and math.isnan(one[1]) and math.isnan(one[2])
    assert learning.iqm_ci([5.0, 5.0, 5.0]) == (5.0, 5.0, 5.0)


def progress_rows(curve, evals=None):
    """progress.csv rows: (env_steps, mean_return_100, episodes), eval_return at some steps."""
    rows = []
    for steps, mean, episodes in curve:
        row = {k: "" for k in PROGRESS_COLUMNS}
        row.update(env_steps=steps, wall_s=steps / 1000, mean_return_100=mean, episodes=episodes,
                   sigma=0.5)
        if evals and steps in evals:
            row.update(eval_return=evals[steps], eval_std=1.0, eval_falls=0, eval_length=1000)
        rows.append(row)
    return rows


def fabricate(out, finals, peaks, eval_means, falls):
    os.makedirs(out)
    with open(os.path.join(out, "bench.json"), "w") as f:
        json.dump(dict(env="Toy-v0", dim=64, steps=3000, preset="default", overrides={},
                       eval_episodes=10, eval_every=2000, report=[], command=["x"]), f)
    for seed, (final, peak, ev, fell) in enumerate(zip(finals, peaks, eval_means, falls)):
        d = os.path.join(out, f"seed-{seed}")
        os.makedirs(d)
        curve = [(1000, peak / 2, 50), (2000, peak, 120), (3000, final, 200)]
        with open(os.path.join(d, "progress.csv"), "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=PROGRESS_COLUMNS)
            w.writeheader()
            w.writerows(progress_rows(curve, {2000: peak + 1}))
        lengths = [500] * fell + [1000] * (10 - fell)
        with open(os.path.join(d, "run.json"), "w") as f:
            json.dump(dict(env="Toy-v0", dim=64, seed=seed, steps=3000, precision="float32",
                           wall_s=3.0, eval=dict(episodes=10, seed=100, mean_return=ev,
                                                 std_return=2.0, returns=[ev] * 10,
                                                 lengths=lengths, falls=fell,
                                                 mean_length=float(np.mean(lengths)))), f)
    os.makedirs(os.path.join(out, "seed-9"))  # unfinished: no run.json, left out


def test_summarise_a_fabricated_output_folder(tmp_path, capsys):
    out = str(tmp_path / "out")
    finals = [1.0, 2.0, 3.0, 4.0, 100.0]
    peaks = [2.0, 2.0, 3.0, 4.0, 100.0]    # seed 0 peaked at 2 and fell back to 1
    fabricate(out, finals, peaks, eval_means=[10, 20, 30, 40, 50], falls=[0, 1, 0, 0, 4])
    assert learning.main(["--summarise", out]) == 0
    with open(os.path.join(out, "summary.json")) as f:
        s = json.load(f)
    assert s["n_seeds"] == 5 and s["seeds"] == [0, 1, 2, 3, 4] and s["iqm_trimmed_per_side"] == 1
    assert s["train"]["iqm"] == 3.0 and s["train"]["ci"][0] <= 3.0 <= s["train"]["ci"][1]
    assert s["train"]["min"] == 1.0 and s["train"]["min_seed"] == 0
    assert s["eval"]["iqm"] == pytest.approx(stats.trim_mean([10, 20, 30, 40, 50], 0.25))
    assert s["eval"]["min_seed"] == 0 and s["eval"]["reset_seeds"] == "100..109"
    assert s["falls"] == 5 and s["eval_episodes"] == 50 and s["fall_rate"] == 0.1
    assert s["final_over_best"]["min"] == 0.5 and s["final_over_best"]["min_seed"] == 0
    with open(os.path.join(out, "seeds.csv"), newline="") as f:
        seeds = list(csv.DictReader(f))
    assert [int(r["seed"]) for r in seeds] == [0, 1, 2, 3, 4]
    # the best 100-episode mean counts only rows with 100 episodes behind them
    assert float(seeds[0]["best_mean_100"]) == 2.0 and int(seeds[0]["best_step"]) == 2000
    assert float(seeds[0]["best_periodic_eval"]) == 3.0
    with open(os.path.join(out, "curves.csv"), newline="") as f:
        curves = list(csv.DictReader(f))
    assert len(curves) == 15 and curves[1]["eval_return"] == "3" and curves[0]["eval_return"] == ""
    md = open(os.path.join(out, "summary.md")).read()
    assert "| Toy-v0, D = 64 | 5 × 3k | **3.0** [" in md and "| 5/50 (10%) |" in md
    assert "int(0.25 × 5) = 1 trimmed from each end" in md
    printed = capsys.readouterr().out
    assert "| Toy-v0, D = 64 |" in printed and "seed 0: final 1.0, best 2.0 at 2000" in printed


def test_a_tiny_run_end_to_end_with_two_processes(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, os.path.abspath(SCRIPT), "--env", "InvertedPendulum-v4",
           "--seeds", "0", "1", "--steps", "600", "--dim", "32", "--jobs", "2",
           "--eval-episodes", "2", "--eval-every", "400", "--out", str(out),
           "--set", "update_every=200", "epochs=1", "critic_epochs=1", "minibatch_size=100"]
    # cwd outside the checkout: see tests/test_cli.py::test_help_is_light
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "| InvertedPendulum-v4, D = 32 | 2 × 600 |" in r.stdout
    for seed in (0, 1):
        d = out / f"seed-{seed}"
        assert {"model.npz", "best_model.npz", "progress.csv", "config.json", "run.json"} <= \
            set(os.listdir(d))
        run = json.loads((d / "run.json").read_text())
        assert run["steps"] == 600 and run["eval"]["episodes"] == 2
        assert len(run["eval"]["lengths"]) == 2
    s = json.loads((out / "summary.json").read_text())
    assert s["n_seeds"] == 2 and s["eval_episodes"] == 4
    # a rerun keeps finished seeds; a seed without run.json is resumed from its model
    mtime = os.path.getmtime(out / "seed-0" / "model.npz")
    os.unlink(out / "seed-1" / "run.json")
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "seeds [0] are finished" in r.stdout and "seed 1 done" in r.stdout
    assert os.path.getmtime(out / "seed-0" / "model.npz") == mtime
    assert json.loads((out / "seed-1" / "run.json").read_text())["steps"] == 600
    # other settings on the same folder are refused
    r = subprocess.run([c if c != "600" else "900" for c in cmd], capture_output=True,
                       text=True, cwd=tmp_path, timeout=300)
    assert r.returncode != 0 and "other settings" in r.stderr


def test_a_hyperparameter_file_with_d_and_dim_together(tmp_path):
    """hdpg tune --out writes D into the file; --dim beside it wins, as in hdpg train
    (it was "got multiple values for keyword argument 'dim'"), and alone the file's D is
    used."""
    hp = tmp_path / "best.toml"
    hp.write_text('[InvertedPendulum-v4]\ndim = 24\nupdate_every = 200\nepochs = 1\n'
                  'critic_epochs = 1\nminibatch_size = 100\n')
    for extra, dim in ((["--dim", "32"], 32), ([], 24)):
        out = tmp_path / f"run{dim}"
        cmd = [sys.executable, os.path.abspath(SCRIPT), "--env", "InvertedPendulum-v4",
               "--seeds", "0", "--steps", "400", "--jobs", "1", "--eval-episodes", "1",
               "--eval-every", "0", "--out", str(out), "--hyperparams", str(hp), *extra]
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=300)
        assert r.returncode == 0, r.stderr
        assert json.loads((out / "seed-0" / "run.json").read_text())["dim"] == dim
        config = json.loads((out / "seed-0" / "config.json").read_text())
        assert config["hyperparameters"]["update_every"] == 200
