"""hdpg tune: real Optuna studies on SQLite with Pendulum (D = 500, a few thousand steps
per trial: these test the search, not learning): two jobs, resuming, pruning, the
written file trained by `hdpg train --hyperparams`, a call killed with SIGKILL in the
middle of a trial, the search space, bad input, and trials as Ray tasks on a local Ray
instance (skipped without ray).
"""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from click.testing import CliRunner

from hdpg.cli.main import main
from hdpg.errors import TuneError
from hdpg.search_space import DEFAULT_SPACE, check_space

optuna = pytest.importorskip("optuna")

ENV = "Pendulum-v1"
BIN = os.path.dirname(sys.executable)
TINY = ["--steps", "2000", "--seeds", "2", "--evaluations", "2", "--eval-episodes", "1"]


def tune(tmp_path, *args):
    db = f"sqlite:///{tmp_path / 'study.db'}"
    return CliRunner().invoke(main, ["tune", "--env", ENV, "--storage", db, "--study", "s",
                                     "--dir", str(tmp_path / "runs"), *TINY,
                                     *map(str, args)])


def tune_process(tmp_path, *args):
    """hdpg tune as a command (its jobs' lines reach its own stderr)."""
    db = f"sqlite:///{tmp_path / 'study.db'}"
    return subprocess.run([os.path.join(BIN, "hdpg"), "tune", "--env", ENV, "--storage", db,
                           "--study", "s", "--dir", str(tmp_path / "runs"), *TINY,
                           *map(str, args)], capture_output=True, text=True, timeout=600)


def trials_in(tmp_path, study="s"):
    s = optuna.load_study(study_name=study, storage=f"sqlite:///{tmp_path / 'study.db'}")
    return s.get_trials(deepcopy=False)


def states(trials):
    return [t.state.name for t in trials]


def test_two_jobs_then_a_second_call_resumes_the_study(tmp_path):
    r = tune_process(tmp_path, "--trials", 4, "--jobs", 2)
    assert r.returncode == 0, r.stderr
    first = trials_in(tmp_path)
    assert len(first) == 4 and set(states(first)) == {"COMPLETE"}
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("trial ")]
    assert len(lines) == 4 and all("best" in ln for ln in lines), r.stderr
    table = r.stdout.splitlines()  # the final table: a header and one row per trial
    assert table[0].split()[:3] == ["trial", "state", "value"] and len(table) == 5
    # each trial's seeds are run folders
    for t in first:
        for k in range(2):
            run = tmp_path / "runs" / "s" / f"trial-{t.number:04d}" / f"seed-{k}"
            assert (run / "progress.csv").is_file() and (run / "config.json").is_file()
    r = tune(tmp_path, "--trials", 2, "--jobs", 1)
    assert r.exit_code == 0, r.output
    again = trials_in(tmp_path)
    assert len(again) == 6
    assert [(t.number, t.value, t.params) for t in again[:4]] == \
        [(t.number, t.value, t.params) for t in first]


def test_the_median_pruner_stops_trials_below_the_others(tmp_path):
    r = tune(tmp_path, "--trials", 8, "--startup-trials", 1)
    assert r.exit_code == 0, r.output
    trials = trials_in(tmp_path)
    pruned = [t for t in trials if t.state.name == "PRUNED"]
    complete = [t for t in trials if t.state.name == "COMPLETE"]
    assert pruned and complete, states(trials)
    full = set(complete[0].intermediate_values)  # 2 evaluations on each of 2 seeds
    assert len(full) == 4
    for t in pruned:
        step = max(t.intermediate_values)
        assert set(t.intermediate_values) < full  # stopped before its last evaluation
        so_far = max(v for s, v in t.intermediate_values.items())
        rivals = [max(v for s, v in o.intermediate_values.items() if s <= step)
                  for o in complete if o.number < t.number]
        assert so_far < max(rivals)  # below what the earlier trials had at that step
    assert sum("pruned (seed" in ln for ln in r.output.splitlines()) == len(pruned)


def test_prune_after_keeps_the_pruner_off_the_first_steps(tmp_path):
    """--prune-after 3000: no trial stops before step 3000 (seed 1's first evaluation),
    though some were below the median at step 1000, where the default would stop them."""
    r = tune(tmp_path, "--trials", 8, "--startup-trials", 1, "--prune-after", 3000)
    assert r.exit_code == 0, r.output
    trials = trials_in(tmp_path)
    assert all(max(t.intermediate_values) >= 3000 for t in trials), states(trials)
    below = []  # trials below the earlier ones' median at their first evaluation
    for i, t in enumerate(trials[1:], 1):
        first = min(t.intermediate_values)
        rivals = [o.intermediate_values[first] for o in trials[:i]
                  if o.state.name == "COMPLETE" and first in o.intermediate_values]
        if rivals and t.intermediate_values[first] < np.median(rivals):
            below.append(t)
    assert below  # what the first evaluation alone would have pruned ran on


def test_out_file_trains_and_its_values_land_in_config_json(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "best.toml"
    r = tune(tmp_path, "--trials", 2, "--out", out, "--json")
    assert r.exit_code == 0, r.output
    s = json.loads(r.output.strip().splitlines()[-1])
    best = s["best"]
    assert best["value"] == max(t["value"] for t in s["trials"] if t["state"] == "complete")
    r = CliRunner().invoke(main, ["train", "--env", ENV, "--steps", "1000", "--out", "run",
                                  "--eval-every", "0", "--quiet", "--hyperparams", str(out)])
    assert r.exit_code == 0, r.output
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    for k, v in best["params"].items():
        assert config["hyperparameters"][k] == v, k  # exactly: TOML keeps a float's repr
    given = config["hyperparams"]["given"]
    assert given == [{"file": str(out), "table": ENV, "values": best["params"]}]
    # a second tune call may replace the file it wrote, not another file
    assert tune(tmp_path, "--trials", 1, "--out", out).exit_code == 0
    other = tmp_path / "mine.toml"
    other.write_text("[Pendulum]\nlr = 1e-3\n")
    r = tune(tmp_path, "--trials", 1, "--out", other)
    assert r.exit_code == 2 and "not written by hdpg tune" in r.output
    assert other.read_text() == "[Pendulum]\nlr = 1e-3\n"


def test_a_killed_call_loses_no_finished_trial_and_the_next_goes_on(tmp_path):
    db = f"sqlite:///{tmp_path / 'study.db'}"
    cmd = [os.path.join(BIN, "hdpg"), "tune", "--env", ENV, "--storage", db, "--study", "s",
           "--dir", str(tmp_path / "runs"), "--trials", "50", "--steps", "20000",
           "--seeds", "1", "--evaluations", "2", "--eval-episodes", "1", "--pruner", "none"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 240
        while time.time() < deadline:  # until one trial has finished and the next runs
            time.sleep(0.5)
            try:
                now = states(trials_in(tmp_path))
            except Exception:  # the study is not created yet
                continue
            if now.count("COMPLETE") >= 1 and now[-1] == "RUNNING":
                break
        else:
            pytest.fail("no trial finished in time")
        time.sleep(1.0)  # into the running trial
        done = [(t.number, t.value) for t in trials_in(tmp_path) if t.state.name == "COMPLETE"]
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    after = trials_in(tmp_path)
    assert [(t.number, t.value) for t in after if t.state.name == "COMPLETE"][:len(done)] == done
    r = CliRunner().invoke(main, ["tune", "--env", ENV, "--storage", db, "--study", "s",
                                  "--dir", str(tmp_path / "runs"), "--trials", "1",
                                  "--steps", "20000", "--seeds", "1", "--evaluations", "2",
                                  "--eval-episodes", "1", "--pruner", "none"])
    assert r.exit_code == 0, r.output
    final = trials_in(tmp_path)
    assert len(final) == len(after) + 1 and final[-1].state.name == "COMPLETE"


def test_a_new_study_starts_from_the_envs_defaults(tmp_path):
    from hdpg.config import HDPGConfig
    r = tune(tmp_path, "--trials", 2)
    assert r.exit_code == 0, r.output
    first = trials_in(tmp_path)[0]
    cfg = HDPGConfig.preset("default", env_id=ENV)  # Pendulum's own defaults
    assert first.user_attrs["defaults"] and first.params == {
        k: getattr(cfg, k) for k in DEFAULT_SPACE}
    assert "trial 0: " in r.output and "(the env's defaults)" in r.output
    assert "0*" in r.output  # marked in the table


def test_the_default_space_lies_in_the_fields_domains():
    space = check_space(DEFAULT_SPACE)
    assert space["reward_scale"]["choices"] == ["none", "return_std"]  # the field's own
    assert set(space) == set(DEFAULT_SPACE)


@pytest.mark.parametrize("text,message", [
    ("[no_such]\nlow = 1\nhigh = 2\n", "unknown hyperparameter 'no_such'"),
    ("[lr]\nlow = 1e-3\nhigh = 1e-4\n", "lr: empty range"),
    ("[reward_scale]\nchoices = []\n", "reward_scale: empty range"),
    ("[gamma]\nlow = 0.5\nhigh = 1.5\n", "gamma=1.5: must be in [0, 1]"),
    ("[lr]\nlow = 1e-3\n", "lr needs low and high"),
    ("lr = 3\n", "lr must be a table"),
])
def test_a_bad_space_file_is_one_line(tmp_path, text, message):
    space = tmp_path / "space.toml"
    space.write_text(text)
    r = tune(tmp_path, "--trials", 1, "--space", space)
    assert r.exit_code == 1, r.output
    last = r.output.strip().splitlines()[-1]
    assert last.startswith(f"Error: {space}: ") and message in last, r.output
    assert not (tmp_path / "study.db").exists() or trials_in(tmp_path) == []


def test_a_space_file_narrows_the_search(tmp_path):
    space = tmp_path / "space.toml"
    space.write_text('[lr]\nlow = 1e-4\nhigh = 2e-4\nlog = true\n[epochs]\nchoices = [2, 3]\n')
    r = tune(tmp_path, "--trials", 2, "--space", space)
    assert r.exit_code == 0, r.output
    for t in trials_in(tmp_path):
        assert set(t.params) == {"lr", "epochs"}
        assert 1e-4 <= t.params["lr"] <= 2e-4 and t.params["epochs"] in (2, 3)
    with pytest.raises(TuneError, match="no hyperparameter"):
        check_space({})


@pytest.mark.parametrize("args,message", [
    (["--env", "NoSuchEnv-v0"], "unknown env id 'NoSuchEnv-v0'"),
    (["--trials", "-1"], "-1 is not in the range x>=0"),
    (["--storage", "nosuchdb://x"], "cannot open the storage nosuchdb://x"),
    (["--storage", "sqlite:////proc/no/such.db"], "cannot open the storage"),
])
def test_bad_input_is_one_line_and_a_nonzero_exit(tmp_path, args, message):
    base = {"--env": ENV, "--trials": "1", "--storage": f"sqlite:///{tmp_path / 'x.db'}"}
    for k, v in zip(args[::2], args[1::2]):
        base[k] = v
    r = CliRunner().invoke(main, ["tune", "--dir", str(tmp_path), *TINY,
                                  *[x for kv in base.items() for x in kv]])
    assert r.exit_code != 0
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
    assert message in r.output.strip().splitlines()[-1], r.output


def test_a_study_of_another_setting_is_refused(tmp_path):
    assert tune(tmp_path, "--trials", 1).exit_code == 0
    r = CliRunner().invoke(main, ["tune", "--env", ENV, "--storage",
                                  f"sqlite:///{tmp_path / 'study.db'}", "--study", "s",
                                  "--dir", str(tmp_path / "runs"), "--trials", "1",
                                  "--steps", "3000", "--seeds", "2"])
    assert r.exit_code == 1
    assert "tunes another setting: steps 2000 (not 3000)" in r.output


def test_without_optuna_one_line_says_what_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "optuna", None)  # import optuna -> ImportError
    r = tune(tmp_path, "--trials", 1)
    assert r.exit_code == 1
    assert r.output.strip().splitlines()[-1] == \
        'Error: hdpg tune needs Optuna: pip install "hdpg[tune]"'


def test_trials_as_tasks_on_a_local_ray_instance(tmp_path):
    pytest.importorskip("ray", reason='the ray extra is not installed (pip install "hdpg[ray]")')
    r = tune(tmp_path, "--trials", 3, "--jobs", 2, "--address", "local")
    assert r.exit_code == 0, r.output
    trials = trials_in(tmp_path)
    assert len(trials) == 3 and set(states(trials)) == {"COMPLETE"}


def test_only_the_first_job_takes_the_enqueued_defaults_trial(tmp_path):
    """On SQLite two jobs could both pop the enqueued defaults trial, and the second to
    finish it failed ("Trial#0 has already finished"): a job other than the first now
    waits until the queue is empty before its first trial."""
    import threading

    from hdpg.tune import TuneSpec, create_study, worker
    spec = TuneSpec(env=ENV, steps=2000, seeds=1, storage=f"sqlite:///{tmp_path / 'study.db'}",
                    study="s", folder=str(tmp_path / "runs"), evaluations=2, eval_episodes=1)
    create_study(spec)
    assert states(trials_in(tmp_path)) == ["WAITING"]  # the env's defaults, enqueued
    second = threading.Thread(target=worker, args=(spec, 1, 1, lambda msg: None))
    second.start()
    time.sleep(1.5)
    assert states(trials_in(tmp_path)) == ["WAITING"]  # the second job left it alone
    worker(spec, 1, 0, lambda msg: None)
    second.join(timeout=120)
    trials = trials_in(tmp_path)
    assert states(trials) == ["COMPLETE", "COMPLETE"]
    assert trials[0].user_attrs.get("defaults") and not trials[1].user_attrs.get("defaults")


def test_rerank_trains_the_best_and_the_defaults_on_new_seeds_and_out_takes_the_winner(
        tmp_path, monkeypatch):
    """--rerank K: the K best finished trials and the env's defaults train seeds K.. that
    no trial saw, are ranked on those alone, and --out takes the winner; a new seed's
    value is what `hdpg train` gives that point on that seed; a second call trains
    nothing more."""
    from hdpg.report import iqm
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "best.toml"
    r = tune(tmp_path, "--trials", 3, "--rerank", 1, "--rerank-seeds", 2, "--out", out,
             "--json")
    assert r.exit_code == 0, r.output
    s = json.loads(r.output.strip().splitlines()[-1])
    rows = s["reranking"]
    best = max((t for t in s["trials"] if t["state"] == "complete"), key=lambda t: t["value"])
    assert rows and {rows[0]["number"], rows[-1]["number"]} >= {best["number"]}
    assert any(row["defaults"] for row in rows) and len(rows) == (1 if best.get("defaults")
                                                                  else 2)
    for row in rows:
        assert row["seeds"] == [2, 3] and None not in row["new"]
        assert row["value"] == iqm(row["new"])  # ranked on the new seeds alone
        assert row["all_seeds"] == iqm(row["study_seeds"] + row["new"])
        for k in (2, 3):
            run = tmp_path / "runs" / "s" / f"trial-{row['number']:04d}" / f"seed-{k}"
            assert (run / "progress.csv").is_file()
    assert [row["value"] for row in rows] == sorted((row["value"] for row in rows),
                                                    reverse=True)
    winner = rows[0]
    assert "re-ranked best trial" in out.read_text().splitlines()[0]
    for k in (2, 3):  # the winner's new seeds, trained again by hdpg train from --out
        r = CliRunner().invoke(main, ["train", "--env", ENV, "--steps", "2000", "--seed", str(k),
                                      "--out", f"run{k}", "--eval-every", "1000",
                                      "--eval-episodes", "1", "--quiet",
                                      "--hyperparams", str(out)])
        assert r.exit_code == 0, r.output
        config = json.loads((tmp_path / f"run{k}" / "config.json").read_text())
        for name, v in winner["params"].items():
            assert config["hyperparameters"][name] == v, name
        from hdpg import HDPG
        model = HDPG.load(str(tmp_path / f"run{k}" / "model.npz"))
        assert model.mean_return_100 == winner["new"][k - 2]
    r = tune(tmp_path, "--trials", 0, "--rerank", 1, "--rerank-seeds", 2)
    assert r.exit_code == 0, r.output
    assert "0 runs to train" in r.output and "re-ranked on seeds 2..3" in r.output
    table = r.output.split("re-ranked on seeds 2..3")[1].splitlines()
    assert table[2].split()[0].rstrip("*") == str(winner["number"])


def test_zero_trials_without_rerank_is_refused(tmp_path):
    r = tune(tmp_path, "--trials", 0)
    assert r.exit_code == 2 and "nothing to do" in r.output


def test_a_rerank_seed_that_cannot_train_is_kept_as_failed_and_ranks_last(tmp_path,
                                                                           monkeypatch):
    import hdpg.rerank as rerank_module
    from hdpg.rerank import rerank
    from hdpg.tune import TuneSpec, run_study
    spec = TuneSpec(env=ENV, steps=2000, seeds=1, storage=f"sqlite:///{tmp_path / 'study.db'}",
                    study="s", folder=str(tmp_path / "runs"), evaluations=2, eval_episodes=1,
                    pruner="none")
    run_study(spec, trials=3, log=lambda msg: None)
    real = rerank_module.train_seed

    def fails_on_seed_2(spec, params, seed, *rest):
        if seed == 2 and not params == trials_in(tmp_path)[0].params:  # not the defaults
            raise ValueError("diverged\nsecond line")
        return real(spec, params, seed, *rest)
    monkeypatch.setattr(rerank_module, "train_seed", fails_on_seed_2)
    rows = rerank(spec, top=1, more=2, log=lambda msg: None)
    if rows[0]["defaults"] and len(rows) == 1:
        pytest.skip("the defaults were the study's best: no other trial to fail")
    failed = [r for r in rows if r["failed"]]
    assert len(failed) == 1 and failed[0]["failed"] == [2] and failed[0]["value"] is None
    assert rows[-1] is failed[0] and rows[0]["defaults"] and rows[0]["value"] is not None
    attrs = optuna.load_study(study_name="s", storage=spec.storage).user_attrs
    assert attrs[f"rerank:{failed[0]['number']}:2"] == {"error": "diverged"}


def test_rerank_as_tasks_on_a_local_ray_instance(tmp_path):
    pytest.importorskip("ray", reason='the ray extra is not installed (pip install "hdpg[ray]")')
    r = tune(tmp_path, "--trials", 2, "--jobs", 2, "--address", "local", "--rerank", 1,
             "--rerank-seeds", 2, "--json")
    assert r.exit_code == 0, r.output
    rows = json.loads(r.output.strip().splitlines()[-1])["reranking"]
    assert rows and all(None not in row["new"] for row in rows)
