"""The checkpoint schema (hdpg/modelio.py): what is saved comes back exactly, for
float32 and int16 models, and a loaded model trains on as the original would."""
import copy

import numpy as np
import pytest

from hdpg import HDPG, kernels, modelio
from hdpg.update import update

kernels.set_num_threads(1)
SMALL = dict(dim=64, update_every=500, minibatch_size=100, epochs=2, critic_epochs=2)


# Options with state of their own (rows of the schema that only their models have).
STATEFUL = {"reward_scale": dict(reward_scale="return_std"), "lr_adapt_kl": dict(lr_adapt_kl=0.01),
            "sigma_progress": dict(sigma_mode="progress", sigma_half_life=1000.0)}
CASES = [("float32", {}), ("int16", {}), ("float32", STATEFUL["reward_scale"]),
         ("int16", STATEFUL["reward_scale"]), ("float32", STATEFUL["lr_adapt_kl"]),
         ("float32", dict(critic_solver="lstsq", policy_step="natural", lr_anneal=True)),
         ("float32", STATEFUL["sigma_progress"])]
CASE_IDS = ["float32", "int16", "f32-reward-scale", "int16-reward-scale", "f32-lr-adapt",
            "f32-lstsq-natural-anneal", "f32-sigma-progress"]


def trained(precision, steps=1000, seed=3, **options):
    if precision == "int16":
        pytest.importorskip("hdpg._q15")
    model = HDPG("InvertedPendulum-v4", seed=seed, precision=precision, **SMALL, **options)
    model.learn(steps)
    return model


def arrays_of(path):
    return modelio.load_model(path)


@pytest.mark.parametrize("precision, options", CASES, ids=CASE_IDS)
def test_save_load_save_is_identical(tmp_path, precision, options):
    model = trained(precision, **options)
    model.save(tmp_path / "a.npz")
    HDPG.load(tmp_path / "a.npz").save(tmp_path / "b.npz")
    (a, meta_a), (b, meta_b) = arrays_of(tmp_path / "a.npz"), arrays_of(tmp_path / "b.npz")
    assert sorted(a) == sorted(b)
    for name in a:
        assert a[name].dtype == b[name].dtype
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    meta_a.pop("hdpg_version"), meta_b.pop("hdpg_version")
    assert meta_a == meta_b
    model.close()


def test_schema_names_every_saved_array(tmp_path):
    model = trained("float32", steps=500)
    model.save(tmp_path / "m.npz")
    arrays, meta = arrays_of(tmp_path / "m.npz")
    assert set(arrays) == {a.name for a in modelio.ARRAYS if a.when is None}
    assert set(meta) == {k.name for k in modelio.META}
    model.close()


def test_int16_master_copy_survives_values_float32_cannot_hold(tmp_path):
    """W above 2^24 loses bits as the float32 M it stands for; the file keeps W itself."""
    model = trained("int16", steps=500)
    rng = np.random.default_rng(0)
    big = rng.integers(1 << 25, 1 << 30, model.dim).astype(np.int32) | 1  # odd: needs 31 bits
    model.critic.W_re[:] = big
    model.critic.W_im[:] = -big
    assert not np.array_equal(
        np.rint(model.critic.M_re.astype(np.float64) / model.dim * 2.0 ** 20), big)
    model.save(tmp_path / "m.npz")
    loaded = HDPG.load(tmp_path / "m.npz")
    np.testing.assert_array_equal(loaded.critic.W_re, big)
    np.testing.assert_array_equal(loaded.critic.W_im, -big)
    model.close()


def test_int16_file_without_master_copy_loads_from_float(tmp_path):
    """A model written before W_re/W_im were saved loads its master copy from M."""
    model = trained("int16", steps=500)
    model.save(tmp_path / "m.npz")
    arrays, meta = arrays_of(tmp_path / "m.npz")
    del arrays["W_re"], arrays["W_im"]
    modelio.save_model(tmp_path / "old.npz", arrays, meta)
    loaded = HDPG.load(tmp_path / "old.npz")
    np.testing.assert_array_equal(loaded.critic.W_re, model.critic.W_re)  # small W: exact
    model.close()


@pytest.mark.parametrize("precision, options", CASES, ids=CASE_IDS)
def test_loaded_model_updates_as_the_original(tmp_path, precision, options):
    """Collect one batch, then update the original and its saved-and-loaded copy from
    that same batch: every array of the two models is then bit-identical (the reward
    scaler's running returns and statistics and the rate's multiplier included)."""
    model = trained(precision, **options)
    buf = model.collector.buffer
    model.actor.begin_batch(buf, model.rng, model.num_timesteps)
    buf.reset()
    assert model.collector.collect(buf, model._bound(), [False]) is not None
    model.save(tmp_path / "before.npz")
    loaded = HDPG.load(tmp_path / "before.npz")
    batch = copy.deepcopy(buf)
    for m, b in ((model, buf), (loaded, batch)):
        update(b, m.actor, m.critic, m.normalizer, m.config, m.rng,
               reward_scaler=m.reward_scaler, progress=0.5)
        m.backend.model_changed()
    model.save(tmp_path / "a.npz")
    loaded.save(tmp_path / "b.npz")
    (a, _), (b, _) = arrays_of(tmp_path / "a.npz"), arrays_of(tmp_path / "b.npz")
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    obs = np.random.default_rng(1).standard_normal((4, model.n))
    np.testing.assert_array_equal(model.action_mean(obs), loaded.action_mean(obs))
    model.close()


@pytest.mark.parametrize("name", sorted(STATEFUL))
def test_option_state_rows_are_saved_only_with_the_option(tmp_path, name):
    """The option's rows are in its models' files and nowhere else; a file without them
    (an older file, or a run resumed with the option newly on) loads with the state a
    new model has."""
    model = trained("float32", steps=1000, **STATEFUL[name])
    model.save(tmp_path / "m.npz")
    arrays, meta = arrays_of(tmp_path / "m.npz")
    rows = {a.name for a in modelio.ARRAYS if a.when is not None and a.when(meta["config"])}
    assert rows and rows <= set(arrays)
    assert rows.isdisjoint(arrays_of_default(tmp_path))
    for r in rows:
        del arrays[r]
    modelio.save_model(tmp_path / "old.npz", arrays, meta)
    loaded = HDPG.load(tmp_path / "old.npz")
    assert loaded.actor.lr_scale == 1.0
    assert loaded.reward_scaler.stats() == (0.0, 1.0, 0.0)
    assert (loaded.actor.sigma_clock, loaded.actor.best_return) == (0.0, -np.inf)
    again = HDPG.load(tmp_path / "m.npz")
    if name == "lr_adapt_kl":
        assert model.actor.lr_scale != 1.0
        assert again.actor.lr_scale == model.actor.lr_scale
    elif name == "sigma_progress":
        assert model.actor.sigma_clock > 0
        assert (again.actor.sigma_clock, again.actor.best_return) == \
            (model.actor.sigma_clock, model.actor.best_return)
    else:
        assert model.reward_scaler.stats()[2] == 1000
    model.close()


def arrays_of_default(tmp_path):
    model = trained("float32", steps=500)
    model.save(tmp_path / "default.npz")
    model.close()
    return set(arrays_of(tmp_path / "default.npz")[0])


def test_negative_reward_variance_is_rejected(tmp_path):
    model = trained("float32", steps=500, **STATEFUL["reward_scale"])
    model.save(tmp_path / "m.npz")
    arrays, meta = arrays_of(tmp_path / "m.npz")
    arrays["reward_ret_var"] = np.array(-1.0)
    modelio.save_model(tmp_path / "bad.npz", arrays, meta)
    with pytest.raises(modelio.ModelFormatError, match="negative reward_ret_var"):
        HDPG.load(tmp_path / "bad.npz")
    model.close()


def test_float32_policy_of_an_int16_model_runs_the_float_kernels(tmp_path):
    """policy("float32") of an int16-trained model is the float model its master copies
    stand for (kernels.act), not the int16 forward pass; policy("int16") is the latter."""
    model = trained("int16", steps=500)
    obs = np.random.default_rng(2).standard_normal((6, model.n))
    norm = model.normalizer
    mu = np.empty((6, model.m), np.float32)
    scratch = [np.empty((6, model.n), np.float32), np.empty((6, model.dim), np.float32),
               np.empty((6, model.dim), np.float32)]
    kernels.act(obs, norm.mean32, norm.inv_std32, np.float32(norm.clip), model.encoder.H,
                model.encoder.B, model.actor.C, model.critic.M_re, model.critic.M_im,
                *scratch, mu, np.empty(6, np.float32))
    want = np.clip(mu.astype(np.float64), model.act_low, model.act_high)
    np.testing.assert_array_equal(model.policy("float32")(obs), want)
    assert not np.array_equal(model.policy("int16")(obs), want)
    model.close()
