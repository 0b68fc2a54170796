"""hdpg/training.py: a learn() call's batches and counts, determinism, resuming,
callbacks that stop, SIGINT, bad observations, σ."""
import os
import signal

import numpy as np
import pytest

from hdpg import HDPG, kernels
from hdpg.errors import ObservationError
from toy_envs import SMALL, toy

kernels.set_num_threads(1)


def test_resume_continues_counts_and_is_deterministic(tmp_path):
    model = HDPG(toy(max_steps=50), seed=2, **SMALL).learn(400)
    model.save(tmp_path / "ck.npz")
    runs = []
    for _ in range(2):
        m = HDPG.load(tmp_path / "ck.npz", env=toy(max_steps=50))
        m.learn(400)
        assert m.num_timesteps == 800 and m.num_updates == 4
        m.save(tmp_path / "r.npz")
        runs.append((tmp_path / "r.npz").read_bytes())
    assert runs[0] == runs[1]
    # Adam's step count continued, not restarted
    assert m.actor.adam_steps[0] == 4 * 2 * 4


@pytest.mark.parametrize("precision, num_envs", [("float32", 1), ("int16", 1), ("float32", 2)])
def test_determinism_same_seed_bit_identical(tmp_path, precision, num_envs):
    """As SB3's test_deterministic: two runs, one seed, identical model files (float32
    and int16, one env and two worker processes)."""
    if precision == "int16":
        pytest.importorskip("hdpg._q15")
    kw = dict(dim=64, update_every=500, minibatch_size=100, epochs=2, critic_epochs=2,
              precision=precision, num_envs=num_envs)
    files = []
    for i in range(2):
        m = HDPG("InvertedPendulum-v4", seed=7, **kw)
        m.learn(1500)
        m.save(tmp_path / f"m{i}.npz")
        m.close()
        files.append((tmp_path / f"m{i}.npz").read_bytes())
    assert files[0] == files[1]
    m = HDPG("InvertedPendulum-v4", seed=8, **kw)
    m.learn(1500)
    m.save(tmp_path / "other.npz")
    m.close()
    assert (tmp_path / "other.npz").read_bytes() != files[0]


def test_nan_observation_during_training():
    model = HDPG(toy(nan_at=50), seed=0, **SMALL)
    with pytest.raises(ObservationError, match="NaN"):
        model.learn(400)
    assert model.num_timesteps == 0


# ------------------------------------------------------------ control flow
def test_callback_false_stops():
    seen = []
    model = HDPG(toy(), seed=0, **SMALL)
    model.learn(2000, callback=lambda m, s: seen.append(s["env_steps"]) or False)
    assert seen == [200] and model.num_timesteps == 200


def test_sigint_stops_at_an_update_boundary():
    model = HDPG(toy(), seed=0, **SMALL)
    before = signal.getsignal(signal.SIGINT)  # SIG_IGN when started in the background

    def cb(m, s):
        if m.num_updates == 2:
            os.kill(os.getpid(), signal.SIGINT)
    with pytest.raises(KeyboardInterrupt):
        model.learn(2000, callback=cb)
    assert model.num_timesteps == 400 and model.num_updates == 2
    assert signal.getsignal(signal.SIGINT) is before  # the handler put back
    model.learn(200)  # still usable
    assert model.num_timesteps == 600


def test_short_last_batch():
    model = HDPG(toy(), seed=0, **SMALL)
    model.learn(450)
    assert model.num_timesteps == 450 and model.num_updates == 3


def test_learned_sigma_and_sgd_run():
    model = HDPG(toy(), seed=0, sigma_mode="learned", **SMALL).learn(400)
    assert not np.allclose(model.actor.sigma, 0.6)
    assert np.all(model.actor.sigma >= 0.05)
    model = HDPG(toy(), seed=0, preset="paper", **SMALL).learn(400)
    assert model.config.optimizer == "sgd" and model.config.bandwidth == 1.0
