"""The HDPG agent (hdpg/agent.py): its constructor and config, predict. Collection,
training, the model file and SB3's surface have their own test files (test_collect.py,
test_training.py, test_modelio.py, test_sb3api.py)."""
import numpy as np
import pytest

from hdpg import HDPG, HDPGConfig, kernels
from hdpg.errors import ObservationError
from toy_envs import SMALL, toy

kernels.set_num_threads(1)


# --------------------------------------------------------------- predict
def test_predict_single_and_batched():
    model = HDPG(toy(), seed=0, **SMALL).learn(400)
    obs = np.random.default_rng(0).standard_normal((4, 3))
    a_batch, state = model.predict(obs, deterministic=True)
    assert a_batch.shape == (4, 2) and a_batch.dtype == np.float32 and state is None
    for i in range(4):
        a, _ = model.predict(obs[i], deterministic=True)
        assert a.shape == (2,)
        np.testing.assert_array_equal(a, a_batch[i])
    st = ("anything",)
    _, s2 = model.predict(obs, state=st, episode_start=np.ones(4, bool))
    assert s2 is st
    a1, _ = model.predict(obs[0])
    assert np.all(np.abs(a1) <= 1.0)
    rng_before = model.rng.bit_generator.state
    model.predict(obs)
    assert model.rng.bit_generator.state == rng_before


def test_predict_bad_observations():
    model = HDPG(toy(), seed=0, **SMALL)
    with pytest.raises(ObservationError, match="shape"):
        model.predict(np.zeros(4))
    with pytest.raises(ObservationError, match="NaN"):
        model.predict(np.array([0.0, np.nan, 1.0]))
    with pytest.raises(ObservationError, match="NaN"):
        model.predict(np.array([[0.0, np.inf, 1.0]]))


def test_bad_hyperparameters():
    with pytest.raises(ValueError, match="dim"):
        HDPG(toy(), dim=0)
    with pytest.raises(ValueError, match="gamma"):
        HDPG(toy(), gamma=1.5)
    with pytest.raises(ValueError, match="unknown hyperparameter"):
        HDPG(toy(), gamm=0.9)
    with pytest.raises(ValueError, match="total_timesteps"):
        HDPG(toy(), **SMALL).learn(0)
    with pytest.raises(ValueError, match="unknown preset"):
        HDPGConfig.preset("nope")
    with pytest.raises(ValueError, match="sigma_mode"):
        HDPGConfig(sigma_mode="random").validate()


def test_per_env_defaults(monkeypatch):
    from hdpg import config
    monkeypatch.setitem(config.ENV_DEFAULTS, "InvertedPendulum", {"gamma": 0.98})
    assert HDPGConfig.preset("default", env_id="InvertedPendulum-v4").gamma == 0.98
    assert HDPGConfig.preset("default", env_id="InvertedPendulum-v4", gamma=0.9).gamma == 0.9
    assert HDPGConfig.preset("paper", env_id="InvertedPendulum-v4").gamma == 0.99
    assert HDPGConfig.preset("default", env_id="Other-v1").gamma == 0.99
    assert config.env_family("gymnasium/Walker2d-v5") == "Walker2d"
    assert HDPGConfig().dim_for("Walker2d-v4") == 1500
    assert HDPGConfig().dim_for("HalfCheetah-v5") == 1000
    assert HDPGConfig(dim=77).dim_for("Walker2d-v4") == 77
    # Walker2d's entry, the re-ranked best of a study (docs/experiments.md, "A study:
    # Walker2d-v4"): v4 and v5; the paper preset and the other envs keep their defaults
    w = HDPGConfig.preset("default", env_id="Walker2d-v4")
    assert (w.reward_scale, w.update_every, w.epochs) == ("return_std", 1000, 10)
    assert (w.sigma_min, w.sigma_half_life) == (0.0991347884693516, 585702.4550585027)
    assert w.noise_color == 0.014933895934034146 and w.critic_epochs == 10
    assert HDPGConfig.preset("default", env_id="Walker2d-v5") == w
    assert HDPGConfig.preset("paper", env_id="Walker2d-v4").reward_scale == "none"
    # Hopper's coloured noise (docs/algorithm.md, "Coloured noise"): v4 and v5
    assert HDPGConfig.preset("default", env_id="Hopper-v5").noise_color == 0.25
    assert HDPGConfig.preset("default", env_id="Hopper-v4", noise_color=0.0).noise_color == 0.0
    assert HDPGConfig.preset("paper", env_id="Hopper-v4").noise_color == 0.0
    # HalfCheetah's entry, the best of a study (docs/experiments.md, "A study:
    # HalfCheetah-v4"): v4 and v5; the paper preset keeps the paper's settings
    h = HDPGConfig.preset("default", env_id="HalfCheetah-v5")
    assert (h.update_every, h.epochs, h.reward_scale) == (1000, 6, "return_std")
    assert h.lr == 0.00021261432011268998 and h.critic_epochs == 10
    assert HDPGConfig.preset("default", env_id="HalfCheetah-v4") == h
    assert HDPGConfig.preset("paper", env_id="HalfCheetah-v4").update_every == 3000
    assert HDPGConfig.preset("default", env_id="Swimmer-v4") == HDPGConfig.preset("default")
