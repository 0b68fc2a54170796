"""hdpg report: several tiny run folders in one table, its numbers against an
independent NumPy/scipy computation, the grouping by env and D, run.json's evaluation,
the figure, and every bad input as a one-line error (exit 2)."""
import csv
import json
import math
import os
import shutil
import sys

import numpy as np
import pytest
from click.testing import CliRunner
from scipy import stats

from hdpg.cli.main import main

ENV = "InvertedPendulum-v4"
TINY = ["--steps", "1000", "--update-every", "500", "--eval-every", "500", "--quiet"]


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def assert_one_line_error(result, match, code=2):
    """A click error with exit ``code``: one "Error" line (beside any progress note on
    stderr), never a traceback."""
    assert result.exit_code == code, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), \
        repr(result.exception)
    assert "Traceback" not in result.output
    err = [l for l in result.output.splitlines() if l.startswith("Error")]
    assert len(err) == 1, result.output
    assert match in err[0], err[0]
    assert not [l for l in result.output.splitlines()
                if l.strip() and not l.startswith(("Error", "evaluating "))], result.output


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Three seeds at D = 32 and one at D = 16 (another task)."""
    root = tmp_path_factory.mktemp("report")
    out = {}
    for name, dim, seed in (("a0", 32, 0), ("a1", 32, 1), ("a2", 32, 2), ("b0", 16, 0)):
        r = run("train", "--env", ENV, "--dim", dim, "--seed", seed, "--out", root / name, *TINY)
        assert r.exit_code == 0, r.output
        out[name] = root / name
    return out


def snapshot(folder):
    return {f: os.stat(os.path.join(folder, f)).st_mtime_ns for f in os.listdir(folder)}


def progress(folder):
    with open(os.path.join(folder, "progress.csv"), newline="") as f:
        return list(csv.DictReader(f))


def independent_eval(folder, episodes=10, seed=100):
    """The final model's deterministic episodes by hand: gymnasium and HDPG.predict."""
    import gymnasium as gym

    from hdpg import HDPG
    model = HDPG.load(os.path.join(folder, "model.npz"))
    env = gym.make(ENV)
    returns, falls = [], 0
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        total, term, trunc = 0.0, False, False
        while not (term or trunc):
            action, _ = model.predict(obs, deterministic=True)
            obs, r, term, trunc, _ = env.step(action)
            total += float(r)
        returns.append(total)
        falls += bool(term)
    env.close()
    return float(np.mean(returns)), falls


def bootstrap_ci(x):
    import inspect
    gen = ({"rng": np.random.default_rng(0)} if "rng" in inspect.signature(
        stats.bootstrap).parameters else {"random_state": 0})
    res = stats.bootstrap((np.asarray(x, float),), lambda s, axis=-1: stats.trim_mean(
        s, 0.25, axis=axis), n_resamples=10_000, confidence_level=0.95, method="percentile",
        **gen)
    return res.confidence_interval.low, res.confidence_interval.high


def test_report_numbers_and_grouping(runs):
    before = {k: snapshot(v) for k, v in runs.items()}
    r = run("report", runs["a2"], runs["b0"], runs["a0"], runs["a1"], "--json")
    assert r.exit_code == 0, r.output
    tasks = json.loads(r.output)["tasks"]
    # grouped by (env, D), in the order first met; the seeds of a task sorted
    assert [(t["summary"]["env"], t["summary"]["dim"]) for t in tasks] == [(ENV, 32), (ENV, 16)]
    a, b = tasks[0]["summary"], tasks[1]["summary"]
    assert a["seeds"] == [0, 1, 2] and a["n_seeds"] == 3 and b["seeds"] == [0]
    assert a["steps"] == 1000 and a["iqm_trimmed_per_side"] == 0

    finals = [float(progress(runs[k])[-1]["mean_return_100"]) for k in ("a0", "a1", "a2")]
    assert a["train"]["per_seed"] == pytest.approx(finals)
    assert a["train"]["iqm"] == pytest.approx(stats.trim_mean(finals, 0.25))
    assert a["train"]["ci"] == pytest.approx(list(bootstrap_ci(finals)))
    assert a["train"]["min_seed"] == int(np.argmin(finals))
    def best_of(rows):  # the best 100-episode mean: rows with 100 episodes behind, if any
        full = [row for row in rows if int(row["episodes"]) >= 100] or rows
        return max(float(row["mean_return_100"]) for row in full)
    best = [best_of(progress(runs[k])) for k in ("a0", "a1", "a2")]
    ratios = [f / m for f, m in zip(finals, best)]
    assert a["final_over_best"]["per_seed"] == pytest.approx(ratios)
    assert a["final_over_best"]["min"] == pytest.approx(min(ratios))

    by_hand = [independent_eval(runs[k]) for k in ("a0", "a1", "a2")]
    means = [m for m, _ in by_hand]
    assert a["eval"]["per_seed"] == pytest.approx(means)
    assert a["eval"]["iqm"] == pytest.approx(stats.trim_mean(means, 0.25))
    assert a["eval"]["ci"] == pytest.approx(list(bootstrap_ci(means)))
    assert a["eval"]["min_seed"] == int(np.argmin(means))
    assert a["falls"] == sum(f for _, f in by_hand) and a["eval_episodes"] == 30
    assert a["fall_rate"] == pytest.approx(a["falls"] / 30)
    assert a["eval"]["episodes_per_seed"] == 10 and a["eval"]["reset_seeds"] == "100..109"
    # one seed: its own value, no interval
    assert b["train"]["iqm"] == pytest.approx(float(progress(runs["b0"])[-1]["mean_return_100"]))
    assert b["train"]["ci"] == [None, None]
    # nothing written into the run folders
    assert {k: snapshot(v) for k, v in runs.items()} == before


def test_report_table_on_stdout(runs):
    r = run("report", runs["a0"], runs["a1"], "--episodes", "2", "--seed", "7")
    assert r.exit_code == 0, r.output
    out = r.output
    assert out.count("| env | seeds × steps |") == 1
    assert "| env | seeds × steps | training mean: IQM [95% CI] |" in out
    assert f"| {ENV}, D = 32 | 2 × 1k | **" in out
    assert "int(0.25 × 2) = 0 trimmed from each end" in out
    assert "2 deterministic episodes of each final model, reset with seeds 7..8" in out
    assert "  seed 0: final " in out and "  seed 1: final " in out
    assert "/4 (" in out  # falls over 2 seeds x 2 episodes


def test_report_uses_run_json(runs, tmp_path):
    """A bench/learning.py seed folder: its run.json's evaluation, no model played."""
    d = tmp_path / "seed-5"
    shutil.copytree(runs["a0"], d)
    os.remove(d / "model.npz")  # would be needed to evaluate
    ev = dict(episodes=10, seed=100, mean_return=123.5, std_return=1.0, returns=[123.5] * 10,
              lengths=[1000] * 7 + [40] * 3, falls=3, mean_length=712.0)
    (d / "run.json").write_text(json.dumps(dict(env=ENV, dim=32, seed=0, steps=1000,
                                                precision="float32", wall_s=2.5, eval=ev)))
    r = run("report", d, "--json")
    assert r.exit_code == 0, r.output
    (task,) = json.loads(r.output)["tasks"]
    assert task["summary"]["eval"]["per_seed"] == [123.5] and task["summary"]["falls"] == 3
    assert task["seeds"][0]["eval_mean_length"] == 712.0 and task["seeds"][0]["wall_s"] == 2.5
    # beside a run evaluated now with another protocol: both stated in the notes
    r = run("report", d, runs["a1"], "--episodes", "3")
    assert r.exit_code == 0, r.output
    assert "10 reset with seeds 100..109 (s0); 3 reset with seeds 100..102 (s1)" in r.output
    assert "| 3/13 (" in r.output or "/13 (" in r.output


def test_report_notes_what_differs(runs, tmp_path):
    r = run("report", runs["a0"], runs["a1"], "--episodes", "1")
    assert r.exit_code == 0, r.output
    assert "note:" not in r.output  # the same settings but the seed
    d = tmp_path / "other"
    shutil.copytree(runs["a1"], d)
    config = json.loads((d / "config.json").read_text())
    config["hyperparameters"]["gamma"] = 0.5
    (d / "config.json").write_text(json.dumps(config))
    r = run("report", runs["a0"], runs["a1"], d, "--episodes", "1")
    assert r.exit_code == 0, r.output
    assert "note: seed 1 appears more than once" in r.output
    assert "note: the runs differ in hyperparameters: gamma" in r.output


def test_report_figure(runs, tmp_path):
    pytest.importorskip("matplotlib")
    fig = tmp_path / "seeds.png"
    r = run("report", runs["a0"], runs["a1"], runs["b0"], "--episodes", "1", "--figure", fig)
    assert r.exit_code == 0, r.output
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [f for f in os.listdir(tmp_path) if f.startswith(".")]  # written atomically


def test_report_figure_draws_every_seed_and_its_evaluations(runs, tmp_path, drawn_axes):
    from hdpg import report
    loaded = [report.load_run(runs[k]) for k in ("a1", "a0", "b0")]
    report.write_figure(loaded, str(tmp_path / "f.svg"))
    assert (tmp_path / "f.svg").read_text().lstrip().startswith("<?xml")
    (axes,) = drawn_axes
    assert [ax.get_title() for ax in axes[0]] == [f"{ENV}, D = 32", f"{ENV}, D = 16"]
    lines = axes[0][0].get_lines()
    assert [l.get_label() for l in lines] == [
        "seed 0", "_seed 0: deterministic eval", "seed 1", "_seed 1: deterministic eval",
        "training mean (last 100 episodes)", "deterministic eval"]
    assert [t.get_text() for t in axes[0][0].get_legend().get_texts()] == [
        "seed 0", "seed 1", "training mean (last 100 episodes)", "deterministic eval"]
    evals = [(float(row["env_steps"]), float(row["eval_return"])) for row in progress(runs["a0"])
             if row["eval_return"]]
    assert len(evals) == 2  # at 500 and at the end
    assert list(lines[1].get_xdata()) == pytest.approx([x for x, _ in evals])
    assert list(lines[1].get_ydata()) == pytest.approx([y for _, y in evals])
    assert lines[1].get_color() == lines[0].get_color() and lines[1].get_marker() == "o"


def test_report_figure_without_matplotlib(runs, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    r = run("report", runs["a0"], "--figure", tmp_path / "f.png")
    assert_one_line_error(r, "pip install 'hdpg[plot]'")
    assert not (tmp_path / "f.png").exists()


def test_report_bad_inputs(runs, tmp_path):
    assert_one_line_error(run("report", tmp_path / "nope"), "no such folder")
    (tmp_path / "file").write_text("x")
    assert_one_line_error(run("report", tmp_path / "file"), "not a folder")
    (tmp_path / "empty").mkdir()
    assert_one_line_error(run("report", runs["a0"], tmp_path / "empty"), "no progress.csv")
    damages = {  # a copy of a good run, one file broken: the error names it
        "no config.json": lambda d: os.remove(d / "config.json"),
        "cannot read": lambda d: (d / "config.json").write_text("{not json"),
        "no update with a training mean": lambda d: (d / "progress.csv").write_text(
            (d / "progress.csv").read_text().splitlines(keepends=True)[0]),
        "no model.npz": lambda d: os.remove(d / "model.npz"),
        "model.npz": lambda d: (d / "model.npz").write_bytes(os.urandom(300)),
    }
    for i, (match, damage) in enumerate(damages.items()):
        d = tmp_path / f"damaged{i}"
        shutil.copytree(runs["a0"], d)
        damage(d)
        assert_one_line_error(run("report", d), match)
    assert_one_line_error(run("report", runs["a0"], runs["a0"]), "given twice")
    assert run("report").exit_code == 2  # no RUN: click's usage error


def test_report_figure_errors(runs, tmp_path):
    """With matplotlib, a format it cannot write and a folder that is not there are one
    line each."""
    pytest.importorskip("matplotlib")  # without it: test_report_figure_without_matplotlib
    assert_one_line_error(run("report", runs["a0"], "--figure", tmp_path / "f.xyz"),
                          "cannot write .xyz")
    assert_one_line_error(run("report", runs["a0"], "--figure", tmp_path / "no" / "f.png"),
                          "--figure")


def test_bench_learning_uses_the_library():
    import importlib.util

    from hdpg import report
    path = os.path.join(os.path.dirname(__file__), "..", "bench", "learning.py")
    spec = importlib.util.spec_from_file_location("bench_learning_report", path)
    learning = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(learning)
    for name in ("iqm_ci", "over_seeds", "seed_summary", "task_summary", "markdown_row",
                 "notes", "MD_HEADER"):
        assert getattr(learning, name) is getattr(report, name), name
    iqm, lo, hi = report.iqm_ci([1, 2, 3, 4, 100])
    assert iqm == 3.0 and (lo, hi) == pytest.approx(bootstrap_ci([1, 2, 3, 4, 100]))
    assert math.isnan(report.iqm_ci([7.0])[1])


def test_report_bad_run_json_and_progress(runs, tmp_path):
    d = tmp_path / "badrun"
    shutil.copytree(runs["a0"], d)
    (d / "run.json").write_text(json.dumps(dict(env=ENV, dim=32, seed=0, steps=1000,
                                                wall_s=1.0, eval=dict(episodes=10))))
    assert_one_line_error(run("report", d), "no eval.mean_return")
    (d / "run.json").write_text("[1, 2]")
    assert_one_line_error(run("report", d), "not a run.json")
    d = tmp_path / "othercsv"
    shutil.copytree(runs["a0"], d)
    (d / "progress.csv").write_text("a,b\n1,2\n")
    assert_one_line_error(run("report", d), "no env_steps, mean_return_100 column")


def test_runs_of_different_lengths_in_one_row():
    from hdpg import report
    rows = [dict(env="Toy-v0", dim=8, seed=s, steps=st, final_mean_100=v, best_mean_100=v,
                 best_step=st, final_over_best=1.0, eval_mean=v, eval_std=0.0, eval_falls=1,
                 eval_episodes=10, eval_mean_length=5.0, wall_s=1.0)
            for s, st, v in ((0, 1000, 1.0), (1, 2000, 3.0))]
    s = report.task_summary(dict(env="Toy-v0", steps=[1000, 2000]), rows)
    assert s["train"]["iqm"] == 2.0 and s["fall_rate"] == 0.1 and "preset" not in s
    assert "| Toy-v0, D = 8 | 2 × 1k–2k |" in report.markdown_row(s)
    assert "the last 100 episodes at 1000 to 2000 steps" in report.notes(s)
    s = report.task_summary(dict(env="Toy-v0", steps=1000, eval_protocols=[
        dict(episodes=10, seed=100, seeds=[0]), dict(episodes=5, seed=0, seeds=[1])]), rows)
    assert "10 reset with seeds 100..109 (s0); 5 reset with seeds 0..4 (s1)" in report.notes(s)


def test_one_seed_and_negative_returns_print_no_nan(runs, tmp_path):
    """One seed has no bootstrap interval and a ratio of negative returns means nothing:
    the table says so in words (and the notes say why), never [nan, nan] or nan."""
    r = run("report", runs["b0"], "--episodes", "1")
    assert r.exit_code == 0, r.output
    assert "nan" not in r.output.lower(), r.output
    assert "(one seed)" in r.output and "a bootstrap over seeds needs two or more" in r.output
    pend = tmp_path / "pend"
    r = run("train", "--env", "Pendulum-v1", "--dim", "16", "--out", pend, "--steps", "1000",
            "--update-every", "500", "--eval-every", "0", "--quiet")
    assert r.exit_code == 0, r.output
    r = run("report", pend, "--episodes", "1")
    assert r.exit_code == 0, r.output
    assert "nan" not in r.output.lower(), r.output
    assert "(final/best n/a)" in r.output and "a ratio of negative returns says nothing" in r.output
