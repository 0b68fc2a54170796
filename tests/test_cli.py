"""The hdpg CLI: train / eval / predict / info, and every bad input as a one-line error."""
import csv
import json
import zlib
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from click.testing import CliRunner

from hdpg.callbacks import PROGRESS_COLUMNS
from hdpg.cli.main import main

ENV = "InvertedPendulum-v4"
FAST = ["--dim", "32", "--update-every", "500", "--epochs", "2", "--critic-epochs", "2",
        "--minibatch-size", "100", "--quiet"]


def run(*args, input=None):
    return CliRunner().invoke(main, [str(a) for a in args], input=input)


def assert_one_line_error(result, code=None, match=None):
    assert result.exit_code != 0, result.output
    if code is not None:
        assert result.exit_code == code, result.output
    # a click error (SystemExit), never an escaped exception with a traceback
    assert result.exception is None or isinstance(result.exception, SystemExit), \
        repr(result.exception)
    assert "Traceback" not in result.output
    lines = [l for l in result.output.splitlines() if l.strip()]
    err = [l for l in lines if l.startswith("Error")]
    assert len(err) == 1, result.output
    if match:
        assert match in err[0], err[0]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "pend"
    r = run("train", "--env", ENV, "--steps", 1000, "--out", out, *FAST)
    assert r.exit_code == 0, r.output
    return out


def test_help_is_light(tmp_path):
    code = ("import sys; from hdpg.cli.main import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "assert 'numpy' not in sys.modules and 'gymnasium' not in sys.modules, "
            "sorted(m for m in sys.modules if m in ('numpy', 'gymnasium'))")
    # cwd outside the checkout: `python -c/-m` puts cwd on sys.path, and the
    # source tree's hdpg/ (no compiled extension, no hdpg.cli) would shadow the install.
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, cwd=tmp_path)
    for cmd in ("train", "eval", "predict", "info"):
        r = run(cmd, "--help")
        assert r.exit_code == 0 and "Examples" in r.output


def test_train_writes_run_folder(trained):
    files = set(os.listdir(trained))
    assert {"model.npz", "progress.csv", "config.json"} <= files
    try:
        import matplotlib  # noqa: F401
        assert "curve.png" in files
        assert (trained / "curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    except ImportError:
        assert "curve.png" not in files
    assert not [f for f in files if f.startswith(".")]  # no temporary files left
    with open(trained / "progress.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2
    assert list(rows[0]) == PROGRESS_COLUMNS  # the one schema, shared with hdpg sweep
    for col in ("env_steps", "wall_s", "mean_return_100", "episodes", "sigma"):
        assert col in rows[0]
    assert [int(float(r["env_steps"])) for r in rows] == [500, 1000]
    cfg = json.loads((trained / "config.json").read_text())
    assert cfg["env"] == ENV and cfg["dim"] == 32
    assert cfg["hyperparameters"]["update_every"] == 500
    assert cfg["hyperparameters"]["gae_lambda"] == 0.95


def test_refuses_existing_run_folder(trained):
    before = {p: os.path.getmtime(trained / p) for p in os.listdir(trained)}
    r = run("train", "--env", ENV, "--steps", 1000, "--out", trained, *FAST)
    assert_one_line_error(r, 1, "exists")
    assert {p: os.path.getmtime(trained / p) for p in os.listdir(trained)} == before


def test_resume_appends(tmp_path):
    out = tmp_path / "run"
    assert run("train", "--env", ENV, "--steps", 500, "--out", out, *FAST).exit_code == 0
    r = run("train", "--env", ENV, "--steps", 1500, "--out", out, "--resume", *FAST)
    assert r.exit_code == 0, r.output
    with open(out / "progress.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(float(x["env_steps"])) for x in rows] == [500, 1000, 1500]
    walls = [float(x["wall_s"]) for x in rows]
    assert walls == sorted(walls)
    r = run("info", out / "model.npz", "--json")
    assert json.loads(r.output)["steps_trained"] == 1500
    r = run("train", "--env", ENV, "--steps", 1500, "--out", out, "--resume", *FAST)
    assert r.exit_code == 0 and "nothing to do" in r.output
    r = run("train", "--env", "HalfCheetah-v4", "--steps", 3000, "--out", out, "--resume")
    assert_one_line_error(r, 2, "trains InvertedPendulum-v4")
    r = run("train", "--env", ENV, "--steps", 3000, "--out", tmp_path / "none", "--resume")
    assert_one_line_error(r, 2, "no checkpoint")


def test_obs_norm_every_zero_is_accepted(tmp_path):
    """0 (merge once per batch) is the default; the CLI used to refuse it (IntRange(min=1))."""
    out = tmp_path / "o"
    r = run("train", "--env", ENV, "--steps", 500, "--out", out, "--obs-norm-every", 0, *FAST)
    assert r.exit_code == 0, r.output
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["hyperparameters"]["obs_norm_every"] == 0
    r = run("train", "--env", ENV, "--steps", 500, "--out", tmp_path / "o5",
            "--obs-norm-every", 5, *FAST)
    assert r.exit_code == 0, r.output


def test_resume_shows_absolute_progress_and_migrates_an_old_progress_csv(tmp_path):
    out = tmp_path / "old"
    assert run("train", "--env", ENV, "--steps", 1000, "--out", out, *FAST).exit_code == 0
    old = ["env_steps", "wall_s", "mean_return_100", "episodes", "sigma", "updates",
           "steps_per_s", "explained_variance", "approx_kl", "clip_frac", "epochs", "update_s"]
    with open(out / "progress.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    with open(out / "progress.csv", "w", newline="") as f:  # as an older hdpg wrote it
        w = csv.DictWriter(f, fieldnames=old, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    args = [a for a in FAST if a != "--quiet"]
    r = run("train", "--env", ENV, "--steps", 2000, "--out", out, "--resume", *args)
    assert r.exit_code == 0, r.output
    assert "2000/2000 (100%)" in r.output and "/1000 (" not in r.output
    assert "mean return (last " in r.output
    with open(out / "progress.csv", newline="") as f:
        new = list(csv.DictReader(f))
    assert list(new[0]) == PROGRESS_COLUMNS
    assert [int(x["env_steps"]) for x in new] == [500, 1000, 1500, 2000]
    assert new[1]["wall_s"] == rows[1]["wall_s"] and new[1]["batch_steps"] == ""
    assert float(new[2]["wall_s"]) >= float(new[1]["wall_s"])


def test_eval_json(trained):
    r = run("eval", trained / "model.npz", "--episodes", 2, "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    for k in ("env", "episodes", "mean_return", "std_return", "precision"):
        assert k in d
    assert d["env"] == ENV and d["episodes"] == 2 and d["precision"] == "float32"
    assert d["mean_return"] == pytest.approx(np.mean(d["returns"]))
    r2 = run("eval", trained / "model.npz", "--episodes", 2, "--json")
    assert json.loads(r2.output)["returns"] == d["returns"]
    r = run("eval", trained / "model.npz", "--episodes", 1)
    assert r.exit_code == 0 and "mean return" in r.output


def test_predict_and_info(trained):
    from hdpg import HDPG
    model = HDPG.load(trained / "model.npz")
    obs = np.random.default_rng(0).standard_normal((3, 4)) * 0.1
    text = "\n".join(" ".join(repr(float(v)) for v in row) for row in obs) + "\n\n"
    r = run("predict", trained / "model.npz", input=text)
    assert r.exit_code == 0, r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 3
    want = model.predict(obs, deterministic=True)[0]
    for line, row in zip(lines, obs):
        mu = np.clip(model.action_mean(row.reshape(1, -1))[0], model.act_low, model.act_high)
        assert line == " ".join("%.9g" % x for x in mu)
    np.testing.assert_allclose([[float(x) for x in l.split()] for l in lines], want, rtol=1e-6)
    r = run("info", trained / "model.npz")
    assert r.exit_code == 0 and ENV in r.output and "D: 32" in r.output
    d = json.loads(run("info", trained / "model.npz", "--json").output)
    assert d["obs_size"] == 4 and d["action_size"] == 1 and d["format_version"] == 1


def test_predict_bad_lines(trained):
    m = trained / "model.npz"
    assert_one_line_error(run("predict", m, input="1 2 3\n"), 1, "line 1: 3 values")
    assert_one_line_error(run("predict", m, input="0 0 0 0\n1 x 2 3\n"), 1, "'x' is not a number")
    assert_one_line_error(run("predict", m, input="0 nan 0 0\n"), 1, "NaN")
    assert_one_line_error(run("predict", m, input="0 inf 0 0\n"), 1, "NaN or inf")


@pytest.mark.parametrize("args, code, match", [
    (["train", "--env", "NoSuchEnv-v9", "--steps", "10"], 2, "unknown env id"),
    (["train", "--env", "CartPole-v1", "--steps", "10"], 2, "Box"),
    (["train", "--env", ENV, "--dim", "0"], 2, "--dim"),
    (["train", "--env", ENV, "--dim", "-5"], 2, "--dim"),
    (["train", "--env", ENV, "--steps", "0"], 2, "--steps"),
    (["train", "--env", ENV, "--gamma", "1.5"], 2, "gamma"),
    (["train", "--env", ENV, "--sigma-mode", "wild"], 2, "--sigma-mode"),
    (["train", "--env", ENV, "--obs-norm-every", "-1"], 2, "--obs-norm-every"),
    (["train", "--env", ENV, "--lr", "inf"], 2, "--lr"),
    (["train", "--env", ENV, "--precision", "int16", "--no-normalize-obs"], 2, "normalisation"),
    (["train", "--env", ENV, "--sigma-mode", "progress"], 2, "--sigma-mode"),  # removed
    (["train", "--env", ENV, "--policy-step", "natural"], 2, "--policy-step"),  # removed
    (["train", "--env", ENV, "--reward-scale", "yes"], 2, "--reward-scale"),
    # arguments the env's constructor takes but its reset or step cannot use
    (["train", "--env", "HalfCheetah-v4", "--env-kwargs", "forward_reward_weight:abc"], 2,
     "fails on its first reset and step with --env-kwargs forward_reward_weight:'abc': TypeError"),
    (["train", "--env", "HalfCheetah-v4", "--env-kwargs", "reset_noise_scale:-1"], 2,
     "reset_noise_scale:-1: ValueError"),
    (["train", "--env", ENV, "--num-envs", "2", "--obs-norm-every", "1"], 1,
     "obs_norm_every > 0 is not supported with worker processes"),
    (["eval", "/nonexistent/model.npz"], 2, "does not exist"),
    (["info", "/nonexistent/model.npz"], 2, "does not exist"),
    (["predict", "/nonexistent/model.npz"], 2, "does not exist"),
])
def test_bad_inputs(tmp_path, args, code, match):
    if args[0] == "train":
        args += ["--out", str(tmp_path / "x")]
    r = run(*args)
    assert_one_line_error(r, code, match)
    assert not (tmp_path / "x").exists()


FAILS_LATER = """
import gymnasium as gym
import numpy as np


class FailsLater(gym.Env):
    observation_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float64)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t = getattr(self, "t", 0)
        return np.zeros(3), {}

    def step(self, action):
        self.t += 1
        if self.t > 300:
            raise RuntimeError("the simulator broke")
        return np.zeros(3), 0.0, False, self.t % 50 == 0, {}


gym.register("FailsLater-v0", entry_point=FailsLater)
"""


def test_a_run_that_fails_before_its_first_checkpoint_leaves_no_folder(tmp_path, monkeypatch):
    """config.json and progress.csv without a model.npz could be neither resumed ("no
    checkpoint") nor started again ("exists"): the folder the command made goes."""
    (tmp_path / "fails_later.py").write_text(FAILS_LATER)
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    r = run("train", "--env", "fails_later:FailsLater-v0", "--steps", 1000, "--out", "runs/f",
            *FAST)
    assert isinstance(r.exception, RuntimeError), r.output
    assert not (tmp_path / "runs" / "f").exists()
    # and the same command then starts afresh (here: fails the same way, no "exists")
    r = run("train", "--env", "fails_later:FailsLater-v0", "--steps", 1000, "--out", "runs/f",
            *FAST)
    assert isinstance(r.exception, RuntimeError) and "exists" not in r.output


def test_bad_model_files(tmp_path, trained):
    data = (trained / "model.npz").read_bytes()
    (tmp_path / "trunc.npz").write_bytes(data[: len(data) // 3])
    (tmp_path / "junk.npz").write_bytes(os.urandom(300))
    for name in ("trunc.npz", "junk.npz"):
        for cmd in (["info"], ["eval"], ["predict"]):
            assert_one_line_error(run(*cmd, tmp_path / name, input=""), 1, "corrupt or truncated")


def test_model_that_does_not_fit_env(trained):
    r = run("eval", trained / "model.npz", "--env", "HalfCheetah-v4", "--episodes", 1,
            "--other-env")
    assert_one_line_error(r, 1, "does not fit")
    r = run("eval", trained / "model.npz", "--env", "Nope-v0", "--other-env")
    assert_one_line_error(r, 2, "unknown env id")


def test_eval_on_another_env_than_the_models_is_refused(trained):
    """A model evaluated on a task it was not trained on gives a number that means
    nothing, even where the shapes fit: refused unless asked for."""
    r = run("eval", trained / "model.npz", "--env", "InvertedPendulum-v5", "--episodes", 1)
    assert_one_line_error(r, 2, "trained on InvertedPendulum-v4, not InvertedPendulum-v5")
    r = run("eval", trained / "model.npz", "--env", "InvertedPendulum-v5", "--episodes", 1,
            "--other-env")
    assert r.exit_code == 0, r.output
    assert r.output.startswith("InvertedPendulum-v5: mean return")


def test_a_run_folder_stands_for_its_delivered_model(trained, tmp_path):
    """A run folder is its best_model.npz (the best deterministic evaluation), said in
    one line on stderr; without one (no --eval-every) its model.npz; an empty folder is a
    one-line error."""
    import shutil
    assert (trained / "best_model.npz").is_file()
    r = CliRunner().invoke(main, ["eval", str(trained), "--episodes", "1", "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["model"] == str(trained / "best_model.npz")
    assert r.stderr.count("\n") == 1 and "best_model.npz" in r.stderr and "the last" in r.stderr
    assert run("info", trained).exit_code == 0
    last_only = tmp_path / "last-only"
    last_only.mkdir()
    shutil.copy(trained / "model.npz", last_only / "model.npz")
    r = CliRunner().invoke(main, ["eval", str(last_only), "--episodes", "1", "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["model"] == str(last_only / "model.npz") and r.stderr == ""
    (tmp_path / "empty").mkdir()
    r = run("eval", tmp_path / "empty")
    assert_one_line_error(r, 2, "without a model.npz")


def test_predict_on_an_exported_blob_says_what_it_is(trained, tmp_path):
    blob = tmp_path / "policy.bin"
    r = run("export", trained / "model.npz", "--output", blob)
    assert r.exit_code == 0, r.output
    r = run("predict", blob, input="0 0 0 0\n")
    assert_one_line_error(r, 1, "exported for a board")
    assert "pickle" not in r.output


def test_eval_json_has_lengths_and_falls(trained):
    r = run("eval", trained / "model.npz", "--episodes", 3, "--json")
    d = json.loads(r.output)
    assert len(d["lengths"]) == len(d["returns"]) == 3
    assert all(isinstance(n, int) and 1 <= n <= 1000 for n in d["lengths"])
    assert d["mean_length"] == pytest.approx(np.mean(d["lengths"]))
    assert d["falls"] == sum(n < 1000 for n in d["lengths"])  # InvertedPendulum: 1000-step limit
    r = run("eval", trained / "model.npz", "--episodes", 3)
    assert f"{d['falls']} ended early" in r.output


def test_train_eval_every_end_to_end(tmp_path):
    out = tmp_path / "ev"
    r = run("train", "--env", ENV, "--steps", 1500, "--out", out, "--eval-every", 1000,
            "--eval-episodes", 2, *FAST)
    assert r.exit_code == 0, r.output
    with open(out / "progress.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == PROGRESS_COLUMNS
    evaluated = [int(x["env_steps"]) for x in rows if x["eval_return"] != ""]
    assert evaluated == [1000, 1500]  # the first multiple, and the end
    assert rows[0]["eval_std"] == rows[0]["eval_falls"] == rows[0]["eval_length"] == ""
    best = max((x for x in rows if x["eval_return"]), key=lambda x: float(x["eval_return"]))
    assert (out / "best_model.npz").exists()
    assert "best deterministic eval return" in r.output and "best_model.npz" in r.output
    # the logged evaluation is what `hdpg eval` of best_model.npz plays (seeds 0, 1)
    d = json.loads(run("eval", out / "best_model.npz", "--episodes", 2, "--json").output)
    assert d["steps_trained"] == int(best["env_steps"])
    assert d["mean_return"] == pytest.approx(float(best["eval_return"]), rel=1e-5)
    assert d["falls"] == int(best["eval_falls"])
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["eval"] == {"every": 1000, "episodes": 2, "seed": 0}
    # --eval-every 0: no evaluation, no best model, nothing said about one
    out0 = tmp_path / "noev"
    r = run("train", "--env", ENV, "--steps", 1000, "--out", out0, "--eval-every", 0, *FAST)
    assert r.exit_code == 0, r.output
    assert not (out0 / "best_model.npz").exists() and "best" not in r.output
    with open(out0 / "progress.csv", newline="") as f:
        assert all(x["eval_return"] == "" for x in csv.DictReader(f))


def test_eval_int16(trained):
    r = run("eval", trained / "model.npz", "--episodes", 1, "--precision", "int16", "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["precision"] == "int16"


def test_eval_and_predict_play_the_precision_the_model_was_trained_in(tmp_path):
    """An int16-trained run: `hdpg eval` gives the return of the run's own evaluation
    (5 episodes, seeds 0-4, in int16), `hdpg predict` prints the int16 lines, both
    unless --precision says otherwise, and `hdpg info` shows the precision."""
    out = tmp_path / "q"
    r = run("train", "--env", ENV, "--steps", 1000, "--out", out, "--precision", "int16",
            "--eval-every", 1000, "--eval-episodes", 5, *FAST)
    assert r.exit_code == 0, r.output
    with open(out / "progress.csv", newline="") as f:
        own = float(list(csv.DictReader(f))[-1]["eval_return"])
    d = json.loads(run("eval", out, "--episodes", 5, "--json").stdout)   # the best model's
    assert d["precision"] == "int16" and d["mean_return"] == pytest.approx(own, abs=1e-9)
    f32 = json.loads(run("eval", out, "--episodes", 5, "--json", "--precision", "float32").stdout)
    assert f32["precision"] == "float32"
    obs = "\n".join(" ".join(f"{v:.6f}" for v in row)
                     for row in np.random.default_rng(1).standard_normal((20, 4)) * 0.2) + "\n"
    lines = run("predict", out / "model.npz", input=obs).output
    assert lines == run("predict", out / "model.npz", "--precision", "int16", input=obs).output
    assert lines != run("predict", out / "model.npz", "--precision", "float32", input=obs).output
    assert "precision:      int16" in run("info", out).output
    assert json.loads(run("info", out, "--json").stdout)["precision"] == "int16"


def test_sigint_checkpoints_and_resumes(tmp_path):
    out = tmp_path / "sig"
    cmd = [sys.executable, "-m", "hdpg.cli.main", "train", "--env", ENV, "--steps", "10000000",
           "--out", str(out), "--dim", "32", "--update-every", "1000"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path)  # not the checkout: see test_help_is_light
    deadline = time.time() + 60
    while time.time() < deadline:
        p = out / "progress.csv"
        if p.exists() and len(p.read_text().splitlines()) >= 3:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert "resume with: hdpg train" in err and "--resume" in err
    r = run("info", out / "model.npz", "--json")
    steps = json.loads(r.output)["steps_trained"]
    assert steps >= 2000 and steps % 1000 == 0
    with open(out / "progress.csv") as f:
        n_rows = len(list(csv.DictReader(f)))
    assert n_rows * 1000 >= steps
    r = run("train", "--env", ENV, "--steps", steps + 1000, "--out", out, "--resume",
            "--dim", "32", "--update-every", "1000", "--quiet")
    assert r.exit_code == 0, r.output
    assert json.loads(run("info", out / "model.npz", "--json").output)["steps_trained"] == \
        steps + 1000


def test_train_num_envs_async(tmp_path):
    out = tmp_path / "vec"
    r = run("train", "--env", ENV, "--steps", 1000, "--num-envs", 2, "--out", out, *FAST)
    assert r.exit_code == 0, r.output
    d = json.loads(run("info", out / "model.npz", "--json").output)
    assert d["steps_trained"] == 1000 and d["updates"] == 2
    assert json.loads((out / "config.json").read_text())["num_envs"] == 2


def test_resume_drops_progress_rows_past_the_checkpoint(tmp_path):
    """After a kill between a progress row and the next checkpoint (or mid-row),
    --resume keeps progress.csv consistent with model.npz."""
    out = tmp_path / "kill"
    assert run("train", "--env", ENV, "--steps", 1000, "--out", out, *FAST).exit_code == 0
    with open(out / "progress.csv", "a") as f:
        f.write("1500,9.9,1,1,0.6,3,1,0,0,0,2,0.1\n1800,9")  # rows the checkpoint lacks
    r = run("train", "--env", ENV, "--steps", 1500, "--out", out, "--resume", *FAST)
    assert r.exit_code == 0, r.output
    with open(out / "progress.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(float(x["env_steps"])) for x in rows] == [500, 1000, 1500]
    assert float(rows[-1]["wall_s"]) < 9.9


def test_sigkill_leaves_a_loadable_checkpoint(tmp_path):
    """Kill -9 at arbitrary moments of a run that checkpoints every update: the model
    file is always the last complete checkpoint, never half a file."""
    from hdpg import HDPG
    out = tmp_path / "k9"
    cmd = [sys.executable, "-m", "hdpg.cli.main", "train", "--env", ENV, "--steps", "10000000",
           "--out", str(out), "--dim", "64", "--update-every", "200", "--epochs", "1",
           "--critic-epochs", "1", "--minibatch-size", "200", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path)  # not the checkout: see test_help_is_light
    deadline = time.time() + 120
    while not (out / "model.npz").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.01)
    err = proc.stderr.read() if proc.poll() is not None else ""
    assert (out / "model.npz").exists(), f"no first checkpoint: {proc.poll()} {err}"
    rng = np.random.default_rng(0)
    for _ in range(5):
        time.sleep(float(rng.uniform(0.0, 0.05)))
        HDPG.load(out / "model.npz")  # readable while being rewritten
    time.sleep(float(rng.uniform(0.0, 0.05)))
    proc.kill()
    proc.wait(timeout=30)
    model = HDPG.load(out / "model.npz")
    assert model.num_timesteps % 200 == 0 and model.num_timesteps > 0
    # a temporary file the kill left behind is removed when the run resumes
    r = run("train", "--env", ENV, "--steps", model.num_timesteps + 200, "--out", out, "--resume",
            "--dim", "64", "--update-every", "200", "--quiet")
    assert r.exit_code == 0, r.output
    assert not [f for f in os.listdir(out) if f.startswith(".tmp-")]


class _NanEnv:
    """Made by gym.make via the registry: observations turn NaN after 300 steps."""

    def __new__(cls):
        import gymnasium as gym

        class NanEnv(gym.Env):
            observation_space = gym.spaces.Box(-np.inf, np.inf, (3,), np.float64)
            action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

            def reset(self, seed=None, options=None):
                super().reset(seed=seed)
                self.t = 0
                return np.zeros(3), {}

            def step(self, a):
                self.t += 1
                obs = np.full(3, np.nan if self.t > 300 else 0.1)
                return obs, 0.0, False, self.t >= 1000, {}
        return NanEnv()


def test_train_nan_observation_is_one_line(tmp_path):
    import gymnasium as gym
    if "HdpgNanToy-v0" not in gym.registry:
        gym.register("HdpgNanToy-v0", entry_point=_NanEnv)
    r = run("train", "--env", "HdpgNanToy-v0", "--steps", 2000, "--out", tmp_path / "n", *FAST)
    assert_one_line_error(r, 1, "NaN or inf")


def test_out_that_cannot_be_a_folder_is_one_line(tmp_path):
    a_file = tmp_path / "file"
    a_file.write_text("x")
    r = run("train", "--env", ENV, "--steps", 500, "--out", a_file / "run", *FAST)
    assert_one_line_error(r, 1, "cannot create the run folder")
    assert a_file.read_text() == "x"


def test_info_describes_an_exported_blob(tmp_path):
    out = tmp_path / "r"
    assert run("train", "--env", ENV, "--steps", 500, "--out", out, "--eval-every", 0,
               *FAST).exit_code == 0
    blob = tmp_path / "p.bin"
    assert run("export", out / "model.npz", "-o", blob).exit_code == 0
    r = run("info", blob, "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    data = blob.read_bytes()
    assert (d["kind"], d["precision"], d["obs_size"], d["action_size"], d["dim"], d["critic"]) \
        == ("exported blob", "int16", 4, 1, 32, True)
    assert d["size_bytes"] == len(data) and d["crc32"] == f"{zlib.crc32(data):08x}"
    r = run("info", blob)
    assert r.exit_code == 0 and "exported blob" in r.output and "Q" in r.output
    (tmp_path / "cut.bin").write_bytes(data[:100])
    assert_one_line_error(run("info", tmp_path / "cut.bin"), 1, "not a valid one")


def test_train_help_is_in_sections():
    out = run("train", "--help").output
    heads = [line for line in out.splitlines() if line.endswith("options:")]
    assert heads == ["Run options:", "Evaluation options:", "Algorithm options:",
                     "Precision options:"]
    algorithm = out.split("Algorithm options:")[1].split("Precision options:")[0]
    assert "--gamma" in algorithm and "--preset" in algorithm
    assert "--n-timesteps" not in algorithm
    assert "-n, --steps, --n-timesteps INTEGER" in out.split("Evaluation options:")[0]
    assert "--tensorboard-log" in out.split("Evaluation options:")[0]


def test_train_writes_tensorboard_scalars(tmp_path):
    pytest.importorskip("tensorboardX")
    out, tb = tmp_path / "run", tmp_path / "tb"
    r = run("train", "--env", ENV, "--steps", 1000, "--out", out, "--tensorboard-log", tb,
            "--eval-every", 0, *FAST)
    assert r.exit_code == 0, r.output
    assert [p.name for p in tb.iterdir()] == ["HDPG_1"]
    assert any(f.name.startswith("events.out.tfevents") for f in (tb / "HDPG_1").iterdir())


def test_tensorboard_log_without_a_writer_is_a_one_line_error(tmp_path, monkeypatch):
    import builtins
    real = builtins.__import__

    def no_writer(name, *args, **kw):
        if name in ("tensorboardX", "torch.utils.tensorboard") or name.startswith("torch"):
            raise ImportError(name)
        return real(name, *args, **kw)
    monkeypatch.setattr(builtins, "__import__", no_writer)
    r = run("train", "--env", ENV, "--out", tmp_path / "x", "--tensorboard-log", tmp_path / "tb")
    assert_one_line_error(r, 2, "hdpg[tensorboard]")


@pytest.mark.parametrize("spelling", ["-n", "--n-timesteps"])
def test_rl_zoo3s_spellings_of_the_step_count(tmp_path, spelling):
    from hdpg import HDPG
    r = run("train", "--env", ENV, spelling, 500, "--out", tmp_path / "z", *FAST)
    assert r.exit_code == 0, r.output
    assert HDPG.load(tmp_path / "z" / "model.npz").num_timesteps == 500
