"""The sweep runner: grid expansion, the local pool, resume, the summary, the CLI and
the Ray backend (10 seeds x 2 envs on a local Ray instance, and `hdpg sweep --address`
run from the checkout against a head started with `ray start`; skipped without ray).

Budgets are tiny (D = 32, a few thousand steps): these test the runner, not learning.
"""
import csv
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

import pytest
from click.testing import CliRunner

from hdpg.runformat import PROGRESS_COLUMNS
from hdpg.cli.main import main
from hdpg.cli.sweep import parse_param, parse_seeds
from hdpg.sweep import (MissingExtra, SweepError, expand_grid, run_sweep, summarise_curve,
                        train_hdpg, trial_id)

ENV = "InvertedPendulum-v4"
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # the checkout
BIN = os.path.dirname(sys.executable)  # where this Python's `ray` and `hdpg` commands are
NO_RAY = 'the ray extra is not installed (pip install "hdpg[ray]")'
TINY = {"update_every": [500], "epochs": [2], "critic_epochs": [2], "minibatch_size": [100]}


def read_summary(out):
    with open(os.path.join(out, "summary.csv"), newline="") as f:
        return list(csv.DictReader(f))


def test_parse_seeds_and_params():
    assert parse_seeds("0-3") == [0, 1, 2, 3]
    assert parse_seeds("0,5,2-3") == [0, 5, 2, 3]
    assert parse_param("lr=1e-4,3e-4") == ("lr", [1e-4, 3e-4])
    assert parse_param("sigma-mode=learned") == ("sigma_mode", ["learned"])
    assert parse_param("norm_adv=false,true") == ("norm_adv", [False, True])


def test_expand_grid_is_the_product_and_checks_values():
    trials = expand_grid(["A-v0", "B-v0"], range(3), dims=[32, 64],
                         params={"lr": [1e-4, 3e-4], "gamma": [0.9]})
    assert len(trials) == 2 * 2 * 2 * 3
    ids = [t["id"] for t in trials]
    assert len(set(ids)) == len(ids)
    assert "A-v0-d32-s0-gamma=0.9-lr=0.0001" in ids
    assert trial_id(dict(env="x/Y-v1", dim=None, seed=4)) == "x_Y-v1-dauto-s4"
    with pytest.raises(SweepError, match="gamma"):
        expand_grid(["A-v0"], [0], params={"gamma": [1.5]})
    with pytest.raises(SweepError, match="unknown"):
        expand_grid(["A-v0"], [0], params={"no_such_field": [1]})
    with pytest.raises(SweepError, match="repeats"):
        expand_grid(["A-v0"], [0, 0])


def test_summarise_curve_goal_and_costs():
    curve = [dict(env_steps=3000 * i, wall_s=2.0 * i, episodes=3 * i, mean_return_100=r,
                  batch_steps=3000, actor_s=a, critic_s=0.01) for i, (r, a) in
             enumerate([(float("nan"), 0.1), (500.0, 0.3), (1200.0, 0.2), (900.0, 9.0)], 1)]
    curve.append(dict(env_steps=13000, wall_s=9.0, episodes=13, mean_return_100=950.0,
                      batch_steps=1000, actor_s=50.0, critic_s=50.0))
    s = summarise_curve(curve, goal=1000.0)
    assert (s["goal_steps"], s["goal_episodes"], s["goal_wall_s"]) == (9000, 9, 6.0)
    assert s["final_mean_return_100"] == 950.0
    assert s["actor_s_per_batch"] == pytest.approx(0.25)   # median of the full batches only
    assert s["critic_s_per_batch"] == pytest.approx(0.01)
    assert s["steps_per_s"] == pytest.approx(13000 / 9.0)
    assert summarise_curve(curve, goal=5000.0)["goal_steps"] is None


def test_train_hdpg_curve_is_the_progress_csv(tmp_path):
    from hdpg.callbacks import read_progress
    seen = []
    result, curve = train_hdpg(ENV, 1000, dim=32, params={k: v[0] for k, v in TINY.items()},
                               out_dir=str(tmp_path / "t"),
                               callback=lambda m, s: seen.append(s["env_steps"]))
    assert seen == [500, 1000]
    on_disk = read_progress(tmp_path / "t" / "progress.csv")
    assert [set(r) for r in curve] == [set(PROGRESS_COLUMNS)] * 2
    assert [r["env_steps"] for r in on_disk] == [r["env_steps"] for r in curve] == [500, 1000]
    assert summarise_curve(on_disk, None, batch=500)["episodes"] == result["episodes"]
    assert sorted(os.listdir(tmp_path / "t")) == ["config.json", "model.npz", "progress.csv"]


def test_a_trial_folder_is_a_run_folder_that_hdpg_report_reads(tmp_path):
    from hdpg.report import load_run
    out = tmp_path / "sw"
    trials = expand_grid([ENV], [3], dims=[32], params=TINY)
    run_sweep(trials, str(out), steps=1000, workers=1, log=lambda m: None)
    trial = out / trials[0]["id"]
    run = load_run(trial)
    assert (run.env, run.dim, run.seed) == (ENV, 32, 3)
    assert run.config["steps"] == 1000 and run.config["hyperparameters"]["update_every"] == 500
    assert [r["env_steps"] for r in run.rows] == [500, 1000]
    r = CliRunner().invoke(main, ["report", str(trial), "--episodes", "2", "--json"])
    assert r.exit_code == 0, r.output
    summary = json.loads(r.output)["tasks"][0]["summary"]
    assert (summary["env"], summary["dim"], summary["seeds"]) == (ENV, 32, [3])


def test_local_pool_runs_summarises_and_resumes(tmp_path):
    out = str(tmp_path / "sw")
    trials = expand_grid([ENV], [0, 1, 2], dims=[32], params=TINY)
    rows = run_sweep(trials, out, steps=1000, workers=2, log=lambda m: None)
    assert [r["seed"] for r in rows] == [0, 1, 2]
    summary = read_summary(out)
    assert [r["trial"] for r in summary] == [t["id"] for t in trials]
    for t, r in zip(trials, summary):
        d = os.path.join(out, t["id"])
        assert sorted(os.listdir(d)) == ["config.json", "model.npz", "params.json",
                                         "progress.csv", "result.json"]
        with open(os.path.join(d, "progress.csv")) as f:
            progress = list(csv.DictReader(f))
        assert [int(p["env_steps"]) for p in progress] == [500, 1000]
        assert list(progress[0]) == PROGRESS_COLUMNS  # hdpg train's schema
        assert [int(p["batch_steps"]) for p in progress] == [500, 500]
        assert int(r["steps"]) == 1000 and int(r["dim"]) == 32
        assert float(r["final_mean_return_100"]) > 0
        assert float(r["actor_s_per_batch"]) > 0 and float(r["critic_s_per_batch"]) > 0
    # Interrupt: trial 1 never finished (no result.json, a stale partial folder).
    done0 = os.path.join(out, trials[0]["id"], "result.json")
    mtime0 = os.stat(done0).st_mtime_ns
    with open(os.path.join(out, trials[1]["id"], "result.json")) as f:
        before = json.load(f)
    os.remove(os.path.join(out, trials[1]["id"], "result.json"))
    with open(os.path.join(out, trials[1]["id"], "stale.txt"), "w") as f:
        f.write("left by a killed run\n")
    os.remove(os.path.join(out, "summary.csv"))
    logs = []
    time.sleep(0.01)
    rows = run_sweep(trials, out, steps=1000, workers=1, log=logs.append)
    assert any("2 of 3 trials already finished" in m for m in logs), logs
    assert sum("after 1000 steps" in m for m in logs) == 1          # only trial 1 ran again
    assert os.stat(done0).st_mtime_ns == mtime0                     # finished: not redone
    assert not os.path.exists(os.path.join(out, trials[1]["id"], "stale.txt"))
    with open(os.path.join(out, trials[1]["id"], "result.json")) as f:
        after = json.load(f)
    # the rerun is the same trial: same seed, same numbers
    assert after["final_mean_return_100"] == before["final_mean_return_100"]
    assert after["episodes"] == before["episodes"]
    assert len(read_summary(out)) == 3
    # a second sweep over a superset only runs the new trials
    more = expand_grid([ENV], [0, 1, 2, 3], dims=[32], params=TINY)
    logs.clear()
    run_sweep(more, out, steps=1000, workers=1, log=logs.append)
    assert sum("after 1000 steps" in m for m in logs) == 1
    assert len(read_summary(out)) == 4


def test_budget_mismatch_is_refused(tmp_path):
    out = str(tmp_path / "sw")
    trials = expand_grid([ENV], [0], dims=[32], params=TINY)
    run_sweep(trials, out, steps=500, workers=1, log=lambda m: None)
    with pytest.raises(SweepError, match="500 steps"):
        run_sweep(trials, out, steps=1000, workers=1, log=lambda m: None)


def test_failed_trial_is_reported_and_others_finish(tmp_path):
    out = str(tmp_path / "sw")
    trials = expand_grid([ENV], [0], dims=[32], params=TINY)
    bad = dict(trials[0], env="CartPole-v1", id="CartPole-v1-d32-s0")  # discrete: refused
    with pytest.raises(SweepError, match="1 of 2 trials failed.*CartPole"):
        run_sweep(trials + [bad], out, steps=500, workers=1, log=lambda m: None)
    assert [r["trial"] for r in read_summary(out)] == [trials[0]["id"]]
    with open(os.path.join(out, bad["id"], "error.txt")) as f:
        assert "continuous" in f.read()


def run_cli(*args):
    return CliRunner().invoke(main, ["sweep", *map(str, args)])


def test_cli_runs_and_dry_run_shows_state(tmp_path):
    out = str(tmp_path / "sw")
    common = ["--env", ENV, "--dim", 32, "--seeds", "0-1", "--steps", 500, "--out", out,
              "--param", "update_every=500", "--param", "epochs=2", "--workers", 1]
    r = run_cli(*common, "--param", "critic_epochs=1,2")
    assert r.exit_code == 0, r.output
    assert len(read_summary(out)) == 4
    r = run_cli(*common, "--param", "critic_epochs=1,2,3", "--dry-run")
    assert r.exit_code == 0, r.output
    states = [line.split()[0] for line in r.output.splitlines()
              if line.startswith(("done", "todo"))]
    assert sorted(states) == ["done"] * 4 + ["todo"] * 2


@pytest.mark.parametrize("args, match", [
    (["--param", "nope=1"], "unknown hyperparameter"),
    (["--param", "dim=32"], "use --dim"),
    (["--param", "gamma=2"], "gamma"),
    (["--seeds", "3-1"], "seeds like"),
    (["--address", "auto"], "--backend ray"),
    (["--env", "NoSuchEnv-v9"], "unknown env id"),
])
def test_cli_bad_values_are_one_line_errors(tmp_path, args, match):
    base = ["--steps", 500, "--out", str(tmp_path / "sw")]
    if "--env" not in args:
        base += ["--env", ENV]
    r = run_cli(*base, *args)
    assert r.exit_code == 2, r.output
    assert match in r.output
    assert "Traceback" not in r.output


def test_ray_missing_says_what_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    trials = expand_grid([ENV], [0], dims=[32])
    with pytest.raises(MissingExtra, match=r'pip install "hdpg\[ray\]"'):
        run_sweep(trials, str(tmp_path / "sw"), steps=500, backend="ray")
    assert not os.path.exists(tmp_path / "sw")  # nothing written
    r = run_cli("--env", ENV, "--steps", 500, "--out", tmp_path / "sw", "--backend", "ray")
    assert r.exit_code == 1
    assert r.output.strip().splitlines() == ['Error: the ray backend needs Ray Tune: '
                                             'pip install "hdpg[ray]"']


def test_ray_backend_ten_seeds_two_envs(tmp_path):
    pytest.importorskip("ray.tune", reason=NO_RAY)
    out = str(tmp_path / "ray")
    handler = signal.getsignal(signal.SIGINT)
    t0 = time.perf_counter()
    r = run_cli("--env", ENV, "--env", "HalfCheetah-v4", "--dim", 32, "--seeds", "0-9",
                "--steps", 2000, "--out", out, "--backend", "ray", "--workers", 2)
    elapsed = time.perf_counter() - t0
    assert r.exit_code == 0, r.output
    assert signal.getsignal(signal.SIGINT) is handler  # Ray Tune's own is not left behind
    summary = read_summary(out)
    assert len(summary) == 20
    assert {r["env"] for r in summary} == {ENV, "HalfCheetah-v4"}
    assert sorted({int(r["seed"]) for r in summary}) == list(range(10))
    for row in summary:
        assert int(row["steps"]) == 2000
        assert os.path.isfile(os.path.join(out, row["trial"], "model.npz"))
    # Ray runs the same trial as the local pool: same seed, same result.
    local = str(tmp_path / "local")
    run_sweep(expand_grid(["HalfCheetah-v4"], [3], dims=[32]), local, steps=2000, workers=1,
              log=lambda m: None)
    ray_row = next(r for r in summary if r["trial"] == "HalfCheetah-v4-d32-s3")
    assert read_summary(local)[0]["final_mean_return_100"] == ray_row["final_mean_return_100"]
    # resume: nothing left to do, so Ray is not even started
    t1 = time.perf_counter()
    r = run_cli("--env", ENV, "--env", "HalfCheetah-v4", "--dim", 32, "--seeds", "0-9",
                "--steps", 2000, "--out", out, "--backend", "ray", "--workers", 2)
    assert r.exit_code == 0, r.output
    assert "20 of 20 trials already finished" in r.output
    assert time.perf_counter() - t1 < 10
    print(f"ray sweep of 20 trials: {elapsed:.1f} s")


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def ray_head(tmp_path):
    """A one-node Ray cluster on loopback, started as Ray's documentation says: a token,
    then ``ray start --head``. Yields its address and the environment that reaches it."""
    pytest.importorskip("ray.tune", reason=NO_RAY)
    ray_cmd = shutil.which("ray", path=BIN)
    if ray_cmd is None:
        pytest.skip(f"no ray command in {BIN}")
    env = dict(os.environ,
               HOME=str(tmp_path),  # the token goes to this ~/.ray/auth_token, for head and driver
               RAY_USAGE_STATS_ENABLED="0",  # nothing sent off the machine
               # Ray's one-machine mode: every Ray address is 127.0.0.1 (otherwise Ray swaps
               # 127.0.0.1 for this machine's network address)
               RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="0")
    subprocess.run([ray_cmd, "get-auth-token", "--generate"], env=env, cwd=tmp_path, check=True,
                   capture_output=True, timeout=60)
    port = free_port()
    temp_dir = tempfile.mkdtemp(prefix="hdpg-ray-")  # short: Ray's socket paths fit in 107 bytes
    log_path = tmp_path / "ray_start.log"
    with open(log_path, "w") as log:
        # --block: the cluster lives as long as this process, so ending it stops this cluster
        # alone (`ray stop` would end every Ray process on the machine, anyone's).
        head = subprocess.Popen([ray_cmd, "start", "--head", f"--port={port}", "--num-cpus=2",
                                 "--include-dashboard=false", f"--temp-dir={temp_dir}", "--block"],
                                env=env, cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 120
        while "Ray runtime started" not in log_path.read_text():
            assert head.poll() is None and time.monotonic() < deadline, log_path.read_text()
            time.sleep(0.5)
        yield f"127.0.0.1:{port}", env
    finally:
        head.terminate()
        try:
            head.wait(timeout=60)
        except subprocess.TimeoutExpired:
            head.kill()
            head.wait()
        shutil.rmtree(temp_dir, ignore_errors=True)


def test_sweep_on_a_ray_cluster_from_the_checkout(ray_head, tmp_path):
    """Issue 12: `hdpg sweep --address` run from the checkout's root. Ray puts the driver's
    folder on its workers' import path, and a checkout installed without -e has no compiled
    kernels: every trial failed with No module named 'hdpg._kernels'."""
    address, env = ray_head
    out = str(tmp_path / "sw")
    cmd = [shutil.which("hdpg", path=BIN), "sweep", "--env", ENV, "--env", "CartPole-v1",
           "--dim", "32", "--seeds", "0-1", "--steps", "1000", "--out", out,
           "--backend", "ray", "--address", address]
    for k, v in TINY.items():
        cmd += ["--param", f"{k}={v[0]}"]
    # a driver without the cluster's token: one line that says so
    r = subprocess.run(cmd, cwd=ROOT, env=dict(env, HOME=str(tmp_path / "no-token")),
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 1, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith(f"Error: cannot join the Ray cluster at {address}: "
                           f"Token authentication is enabled"), r.stderr
    assert "Traceback" not in r.stderr
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    # CartPole's trials fail in their worker (a discrete env): the one-line error is the
    # worker's own exception, and the other trials finish.
    assert r.returncode == 1, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("Error: 2 of 4 trials failed (CartPole-v1-d32-s0"), last
    assert "EnvError: HDPG needs a continuous (Box) action space" in last
    summary = read_summary(out)
    assert [row["seed"] for row in summary] == ["0", "1"]
    for row in summary:
        assert row["env"] == ENV and int(row["steps"]) == 1000
        assert int(row["episodes"]) > 0 and math.isfinite(float(row["final_mean_return_100"]))
        assert os.path.isfile(os.path.join(out, row["trial"], "model.npz"))
    # the cluster ran the same trial as the local pool: same seed, same numbers
    local = str(tmp_path / "local")
    run_sweep(expand_grid([ENV], [1], dims=[32], params=TINY), local, steps=1000, workers=1,
              log=lambda m: None)
    assert read_summary(local)[0]["final_mean_return_100"] == summary[1]["final_mean_return_100"]


class FakeRay:
    """Records ray.init's arguments (the ray extra need not be installed)."""

    def __init__(self):
        self.calls = []

    def init(self, **kw):
        self.calls.append(kw)


def test_a_local_ray_instance_is_on_loopback_with_usage_statistics_off(monkeypatch):
    from hdpg.sweep import init_ray
    monkeypatch.delenv("RAY_USAGE_STATS_ENABLED", raising=False)
    ray = FakeRay()
    init_ray(ray, None, 2)
    (kw,) = ray.calls
    assert kw["address"] == "local" and kw["_node_ip_address"] == "127.0.0.1"
    assert kw["num_cpus"] == 2 and kw["include_dashboard"] is False
    assert os.environ["RAY_USAGE_STATS_ENABLED"] == "0"
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "1")  # the user's own choice stays
    init_ray(FakeRay(), None, 1)
    assert os.environ["RAY_USAGE_STATS_ENABLED"] == "1"


def test_an_unreachable_ray_address_fails_in_seconds_in_one_line(monkeypatch):
    from hdpg.sweep import SweepError, init_ray
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ray = FakeRay()
    t = time.perf_counter()
    with pytest.raises(SweepError, match=f"cannot reach the Ray cluster at 127.0.0.1:{port}"):
        init_ray(ray, f"127.0.0.1:{port}", 1)
    assert time.perf_counter() - t < 5 and ray.calls == []
    init_ray(ray, "auto", 1)  # Ray finds "auto" itself
    assert ray.calls[0]["address"] == "auto"
