"""The algorithm options of issue 10 (docs/algorithm.md): reward scaling, the least-squares
critic, the natural policy step, the adaptive and the annealed rate. For each: the default
is off, the option changes training, its state round-trips (tests/test_checkpoint.py too),
and its math against a float64 NumPy reference."""
import gymnasium as gym
import numpy as np
import pytest

from hdpg import HDPG, HDPGConfig, kernels
from hdpg.critic import Critic, ridge_fit
from hdpg.natural import mean_kl, natural_step
from hdpg.rewardscale import RewardScaler
from hdpg.update import LR_SCALE_RANGE, adapt_lr_scale

kernels.set_num_threads(1)
SMALL = dict(dim=64, update_every=200, minibatch_size=50, epochs=2, critic_epochs=2)
OPTIONS = {
    "reward_scale": dict(reward_scale="return_std"),
    "lstsq": dict(critic_solver="lstsq"),
    "natural": dict(policy_step="natural"),
    "natural_learned_sigma": dict(policy_step="natural", sigma_mode="learned"),
    "lr_adapt_kl": dict(lr_adapt_kl=0.005),
    "no_lr_anneal": dict(lr_anneal=False),
    "sigma_progress": dict(sigma_mode="progress", sigma_half_life=300.0),
}


class Pendulumish(gym.Env):
    """4-D observations, 2-D actions, rewards of a few hundred (so that scaling matters),
    episodes that terminate after 25 steps or are truncated by a TimeLimit."""

    def __init__(self):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.x = 0, self.np_random.standard_normal(4)
        return self.x.copy(), {}

    def step(self, action):
        self.t += 1
        a = np.asarray(action, np.float64)
        self.x = 0.9 * self.x + 0.1 * np.array([a[0], a[1], a[0] * a[1], a[0] - a[1]])
        return self.x.copy(), float(300.0 - 100.0 * (a - self.x[:2]) @ (a - self.x[:2])), \
            self.t >= 25 and self.x[0] > 0, False, {}


def env():
    return gym.wrappers.TimeLimit(Pendulumish(), 40)


def train(steps=600, seed=0, **kw):
    return HDPG(env(), seed=seed, **SMALL, **kw).learn(steps)


# ------------------------------------------------------------------ defaults and config
def test_defaults_are_todays_algorithm():
    """Every option is off by default but lr_anneal (on since the five-seed runs;
    the paper preset keeps it off)."""
    cfg = HDPGConfig()
    assert (cfg.reward_scale, cfg.critic_solver, cfg.policy_step, cfg.lr_adapt_kl,
            cfg.lr_anneal) == ("none", "eq6", "adam", 0.0, True)
    assert HDPGConfig.preset("paper").lr_anneal is False


@pytest.mark.parametrize("kw, match", [
    (dict(critic_solver="lstsq", precision="int16"), "critic_solver"),
    (dict(policy_step="natural", lr_adapt_kl=0.01), "lr_adapt_kl"),
    (dict(reward_scale="std"), "reward_scale"),
    (dict(reward_clip=0.0), "reward_clip"),
    (dict(critic_ridge=0.0), "critic_ridge"),
    (dict(policy_step="trpo"), "policy_step"),
    (dict(target_kl_step=-1.0), "target_kl_step"),
    (dict(natural_damping=float("inf")), "natural_damping"),
    (dict(lr_adapt_kl=-0.1), "lr_adapt_kl"),
    (dict(lr_anneal=1), "lr_anneal"),
    (dict(sigma_mode="kl"), "sigma_mode"),
])
def test_bad_option_values(kw, match):
    with pytest.raises(ValueError, match=match):
        HDPGConfig(**kw).validate()


@pytest.mark.parametrize("name", sorted(OPTIONS))
def test_each_option_changes_training_and_is_deterministic(name):
    base = train()
    a, b = train(**OPTIONS[name]), train(**OPTIONS[name])
    np.testing.assert_array_equal(a.actor.C, b.actor.C)
    np.testing.assert_array_equal(a.critic.M_re, b.critic.M_re)
    changed = [not np.array_equal(getattr(a, p).M_re if p == "critic" else a.actor.C,
                                  getattr(base, p).M_re if p == "critic" else base.actor.C)
               for p in ("actor", "critic")]
    assert any(changed)
    assert "explained_variance_fit" in a.last_stats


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
    rng = np.random.default_rng(0)
    T, K, gamma = 900, 2, 0.9
    rewards = rng.normal(3.0, 2.0, (T, K))
    ends = rng.random((T, K)) < 0.03
    ref = naive_running_returns(rewards, ends, gamma)
    sc = RewardScaler()
    sc.reset_returns(K)
    scaled = []
    for part in np.array_split(np.arange(T), [250, 600]):  # batches of 250, 350, 300 steps
        scaled.append(sc.scale(rewards[part], ends[part], gamma, clip=0.8))
    mean, var, count = sc.stats()
    assert count == T * K
    assert mean == pytest.approx(ref.mean(), rel=1e-12)
    assert var == pytest.approx(ref.var(), rel=1e-10)
    assert sc.returns[0] == (0.0 if ends[-1, 0] else pytest.approx(ref[-1, 0], rel=1e-12))
    # the last batch is divided by the std of everything up to and including it
    last = np.clip(rewards[600:] / np.sqrt(ref.var() + 1e-8), -0.8, 0.8)
    np.testing.assert_allclose(scaled[-1], last, rtol=1e-10)
    assert np.abs(np.concatenate(scaled)).max() == 0.8  # the clip is reached


def test_reward_scaling_keeps_raw_episode_returns():
    """The first batch is collected identically with and without scaling (C = 0): the
    episode returns, hence mean_return_100, are the raw ones."""
    raw = HDPG(env(), seed=1, **SMALL).learn(200)
    scaled = HDPG(env(), seed=1, reward_scale="return_std", **SMALL).learn(200)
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
    loaded.set_env(env())
    loaded.learn(200)  # the envs are reset: the running returns start again from 0
    assert loaded.reward_scaler.stats()[2] == 600
    buf = loaded.collector.buffer
    ends = buf.terminated | buf.truncated
    fresh = naive_running_returns(buf.rewards, ends, loaded.config.gamma)[-1]
    assert loaded.reward_scaler.returns[0] == pytest.approx(0.0 if ends[-1, 0] else fresh[0])


# ---------------------------------------------------------------------- the lstsq critic
@pytest.mark.parametrize("N, D", [(300, 64), (100, 64), (1, 3)])  # primal, dual, one row
def test_ridge_fit_solves_the_normal_equations(N, D):
    rng = np.random.default_rng(N)
    P = rng.standard_normal((N, 3)) @ rng.standard_normal((3, D)) + rng.uniform(0, 6.3, D)
    c, s = np.cos(P).astype(np.float32), np.sin(P).astype(np.float32)
    R = rng.normal(5.0, 3.0, N)
    M0_re, M0_im = (rng.standard_normal(D).astype(np.float32) for _ in range(2))
    ridge = 0.05
    M_re, M_im = ridge_fit(c, s, R, M0_re, M0_im, ridge)
    Z = np.hstack([c, s]).astype(np.float64) / D
    w0 = np.concatenate([M0_re, M0_im]).astype(np.float64)
    lam = ridge * np.mean(np.sum(Z * Z, axis=0))
    assert lam == pytest.approx(ridge * N / (2 * D * D), rel=1e-6)  # cos² + sin² = 1
    A = Z.T @ Z + lam * np.eye(2 * D)
    w_ref = np.linalg.solve(A, Z.T @ R + lam * w0)
    w = np.concatenate([M_re, M_im])
    np.testing.assert_allclose(w, w_ref, rtol=1e-7, atol=1e-8 * np.abs(w_ref).max())
    np.testing.assert_allclose(A @ w, Z.T @ R + lam * w0, rtol=1e-7,
                               atol=1e-9 * np.abs(Z.T @ R).max())


def test_lstsq_critic_fits_its_batch_better_than_eq6():
    lo, eq6 = train(600, critic_solver="lstsq", critic_ridge=1e-3), train(600)
    assert lo.last_stats["explained_variance_fit"] > eq6.last_stats["explained_variance_fit"]
    assert lo.last_stats["explained_variance_fit"] > 0.9


# ---------------------------------------------------------------------- the natural step
def batch_for_natural_step(learned=False, seed=0):
    # lr_anneal=False: the fixture model these checks were written on (the rate's
    # schedule before this batch is beside the point of the natural step)
    model = train(400, seed=seed, sigma_mode="learned" if learned else "schedule",
                  lr_anneal=False)
    buf = model.collector.buffer
    model.actor.begin_batch(buf, model.rng, model.num_timesteps)
    buf.reset()
    assert model.collector.collect(buf, model._bound(), [False]) is not None
    adv = np.random.default_rng(seed).standard_normal(buf.N).astype(np.float32)
    return model, buf, adv


def test_mean_kl_is_the_gaussian_kl():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((50, 6))
    C0, C1 = rng.standard_normal((6, 2)), rng.standard_normal((6, 2))
    ls0, ls1 = np.log([0.5, 0.3]), np.log([0.4, 0.35])
    mu0, mu1 = X @ C0, X @ C1
    s0, s1 = np.exp(ls0), np.exp(ls1)
    ref = np.mean(np.sum(np.log(s1 / s0) + (s0 ** 2 + (mu0 - mu1) ** 2) / (2 * s1 ** 2) - 0.5,
                         axis=1))
    assert mean_kl(X, C0, C1, ls0, ls1) == pytest.approx(ref, rel=1e-12)


@pytest.mark.parametrize("radius", [0.002, 0.01, 0.05])
def test_natural_step_has_the_target_kl_and_solves_the_damped_fisher_system(radius):
    model, buf, adv = batch_for_natural_step()
    a = model.actor
    C0 = a.C.copy()
    sig2 = a.sigma ** 2
    damping = 1e-3
    stats = natural_step(a, buf.cos, buf.actions, buf.logp, adv, radius, damping)
    assert stats["kl_predicted"] == pytest.approx(radius, rel=1e-9)
    assert stats["kl"] == pytest.approx(radius, rel=2e-3)  # exact: σ fixed, C rounded to f32
    assert stats["approx_kl"] == pytest.approx(radius, rel=0.5)  # a sample estimate
    # the direction: (G + λI)·(ΔC_j/σ_j²) ∝ the plain policy gradient, the same α for all j
    X = buf.cos.astype(np.float64)
    N = X.shape[0]
    G = X.T @ X / N
    A = G + damping * np.mean(np.diag(G)) * np.eye(G.shape[0])
    mu = X @ C0.astype(np.float64)
    score = adv[:, None] * (buf.actions - mu) / sig2
    g = -(X.T @ score) / N  # ∇_C of the loss -mean(ratio·Â) at ratio 1
    step = (a.C.astype(np.float64) - C0) / sig2
    lhs = A @ step
    alpha = -np.sum(lhs * g) / np.sum(g * g)
    assert alpha > 0
    np.testing.assert_allclose(lhs, -alpha * g, rtol=2e-3, atol=2e-3 * np.abs(alpha * g).max())
    assert stats["lr"] == pytest.approx(alpha, rel=2e-3)


def test_natural_step_with_learned_sigma_keeps_the_radius_to_second_order():
    model, buf, adv = batch_for_natural_step(learned=True)
    ls0 = model.actor.log_sigma.copy()
    stats = natural_step(model.actor, buf.cos, buf.actions, buf.logp, adv, 0.01, 1e-3)
    assert stats["kl_predicted"] == pytest.approx(0.01, rel=1e-9)
    assert stats["kl"] == pytest.approx(0.01, rel=0.1)
    assert not np.array_equal(model.actor.log_sigma, ls0)


# ------------------------------------------------------------ the adaptive, annealed rate
def test_adapt_lr_scale_rule():
    assert adapt_lr_scale(1.0, 0.1, 0.01) == pytest.approx(1 / 1.5)
    assert adapt_lr_scale(1.0, 0.001, 0.01) == pytest.approx(1.5)
    assert adapt_lr_scale(1.0, 0.012, 0.01) == 1.0  # inside [target/1.5, 1.5·target]
    assert adapt_lr_scale(LR_SCALE_RANGE[1], 0.0, 0.01) == LR_SCALE_RANGE[1]
    assert adapt_lr_scale(LR_SCALE_RANGE[0], 1.0, 0.01) == LR_SCALE_RANGE[0]


def test_lr_adapt_kl_moves_the_rate_toward_the_target():
    model = train(1000, lr_adapt_kl=1e-3, lr=1e-2)  # far too large a rate: the KL is high
    assert model.actor.lr_scale < 1.0
    model = train(1000, lr_adapt_kl=0.05, lr=1e-6)  # far too small: it grows
    assert model.actor.lr_scale == pytest.approx(1.5 ** 5)


def test_lr_anneal_is_linear_in_the_steps_done():
    seen = []
    HDPG(env(), seed=0, lr_anneal=True, sigma_half_life=0.0, **SMALL).learn(
        1000, callback=lambda m, s: seen.append(s["lr"]))
    np.testing.assert_allclose(seen, [1e-4 * (1 - u * 200 / 1000) for u in range(5)], rtol=1e-12)


def test_natural_step_with_lr_anneal_shrinks_the_radius():
    seen = []
    HDPG(env(), seed=0, policy_step="natural", lr_anneal=True, **SMALL).learn(
        800, callback=lambda m, s: seen.append(s["kl_predicted"]))
    np.testing.assert_allclose(seen, [0.01 * (1 - u / 4) for u in range(4)], rtol=1e-9)


# ------------------------------------------------------------------ σ on a progress clock
def test_progress_clock_counts_only_batches_that_set_a_new_best():
    model = HDPG(env(), seed=0, sigma_mode="progress", sigma_half_life=1000.0, **SMALL)
    a = model.actor
    for mean_return, clock in [(float("nan"), 0), (5.0, 200), (4.0, 200), (5.0, 200),
                               (7.5, 400), (-1.0, 400)]:
        a.count_progress(200, mean_return)
        assert a.sigma_clock == clock
    assert a.best_return == 7.5
    assert a.scheduled_sigma(a.sigma_clock) == pytest.approx(0.6 * 0.5 ** 0.4)


def test_progress_sigma_follows_the_clock_not_the_steps():
    """A policy that does not learn (lr 1e-9; seed 2: the mean return drifts down after
    the first batch) keeps its σ, where the step schedule would have shrunk it 8-fold."""
    seen = []
    model = HDPG(env(), seed=2, sigma_mode="progress", sigma_half_life=400.0, lr=1e-9, **SMALL)
    model.learn(2000, callback=lambda m, s: seen.append((m.actor.sigma_clock, s["sigma"])))
    for (clock_before, _), (_, sigma) in zip([(0.0, None)] + seen[:-1], seen):
        assert sigma == pytest.approx(max(0.05, 0.6 * 0.5 ** (clock_before / 400.0)))
    assert 0 < model.actor.sigma_clock < model.num_timesteps / 2
    assert seen[-1][1] > 4 * model.actor.scheduled_sigma(model.num_timesteps)


# ---- overlap_update: decoupled PPO ---------------------------------------------------

def test_proximal_is_the_decoupled_ppo_objective():
    """With a batch collected by another policy (behaviour C0) and the update starting
    at C1, the kernel's loss with (logp_prox, A·w) equals decoupled PPO's
    -mean(w_t min(r_t A_t, clip(r_t) A_t)), r_t = π_C/π_prox, w_t = π_prox/π_behaviour
    (float64 reference); with no lag the weights are 1 and the inputs unchanged."""
    import types

    import kernel_reference as ref
    from hdpg import kernels
    from hdpg.actor import Actor
    from hdpg.config import HDPGConfig
    from hdpg.update import proximal
    rng = np.random.default_rng(0)
    N, D, m = 300, 48, 3
    X = np.cos(rng.uniform(0, 6.3, (N, D))).astype(np.float32)
    actor = Actor(D, m, HDPGConfig(dim=D))
    actor.set_sigma(0.4)
    C0 = np.asfortranarray((rng.standard_normal((D, m)) * 0.05).astype(np.float32))
    actor.C[:] = C0
    mu0 = kernels.actor_mean(X, C0)
    actions = (mu0 + 0.4 * rng.standard_normal((N, m))).astype(np.float32)
    Batch = types.SimpleNamespace(cos=X, actions=actions,
                                  logp=actor.log_prob(X, actions).astype(np.float32))
    adv = rng.standard_normal(N).astype(np.float32)
    logp_prox, adv_w, stats = proximal(actor, Batch, adv)   # no lag yet
    np.testing.assert_allclose(logp_prox, Batch.logp, rtol=0, atol=1e-5)
    np.testing.assert_allclose(adv_w, adv, rtol=1e-5)
    actor.C[:] = C0 + (rng.standard_normal((D, m)) * 0.02).astype(np.float32)  # one update on
    logp_prox, adv_w, stats = proximal(actor, Batch, adv)
    w = np.exp(logp_prox.astype(np.float64) - Batch.logp)
    assert stats["behaviour_weight_max"] > 1.05 and abs(stats["behaviour_weight_mean"] - 1) < 0.2
    C2 = np.asfortranarray(actor.C + (rng.standard_normal((D, m)) * 0.03).astype(np.float32))
    _, loss = kernels.actor_grad(X, actions, logp_prox, adv_w, C2, actor.sigma32, 0.2)
    mu2 = (X.astype(np.float64) @ C2.astype(np.float64))
    logp2 = ref.log_prob(actions.astype(np.float64), mu2, actor.sigma32)
    r = np.exp(logp2 - logp_prox.astype(np.float64))
    want = -np.mean(w * np.minimum(r * adv, np.clip(r, 0.8, 1.2) * adv))
    assert abs(loss - want) <= 1e-5 * max(1.0, abs(want))
    assert np.mean((r < 0.8) | (r > 1.2)) > 0.05  # the clip is exercised
