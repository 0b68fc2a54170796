"""hdpg/collect.py and hdpg/workers.py: a batch's flags, the truncation bootstrap, the stored
log-probabilities, vector envs in every autoreset mode, worker processes, the in-batch
normaliser merge."""
import gymnasium as gym
import numpy as np
import pytest

from hdpg import HDPG, kernels
from hdpg.errors import ObservationError
from toy_envs import SMALL, ToyEnv, collect_batch, toy

kernels.set_num_threads(1)


def test_collection_flags_and_truncation_bootstrap():
    env = toy(max_steps=30, terminate_at=None)
    model = HDPG(env, seed=3, **SMALL)
    model.learn(200)  # one update, so that V is non-zero
    buf = collect_batch(model)
    trunc_steps = np.flatnonzero(buf.truncated[:, 0])
    assert len(trunc_steps) >= 6 and not buf.terminated.any()
    assert np.all(np.diff(trunc_steps) == 30)
    t = trunc_steps[0]
    assert buf.trunc_values[t, 0] != 0.0
    assert buf.trunc_values[t, 0] != buf.values[t + 1]  # not the next episode's first state


def test_truncation_bootstrap_is_value_of_final_observation():
    env = ToyEnv(truncate_at=40)
    model = HDPG(env, seed=4, **SMALL)
    model.learn(200)
    env.finals.clear()
    buf = collect_batch(model)
    steps = np.flatnonzero(buf.truncated[:, 0])
    assert len(steps) == len(env.finals) >= 4
    # the critic of this batch (frozen during collection) applied to each final observation
    for t, final in zip(steps, env.finals):
        norm = model.normalizer  # clip((obs - mean)/std, ±clip) in float32, as the act kernel
        s = np.clip((final.reshape(1, -1).astype(np.float32) - norm.mean32) * norm.inv_std32,
                    -norm.clip, norm.clip).astype(np.float32)
        c, si = model.encoder.encode(s)
        v = kernels.critic_value(c, si, model.critic.M_re, model.critic.M_im)
        assert buf.trunc_values[t, 0] == pytest.approx(float(v[0]), rel=1e-5, abs=1e-6)


def test_collection_termination():
    model = HDPG(toy(terminate_at=7), seed=0, **SMALL)
    model.learn(200)
    buf = model.collector.buffer
    assert np.array_equal(np.flatnonzero(buf.terminated[:, 0]) % 7, np.full(28, 6))
    assert not buf.truncated.any() and not buf.trunc_values.any()
    assert model.episodes == 28
    assert model.recent_returns and len(model.recent_returns) == 28


def test_stored_logp_matches_kernel_at_unchanged_policy():
    model = HDPG(toy(), seed=1, **SMALL)
    model.learn(200)
    buf = collect_batch(model)
    lp = np.zeros(buf.N, np.float32)
    kernels.actor_grad(buf.cos, buf.actions, buf.logp, np.ones(buf.N, np.float32),
                       model.actor.C, model.actor.sigma32, 0.2, logp_out=lp)
    np.testing.assert_allclose(lp, buf.logp, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(buf.actions, buf.mu + buf.noise, rtol=1e-6)


def test_vector_env_same_step_autoreset():
    fns = [lambda: toy(max_steps=25)] * 2
    venv = gym.vector.SyncVectorEnv(fns, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    model = HDPG(venv, seed=0, **SMALL)
    model.learn(400)
    assert model.num_timesteps == 400 and model.num_updates == 2
    buf = model.collector.buffer
    assert buf.K == 2 and buf.T == 100
    assert buf.truncated.sum() == 8 and np.all(buf.trunc_values[buf.truncated] != 0)
    obs = np.zeros((5, 3))
    a, _ = model.predict(obs, deterministic=True)
    assert a.shape == (5, 2)


@pytest.mark.parametrize("env_id, episodes", [("InvertedPendulum-v4", 20),  # terminations
                                             ("Pendulum-v1", 10)])  # 200-step truncations
def test_vector_env_autoreset_modes_give_the_same_batches(env_id, episodes):
    """gymnasium's DISABLED and NEXT_STEP autoreset (gymnasium's default: the step after an
    end would spend its action on the reset) give the batches, and the model, of SAME_STEP
    bit for bit: the collector resets the ended envs itself, right after their end, and
    each sub-env's reset draws from its own generator in every mode."""
    kw = dict(dim=32, seed=0, update_every=500, minibatch_size=100, epochs=2, critic_epochs=2)
    models = []
    for mode in (gym.vector.AutoresetMode.SAME_STEP, gym.vector.AutoresetMode.DISABLED,
                 gym.vector.AutoresetMode.NEXT_STEP):
        env = gym.make_vec(env_id, 2, vectorization_mode="sync",
                           vector_kwargs=dict(autoreset_mode=mode))
        models.append(HDPG(env, **kw).learn(2000))
    same = models[0].collector.buffer
    for m in models[1:]:
        buf = m.collector.buffer
        for name in ("raw_obs", "actions", "rewards", "terminated", "truncated", "trunc_values",
                     "last_values"):
            np.testing.assert_array_equal(getattr(buf, name), getattr(same, name), err_msg=name)
        np.testing.assert_array_equal(m.actor.C, models[0].actor.C)
        np.testing.assert_array_equal(m.critic.M_re, models[0].critic.M_re)
        assert m.episodes == models[0].episodes >= episodes
    for m in models:
        m.env.close()


def test_obs_norm_every_merges_during_the_batch():
    """obs_norm_every = k: the statistics take the batch's rows k at a time while it is
    collected, the update merges the rest (all of them by the end), and the run is
    still deterministic."""
    runs = []
    for _ in range(2):
        m = HDPG(toy(max_steps=30), seed=0, obs_norm_every=7, **SMALL)
        seen = []
        orig = m.normalizer.update
        m.normalizer.update = lambda b, seen=seen, orig=orig: (seen.append(np.array(b)),
                                                               orig(b))[1]
        m.learn(400)
        allobs = np.concatenate(seen)
        # two batches of 200: 28 merges of 7 while each is collected, then the update
        # merges its last 4 rows
        assert len(allobs) == 2 * 196 and m.normalizer.count == 400
        assert [len(b) for b in seen[:3]] == [7, 7, 7]  # merged during the first batch
        runs.append(m.actor.C.copy())
    np.testing.assert_array_equal(runs[0], runs[1])
    m0 = HDPG(toy(max_steps=30), seed=0, **SMALL).learn(400)
    assert not np.array_equal(m0.actor.C, runs[0])  # the option changes the normalisation
    with pytest.raises(ValueError, match="obs_norm_every"):
        HDPG(toy(), seed=0, obs_norm_every=-1, **SMALL)


@pytest.mark.parametrize("precision", ["float32", "int16"])
def test_worker_processes_match_sync_vector_env(precision):
    """--num-envs K runs K worker processes; the batches, and so the model, are the
    same as gymnasium's SyncVectorEnv with same-step autoreset and the same seed, in
    float32 and in int16 (the workers run the int16 forward pass: they once ran the
    float32 one for an int16 model)."""
    from hdpg.agent import make_env
    if precision == "int16":
        pytest.importorskip("hdpg._q15")
    kw = dict(dim=64, update_every=500, minibatch_size=100, epochs=2, critic_epochs=2,
              precision=precision)
    a = HDPG("InvertedPendulum-v4", seed=3, num_envs=2, **kw)
    a.learn(2000)
    b = HDPG(make_env("InvertedPendulum-v4", 2, "sync"), seed=3, **kw)
    b.learn(2000)
    np.testing.assert_array_equal(a.actor.C, b.actor.C)
    np.testing.assert_array_equal(a.critic.M_re, b.critic.M_re)
    np.testing.assert_array_equal(a.collector.buffer.cos, b.collector.buffer.cos)
    assert a.episodes == b.episodes  # (the last-100 window is ordered env by env here)
    procs = list(a.env.procs)
    a.close()
    b.close()
    assert not any(p.is_alive() for p in procs)


def test_worker_nan_observation():
    import gymnasium as gym
    from hdpg.workers import WorkerPool
    if "HdpgToyNan-v0" not in gym.registry:
        gym.register("HdpgToyNan-v0", entry_point=lambda: ToyEnv(nan_at=120))
    pool = WorkerPool("HdpgToyNan-v0", 2)
    model = HDPG(pool, seed=0, **SMALL)
    with pytest.raises(ObservationError, match="NaN"):
        model.learn(400)
    pool.close()


def test_episode_returns_are_the_envs_own_under_a_reward_wrapper():
    """With gymnasium's RecordEpisodeStatistics inside a reward wrapper, the returns HDPG
    logs are the wrapper's record of the env's rewards, not the sums of the scaled
    rewards it trains on; without such a wrapper, its own sums (the same numbers)."""
    def wrapped():
        inner = gym.wrappers.RecordEpisodeStatistics(toy(max_steps=30))
        return inner, gym.wrappers.TransformReward(inner, lambda r: 100.0 * r)
    inner, env = wrapped()
    model = HDPG(env, seed=0, **SMALL).learn(400)
    assert [ep["r"] for ep in model.ep_info_buffer] == pytest.approx(list(inner.return_queue))
    assert [ep["l"] for ep in model.ep_info_buffer] == list(inner.length_queue) == [30] * 13
    plain = HDPG(toy(max_steps=30), seed=0, **SMALL).learn(400)
    assert [ep["l"] for ep in plain.ep_info_buffer] == [30] * 13
    assert list(model.recent_returns) == [ep["r"] for ep in model.ep_info_buffer]
