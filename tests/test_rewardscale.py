"""hdpg/rewardscale.py: the running return statistics against NumPy, raw episode
returns, the returns restarting with the envs."""
from types import SimpleNamespace

import numpy as np
import pytest

from hdpg import HDPG, _learn, kernels
from hdpg.config import HDPGConfig
from hdpg.rewardscale import RewardScaler
from toy_envs import SMALL, pendulumish

kernels.set_num_threads(1)


def train(steps=600, seed=0, **kw):
    return HDPG(pendulumish(), seed=seed, **SMALL, **kw).learn(steps)

# ------------------------------------------------------------------------ reward scaling
def naive_running_returns(rewards, ends, gamma):
    """The running discounted return per env after every step, by the definition."""
    T, K = rewards.shape
    out = np.zeros((T, K))
    for k in range(K):
        ret = 0.0
        for t in range(T):
            ret = ret * gamma + rewards[t, k]
            out[t, k] = ret
            if ends[t, k]:
                ret = 0.0
    return out


def test_reward_scaling_statistics_match_numpy_over_batches():
    """Three updates (batches of 250, 350 and 300 steps of 2 envs): every running
    discounted return goes into the statistics, and each batch is divided by the std of
    all returns up to and including its own."""
    rng = np.random.default_rng(0)
    T, K, gamma, n, m, D = 900, 2, 0.9, 3, 1, 8
    rewards = rng.normal(3.0, 2.0, (T, K))
    ends = rng.random((T, K)) < 0.03
    ref = naive_running_returns(rewards, ends, gamma)
    cfg = HDPGConfig(gamma=gamma, reward_scale="return_std", reward_clip=0.8, epochs=1,
                     critic_epochs=1)
    learner = _learn.Learner(cfg, n, m, D, K, 350)
    sc = RewardScaler()
    state = dict(Ct=np.zeros((m, D), np.float32), adam_m=np.zeros((m, D), np.float32),
                 adam_v=np.zeros((m, D), np.float32), log_sigma=np.zeros(m),
                 sigma=np.ones(m, np.float32), sigma_m=np.zeros(m), sigma_v=np.zeros(m),
                 steps=np.zeros(2, np.int64), M_re=np.zeros(D, np.float32),
                 M_im=np.zeros(D, np.float32), obs_mean=np.zeros(n), obs_var=np.ones(n),
                 obs_count=np.zeros(1), obs_mean32=np.zeros(n, np.float32),
                 obs_inv_std32=np.ones(n, np.float32), ret_running=sc.returns_for(K),
                 ret_stats=sc.stats_array, rng=np.zeros(2, np.uint64))
    for part in np.array_split(np.arange(T), [250, 600]):
        t, N = part.size, part.size * K
        batch = SimpleNamespace(
            T=t, K=K, cos=np.ones((N, D), np.float32), sin=np.zeros((N, D), np.float32),
            actions=np.zeros((N, m), np.float32), logp=np.zeros(N, np.float32),
            values=np.zeros(N, np.float32), rewards=np.ascontiguousarray(rewards[part]),
            terminated=np.ascontiguousarray(ends[part]), truncated=np.zeros((t, K), bool),
            trunc_values=np.zeros((t, K)), last_values=np.zeros(K), raw_obs=np.zeros((N, n)),
            merged_rows=0)
        out = learner.update(state, batch, 0.0)
        seen = ref[:part[-1] + 1]
        assert out["reward_std"] == pytest.approx(np.sqrt(seen.var() + 1e-8), rel=1e-10)
    mean, var, count = sc.stats()
    assert count == T * K
    assert mean == pytest.approx(ref.mean(), rel=1e-12)
    assert var == pytest.approx(ref.var(), rel=1e-10)
    assert sc.returns[0] == (0.0 if ends[-1, 0] else pytest.approx(ref[-1, 0], rel=1e-12))


def test_reward_scaling_keeps_raw_episode_returns():
    """The first batch is collected identically with and without scaling (C = 0): the
    episode returns, hence mean_return_100, are the raw ones."""
    raw = HDPG(pendulumish(), seed=1, **SMALL).learn(200)
    scaled = HDPG(pendulumish(), seed=1, reward_scale="return_std", **SMALL).learn(200)
    assert list(scaled.recent_returns) == list(raw.recent_returns)
    assert scaled.mean_return_100 > 100
    assert scaled.last_stats["reward_std"] > 10
    assert np.abs(scaled.critic.M_re).max() < np.abs(raw.critic.M_re).max() / 5


def test_reward_scaler_restarts_returns_when_the_envs_reset(tmp_path):
    model = train(400, reward_scale="return_std")
    model.save(tmp_path / "m.npz")
    loaded = HDPG.load(tmp_path / "m.npz")
    np.testing.assert_array_equal(loaded.reward_scaler.returns, model.reward_scaler.returns)
    assert loaded.reward_scaler.stats() == model.reward_scaler.stats()
    loaded.set_env(pendulumish())
    loaded.learn(200)  # the envs are reset: the running returns start again from 0
    assert loaded.reward_scaler.stats()[2] == 600
    buf = loaded.collector.buffer
    ends = buf.terminated | buf.truncated
    fresh = naive_running_returns(buf.rewards, ends, loaded.config.gamma)[-1]
    assert loaded.reward_scaler.returns[0] == pytest.approx(0.0 if ends[-1, 0] else fresh[0])
