"""hdpg/update.py: the options of the one algorithm (each off by default but the
rate's annealing; each changes training, deterministically), the annealed rate, the
critic's visiting order, the parallel update."""
import numpy as np
import pytest

from hdpg import HDPG, HDPGConfig, kernels
from toy_envs import SMALL, pendulumish, toy

kernels.set_num_threads(1)

OPTIONS = {
    "reward_scale": dict(reward_scale="return_std"),
    "no_lr_anneal": dict(lr_anneal=False),
    "critic_target_mc": dict(critic_target="mc"),
    "learned_sigma": dict(sigma_mode="learned"),
}


def train(steps=600, seed=0, **kw):
    return HDPG(pendulumish(), seed=seed, **SMALL, **kw).learn(steps)


# ------------------------------------------------------------------ defaults and config
def test_defaults_are_todays_algorithm():
    """Every option is off by default but lr_anneal (on since the five-seed runs;
    the paper preset keeps it off)."""
    cfg = HDPGConfig()
    assert (cfg.reward_scale, cfg.critic_target, cfg.sigma_mode, cfg.optimizer,
            cfg.lr_anneal) == ("none", "gae", "schedule", "adam", True)
    assert HDPGConfig.preset("paper").lr_anneal is False


@pytest.mark.parametrize("kw, match", [
    (dict(reward_scale="std"), "reward_scale"),
    (dict(reward_clip=0.0), "reward_clip"),
    (dict(lr_anneal=1), "lr_anneal"),
    (dict(sigma_mode="kl"), "sigma_mode"),
    (dict(sigma_mode="progress"), "sigma_mode"),  # removed: docs/algorithm.md
    (dict(critic_target="td"), "critic_target"),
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


def test_lr_anneal_is_linear_in_the_steps_done():
    seen = []
    HDPG(pendulumish(), seed=0, lr_anneal=True, sigma_half_life=0.0, **SMALL).learn(
        1000, callback=lambda m, s: seen.append(s["lr"]))
    np.testing.assert_allclose(seen, [1e-4 * (1 - u * 200 / 1000) for u in range(5)], rtol=1e-12)


def test_parallel_update_is_bit_identical_to_serial():
    models = []
    for par in (False, True):
        m = HDPG(toy(max_steps=40), seed=11, parallel_update=par, **SMALL)
        m.learn(600)
        models.append(m)
    a, b = models
    np.testing.assert_array_equal(a.actor.C, b.actor.C)
    np.testing.assert_array_equal(a.critic.M_re, b.critic.M_re)
    np.testing.assert_array_equal(a.critic.M_im, b.critic.M_im)
    assert a.rng.bit_generator.state == b.rng.bit_generator.state
