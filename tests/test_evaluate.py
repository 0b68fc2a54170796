"""hdpg.evaluate (returns, lengths, falls) and EvalCallback (when it evaluates, what it
logs, best_model.npz, and that training does not see it)."""
import math
import os

import gymnasium as gym
import numpy as np
import pytest

from hdpg import HDPG, kernels
from hdpg.callbacks import (EVAL_COLUMNS, CallbackList, CSVLogger, EvalCallback,
                            ProgressBarCallback, make_callback, read_progress)
from hdpg.evaluate import EvalResult, ObservationError, evaluate
from hdpg.modelio import state_of
from hdpg.runfolder import RunFolder

kernels.set_num_threads(1)
ENV = "InvertedPendulum-v4"
TINY = dict(dim=32, update_every=200, epochs=1, critic_epochs=1, minibatch_size=100)


class Toy(gym.Env):
    """Reward 1 per step; an episode reset with seed s falls (terminates) after s % 4 + 1
    steps when s is even, and runs to the time limit of 6 steps when s is odd; at
    seed 10 it terminates exactly at the time limit."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float64)
    action_space = gym.spaces.Box(-3.0, 3.0, (1,), np.float32)

    def __init__(self, nan_at=None, rewards=None):
        self.nan_at, self.rewards, self.seeds = nan_at, list(rewards or []), []

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.seeds.append(seed)
        self.s, self.t = seed, 0
        return np.zeros(4), {}

    def step(self, action):
        self.t += 1
        obs = np.full(4, np.nan if self.t == self.nan_at else 0.0)
        if self.rewards:  # scripted: one step, this reward
            return obs, float(self.rewards.pop(0)), False, True, {}
        falls_at = 6 if self.s == 10 else (self.s % 4 + 1 if self.s % 2 == 0 else None)
        return obs, 1.0, self.t == falls_at, self.t >= 6, {}


def zero_policy(rows):
    return np.zeros((rows.shape[0], 1))


# ------------------------------------------------------------------ evaluate
def test_evaluate_counts_returns_lengths_and_falls():
    env = Toy()
    res = evaluate(zero_policy, env, 5, seed=2)
    assert env.seeds == [2, 3, 4, 5, 6]  # episode i reset with seed + i
    assert res.lengths == (3, 6, 1, 6, 3) and res.returns == (3.0, 6.0, 1.0, 6.0, 3.0)
    assert res.terminated == (True, False, True, False, True) and res.falls == 3
    assert res.mean == pytest.approx(3.8) and res.std == pytest.approx(np.std(res.returns))
    assert res.mean_length == pytest.approx(3.8) and res.episodes == 5 and res.seed == 2
    d = res.to_dict()
    assert d["lengths"] == [3, 6, 1, 6, 3] and d["falls"] == 3 and d["mean_return"] == res.mean
    # terminated at the time limit's step is still a fall: the env ended it
    assert evaluate(zero_policy, Toy(), 1, seed=10).terminated == (True,)
    assert evaluate(zero_policy, Toy(), 1, seed=1).falls == 0


def test_evaluate_refuses_nan_observations_and_bad_counts():
    with pytest.raises(ObservationError, match="episode 0: .*NaN or inf"):
        evaluate(zero_policy, Toy(nan_at=2), 1, seed=1)
    with pytest.raises(ValueError, match="episodes"):
        evaluate(zero_policy, Toy(), 0)


def test_evaluate_with_a_model_policy_is_repeatable():
    model = HDPG(ENV, seed=0, **TINY)
    env = gym.make(ENV)
    a = evaluate(model.policy("float32"), env, 2, seed=7)
    b = evaluate(model.policy("float32"), env, 2, seed=7)
    env.close()
    assert a == b and isinstance(a, EvalResult)
    assert all(length < 1000 for length in a.lengths) and a.falls == 2  # untrained: it falls


# ------------------------------------------------------------- EvalCallback
def test_eval_callback_evaluates_at_multiples_and_at_the_end():
    model = HDPG(ENV, seed=0, **TINY)
    ev = EvalCallback(eval_every=500, n_eval_episodes=1)
    model.learn(1300, callback=ev)  # updates at 200, 400, ..., 1200, 1300
    assert [s for s, _ in ev.evaluations] == [600, 1000, 1300]
    assert ev._env is None  # the env it made is closed at the end
    # a later learn() (as a resume) continues on absolute multiples: 1500, 2000
    ev2 = EvalCallback(eval_every=500, n_eval_episodes=1, eval_at_end=False)
    model.learn(700, callback=ev2)  # 1500, 1700, 1900, 2000
    assert [s for s, _ in ev2.evaluations] == [1500, 2000]
    # an update that passes two multiples evaluates once
    ev3 = EvalCallback(eval_every=100, n_eval_episodes=1, eval_at_end=False)
    model.learn(400, callback=ev3)
    assert [s for s, _ in ev3.evaluations] == [2200, 2400]
    with pytest.raises(ValueError, match="eval_every"):
        EvalCallback(eval_every=0)


def test_eval_stats_land_in_the_same_csv_row(tmp_path):
    path = tmp_path / "progress.csv"
    model = HDPG(ENV, seed=0, **TINY)
    ev = EvalCallback(eval_every=400, n_eval_episodes=2, seed=3)
    log = CSVLogger(path)
    cb = make_callback([log, ev], progress_bar=True)  # the eval callback goes first
    assert [type(c) for c in cb.callbacks] == [EvalCallback, ProgressBarCallback, CSVLogger]
    model.learn(1000, callback=cb)
    rows = read_progress(path)
    evaluated = {s: r for s, r in ev.evaluations}
    assert sorted(evaluated) == [400, 800, 1000]
    for row in rows:
        res = evaluated.get(row["env_steps"])
        if res is None:
            assert all(row[c] is None for c in EVAL_COLUMNS), row
            continue
        assert row["eval_return"] == pytest.approx(res.mean, rel=1e-5)
        assert row["eval_std"] == pytest.approx(res.std, rel=1e-5, abs=1e-9)
        assert row["eval_falls"] == res.falls and isinstance(row["eval_falls"], int)
        assert row["eval_length"] == pytest.approx(res.mean_length, rel=1e-5)
        assert row["eval_s"] >= 0
    # episodes reset with seed + i, as `hdpg eval --seed 3` would
    env = gym.make(ENV)
    assert evaluate(model.policy("float32"), env, 2, seed=3) == ev.last_result
    env.close()


def test_best_model_is_written_only_on_improvement(tmp_path):
    best = tmp_path / "best_model.npz"
    model = HDPG(ENV, seed=0, **TINY)
    saved, told = [], []
    real_save = model.save
    model.save = lambda p: (saved.append((os.fspath(p), model.num_timesteps)), real_save(p))
    env = Toy(rewards=[5, 3, 7, 7, 9])
    ev = EvalCallback(env, eval_every=200, n_eval_episodes=1, best_model_path=best,
                      callback_on_new_best=lambda m, s: told.append(s["eval_return"]))
    model.learn(1000, callback=ev)
    assert [r.mean for _, r in ev.evaluations] == [5, 3, 7, 7, 9]
    assert saved == [(os.fspath(best), 200), (os.fspath(best), 600), (os.fspath(best), 1000)]
    assert told == [5, 7, 9] and ev.best_mean_reward == 9 and ev.best_timesteps == 1000
    assert HDPG.load(best).num_timesteps == 1000
    # a best passed in (a resumed run's) is beaten only by a better one; False stops
    ev = EvalCallback(Toy(rewards=[8, 10, 11]), eval_every=200, n_eval_episodes=1,
                      best_model_path=best, best_mean_reward=9.0,
                      callback_on_new_best=lambda m, s: False)
    saved.clear()
    model.learn(1000, callback=ev)
    assert saved == [(os.fspath(best), 1400)] and model.num_timesteps == 1400


def params(model):
    arrays, meta = state_of(model)
    return {k: np.array(v) for k, v in arrays.items()}, meta


@pytest.mark.parametrize("precision, deterministic",
                         [("float32", True), ("int16", True), ("float32", False)])
def test_training_is_bit_identical_with_and_without_evaluation(tmp_path, precision,
                                                               deterministic):
    runs = []
    for with_eval in (False, True):
        model = HDPG(ENV, seed=3, precision=precision, **TINY)
        cb = [EvalCallback(eval_every=200, n_eval_episodes=2,
                           deterministic=deterministic)] if with_eval else []
        model.learn(1000, callback=cb)
        if with_eval:
            assert len(cb[0].evaluations) == 5
        path = tmp_path / f"{precision}-{deterministic}-{with_eval}.npz"
        model.save(path)
        runs.append(np.load(path))
    a, b = runs
    assert a.files == b.files
    for k in a.files:
        assert a[k].dtype == b[k].dtype and a[k].tobytes() == b[k].tobytes(), k


def test_nan_in_the_eval_env_says_so():
    model = HDPG(ENV, seed=0, **TINY)
    with pytest.raises(ObservationError, match="evaluation at 200 steps, episode 0: .*NaN"):
        model.learn(400, callback=EvalCallback(Toy(nan_at=1), eval_every=200, seed=1))
    assert model.num_timesteps == 200


def test_the_progress_line_shows_the_last_evaluation():
    import io
    from types import SimpleNamespace
    out = io.StringIO()
    bar = ProgressBarCallback(out)
    model = SimpleNamespace(num_timesteps=0)
    bar.init_callback(model)
    bar.on_training_start(1000)
    stats = dict(episodes=10, mean_return_100=5.0, sigma=0.5)
    for steps, extra in ((500, dict(eval_return=12.25, eval_falls=2)), (1000, {})):
        model.num_timesteps = steps
        bar.on_update(dict(stats, env_steps=steps, **extra))
    bar.on_training_end()
    assert "eval 12.2, 2 fell" in out.getvalue().splitlines()[-1]  # remembered after it


def test_eval_callback_refuses_a_model_without_env_id():
    model = HDPG(ENV, seed=0, **TINY)
    model.env_id = None
    with pytest.raises(ValueError, match="names no env id"):
        model.learn(200, callback=EvalCallback(eval_every=100))


# ---------------------------------------------------------------- run folder
def test_run_folder_keeps_the_best_across_a_resume(tmp_path):
    run = RunFolder(tmp_path / "run")
    run.create()
    model = HDPG(ENV, seed=0, **TINY)
    run.train(model, 800, eval_every=400, eval_episodes=1)
    rows = read_progress(run.progress_path)
    assert [r["env_steps"] for r in rows if r["eval_return"] is not None] == [400, 800]
    best = run.best_eval()
    assert best["eval_return"] == max(r["eval_return"] for r in rows if r["eval_return"])
    assert HDPG.load(run.best_model_path).num_timesteps == best["env_steps"]
    # a best no evaluation can beat, as if an earlier part of the run had reached it
    text = open(run.progress_path).read().splitlines()
    header = text[0].split(",")
    cells = text[1].split(",")
    cells[header.index("eval_return")] = "1e9"
    with open(run.progress_path, "w") as f:
        f.write("\n".join([text[0], ",".join(cells)] + text[2:]) + "\n")
    before = open(run.best_model_path, "rb").read()
    run.train(run.load(), 1600, eval_every=400, eval_episodes=1)
    assert open(run.best_model_path, "rb").read() == before
    assert run.best_eval()["eval_return"] == 1e9
    # without that row the best is the real one again, and the next better model replaces it
    with open(run.progress_path, "w") as f:
        f.write("\n".join(text) + "\n")
    assert run.best_eval()["eval_return"] == best["eval_return"]
    run.train(run.load(), 2000, eval_every=400, eval_episodes=1)
    best = run.best_eval()
    assert HDPG.load(run.best_model_path).num_timesteps == best["env_steps"]
    assert math.isfinite(best["eval_return"])


def test_run_folder_without_evaluation_has_no_best_model(tmp_path):
    run = RunFolder(tmp_path / "run")
    run.create()
    run.train(HDPG(ENV, seed=0, **TINY), 400)
    assert not os.path.exists(run.best_model_path) and run.best_eval() is None
    assert isinstance(make_callback([print]), CallbackList)
