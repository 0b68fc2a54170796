"""SB3's model API on HDPG (hdpg/sb3api.py), without SB3 installed: the policy-first
constructor, SB3's hyperparameter names, learn()'s SB3 arguments, and the methods."""
import numpy as np
import pytest

from hdpg import HDPG

ENV = "InvertedPendulum-v4"
SMALL = dict(dim=32, seed=1)


def test_policy_first_constructor_and_sb3_names():
    m = HDPG("MlpPolicy", ENV, learning_rate=3e-4, n_steps=400, batch_size=100, n_epochs=3,
             gamma=0.98, gae_lambda=0.9, clip_range=0.1, normalize_advantage=False,
             device="cpu", tensorboard_log=None, verbose=0, **SMALL)
    c = m.config
    assert (c.lr, c.update_every, c.minibatch_size, c.epochs, c.gamma, c.gae_lambda,
            c.clip_eps, c.norm_adv) == (3e-4, 400, 100, 3, 0.98, 0.9, 0.1, False)
    assert m.env_id == ENV and m.n_envs == 1 and m.get_env() is m.env
    assert m.get_vec_normalize_env() is None
    m.close()
    # n_steps is per env in SB3; update_every counts every env's steps
    m = HDPG("MlpPolicy", ENV, n_steps=300, num_envs=2, **SMALL)
    assert m.config.update_every == 600
    m.close()
    assert HDPG(ENV, 48).dim == 48  # HDPG(env, D) still works


@pytest.mark.parametrize("kwargs, match", [
    (dict(device="cuda"), "CPU only"),
    (dict(policy_kwargs=dict(net_arch=[64, 64])), "no network"),
    (dict(learning_rate=1e-3, lr=1e-4), "not both"),
])
def test_sb3_options_hdpg_cannot_honour(kwargs, match):
    with pytest.raises(ValueError, match=match):
        HDPG("MlpPolicy", ENV, **SMALL, **kwargs)


def test_policy_name_without_env_and_bad_second_argument():
    with pytest.raises(ValueError, match="after the policy name"):
        HDPG("MlpPolicy")
    with pytest.raises(TypeError, match="second argument"):
        HDPG(ENV, "Pendulum-v1")


def test_get_and_set_parameters_copy_a_model(tmp_path):
    a = HDPG(ENV, update_every=500, **SMALL)
    a.learn(1000)
    params = a.get_parameters()
    assert {"H", "B", "C", "M_re", "M_im", "obs_mean"} <= set(params)
    params["C"][:] += 1.0  # a copy: the model is untouched
    assert not np.array_equal(params["C"], a.actor.C)
    b = HDPG(ENV, update_every=500, dim=32, seed=9)
    b.set_parameters(a.get_parameters())
    for name in ("H", "B", "C", "M_re", "M_im", "obs_mean", "obs_var"):
        np.testing.assert_array_equal(b.get_parameters()[name], a.get_parameters()[name])
    obs = np.linspace(-0.1, 0.1, 4)
    np.testing.assert_array_equal(b.predict(obs, deterministic=True)[0],
                                  a.predict(obs, deterministic=True)[0])
    a.save(tmp_path / "a.npz")
    c = HDPG(ENV, update_every=500, dim=32, seed=4)
    c.set_parameters(str(tmp_path / "a.npz"))
    np.testing.assert_array_equal(c.actor.C, a.actor.C)
    with pytest.raises(ValueError, match="unknown parameter"):
        c.set_parameters({"C": a.actor.C, "weights": np.zeros(3)}, exact_match=False)
    with pytest.raises(ValueError, match="missing parameter"):
        c.set_parameters({"C": a.actor.C})
    for m in (a, b, c):
        m.close()


def test_set_random_seed_makes_training_reproducible():
    runs = []
    for _ in range(2):
        m = HDPG(ENV, update_every=500, **SMALL)
        m.learn(500)
        m.set_random_seed(123)
        m.learn(1000)
        runs.append(m.actor.C.copy())
        m.close()
    np.testing.assert_array_equal(runs[0], runs[1])
    m = HDPG(ENV, update_every=500, **SMALL)
    m.learn(500)
    m.learn(1000)  # the same run without the reseed differs
    assert not np.array_equal(m.actor.C, runs[0])
    m.close()


def test_learn_takes_sb3_arguments_and_verbose_prints(capsys):
    m = HDPG(ENV, update_every=500, verbose=1, **SMALL)
    m.learn(1000, log_interval=2, tb_log_name="run", reset_num_timesteps=False)
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 1 and out[0].startswith("steps 1000  updates 2")
    m.learn(500)
    assert m.num_timesteps == 1500
    m.learn(500, reset_num_timesteps=True)  # SB3's meaning: counts start again
    assert m.num_timesteps == 500 and m.episodes == len(m.recent_returns) <= 100
    m.close()


def _scalars(folder):
    """{tag: [(step, value)]} of the TensorBoard event files in ``folder`` (TFRecord
    framing read by hand; the Event protos by tensorboardX's own definitions)."""
    import os
    import struct
    from tensorboardX.proto import event_pb2
    out = {}
    for name in sorted(os.listdir(folder)):
        data = open(os.path.join(folder, name), "rb").read()
        at = 0
        while at < len(data):
            (n,) = struct.unpack_from("<Q", data, at)
            ev = event_pb2.Event.FromString(data[at + 12:at + 12 + n])
            at += 12 + n + 4
            for v in ev.summary.value:
                out.setdefault(v.tag, []).append((ev.step, v.simple_value))
    return {tag: sorted(values) for tag, values in out.items()}


def test_tensorboard_log_writes_sb3_tags(tmp_path):
    pytest.importorskip("tensorboardX")
    m = HDPG(ENV, update_every=500, tensorboard_log=str(tmp_path), **SMALL)
    m.learn(1000, tb_log_name="run")
    m.learn(500, tb_log_name="run")            # continues run_1
    m.learn(500, tb_log_name="run", reset_num_timesteps=True)  # a new run_2
    m.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run_1", "run_2"]
    s = _scalars(tmp_path / "run_1")
    assert [step for step, _ in s["rollout/ep_rew_mean"]] == [500, 1000, 1500]
    assert {"train/approx_kl", "train/clip_fraction", "train/std", "time/fps"} <= set(s)
    assert [step for step, _ in _scalars(tmp_path / "run_2")["train/std"]] == [500]


def test_tensorboard_log_without_a_writer_says_what_to_install(monkeypatch):
    import sys
    monkeypatch.setitem(sys.modules, "tensorboardX", None)
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)
    with pytest.raises(ValueError, match="pip install 'hdpg\\[tensorboard\\]'"):
        HDPG(ENV, tensorboard_log="tb", **SMALL)
