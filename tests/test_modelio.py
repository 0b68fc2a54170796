"""The model file (hdpg/modelio.py): what is saved comes back exactly, for float32 and
int16 models, a loaded model trains on as the original would, damaged files are
refused, writes are atomic, and files of removed variants still load."""
import copy
import os

import gymnasium as gym
import numpy as np
import pytest

from hdpg import HDPG, kernels, modelio
from hdpg.errors import EnvError, ModelFormatError
from hdpg.modelio import load_model, save_model
from hdpg import training
from hdpg.update import make_learner, update
from toy_envs import SMALL as TOY, toy

kernels.set_num_threads(1)
SMALL = dict(dim=64, update_every=500, minibatch_size=100, epochs=2, critic_epochs=2)


# Options with state of their own (rows of the schema that only their models have).
STATEFUL = {"reward_scale": dict(reward_scale="return_std"), "hash": dict(projection="hash")}
CASES = [("float32", {}), ("int16", {}), ("float32", STATEFUL["reward_scale"]),
         ("int16", STATEFUL["reward_scale"]), ("float32", STATEFUL["hash"]),
         ("float32", dict(sigma_mode="learned", lr_anneal=False))]
CASE_IDS = ["float32", "int16", "f32-reward-scale", "int16-reward-scale", "f32-hash",
            "f32-learned-sigma"]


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
    scaler's running returns and statistics included)."""
    model = trained(precision, **options)
    buf = model.collector.buffer
    training.start_batch(model, make_learner(model, buf.T), buf)
    assert model.collector.collect(buf, model.bound(), [False]) is not None
    model.save(tmp_path / "before.npz")
    loaded = HDPG.load(tmp_path / "before.npz")
    batch = copy.deepcopy(buf)
    for m, b in ((model, buf), (loaded, batch)):
        update(make_learner(m, b.T), m, b, progress=0.5)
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
    assert loaded.reward_scaler.stats() == (0.0, 1.0, 0.0)
    assert model.reward_scaler.stats()[2] == (1000 if name == "reward_scale" else 0)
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
    with pytest.raises(ModelFormatError, match="negative reward_ret_var"):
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


# ------------------------------------------------------------ files
# ------------------------------------------------------------ save / load
def test_save_load_round_trip(tmp_path):
    model = HDPG(toy(), seed=5, **TOY).learn(600)
    p = tmp_path / "model.npz"
    model.save(p)
    with np.load(p, allow_pickle=False) as z:
        assert "__meta__" in z.files and "C" in z.files
    loaded = HDPG.load(p)
    for name in ("H", "B"):
        np.testing.assert_array_equal(getattr(loaded.encoder, name), getattr(model.encoder, name))
    np.testing.assert_array_equal(loaded.actor.C, model.actor.C)
    np.testing.assert_array_equal(loaded.critic.M_re, model.critic.M_re)
    np.testing.assert_array_equal(loaded.normalizer.mean32, model.normalizer.mean32)
    assert loaded.num_timesteps == 600 and loaded.num_updates == 3
    assert loaded.config == model.config and loaded.dim == 64
    obs = np.random.default_rng(1).standard_normal((8, 3))
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0],
                                  model.predict(obs, deterministic=True)[0])
    # resaving gives the same bytes
    loaded.save(tmp_path / "again.npz")
    assert (tmp_path / "again.npz").read_bytes() == p.read_bytes()


def test_load_checks_env_fit(tmp_path):
    model = HDPG(toy(), seed=0, **TOY)
    model.save(tmp_path / "m.npz")
    with pytest.raises(EnvError, match="observation size"):
        HDPG.load(tmp_path / "m.npz", env=gym.make("InvertedPendulum-v4"))


def _good(tmp_path):
    model = HDPG(toy(), seed=0, **TOY)
    p = tmp_path / "m.npz"
    model.save(p)
    return p, load_model(p)


@pytest.mark.parametrize("damage, match", [
    (lambda a, m: a.pop("M_re"), "missing array"),
    (lambda a, m: a.__setitem__("C", a["C"].astype(np.float64)), "dtype"),
    (lambda a, m: a.__setitem__("B", a["B"][:-1]), "shape"),
    (lambda a, m: a.__setitem__("C", np.full_like(a["C"], np.nan)), "NaN"),
    (lambda a, m: m.__setitem__("format_version", 99), "version"),
    (lambda a, m: m.pop("rng_state"), "lacks"),
    (lambda a, m: m.__setitem__("format", "other"), "format"),
])
def test_load_rejects_damaged_models(tmp_path, damage, match):
    p, (arrays, meta) = _good(tmp_path)
    damage(arrays, meta)
    save_model(p, arrays, meta)
    with pytest.raises(ModelFormatError, match=match):
        HDPG.load(p)


def test_load_rejects_corrupt_and_truncated_files(tmp_path):
    p, _ = _good(tmp_path)
    data = p.read_bytes()
    (tmp_path / "trunc.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelFormatError, match="corrupt or truncated"):
        HDPG.load(tmp_path / "trunc.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip file at all")
    with pytest.raises(ModelFormatError):
        HDPG.load(tmp_path / "junk.npz")
    np.savez(tmp_path / "nometa.npz", x=np.zeros(3))
    with pytest.raises(ModelFormatError, match="__meta__"):
        HDPG.load(tmp_path / "nometa.npz")
    with pytest.raises(FileNotFoundError):
        HDPG.load(tmp_path / "absent.npz")


def test_atomic_save_leaves_old_file_on_failure(tmp_path, monkeypatch):
    p, _ = _good(tmp_path)
    before = p.read_bytes()
    model = HDPG(toy(), seed=1, **SMALL)

    def boom(*a, **k):
        raise OSError("disk full")
    monkeypatch.setattr(np, "savez", boom)
    with pytest.raises(OSError, match="disk full"):
        model.save(p)
    assert p.read_bytes() == before
    assert os.listdir(tmp_path) == ["m.npz"]


# Configs of variants that were removed (hdpg.config.REMOVED), as older files hold them.
OLD_FIELDS = dict(policy_step="adam", target_kl_step=0.01, natural_damping=0.1,
                  critic_solver="eq6", critic_ridge=1.0, lr_adapt_kl=0.0,
                  critic_shuffle_block=1, overlap_update=False, sde_every=0,
                  norm_adv_minibatch=False)


def _with_old_config(tmp_path, **changed):
    model = HDPG(toy(), seed=5, **TOY).learn(400)
    model.save(tmp_path / "m.npz")
    arrays, meta = load_model(tmp_path / "m.npz")
    meta["config"].update(OLD_FIELDS, **changed)
    save_model(tmp_path / "old.npz", arrays, meta)
    return model


def test_a_file_with_the_fields_of_removed_variants_loads_and_trains_on(tmp_path):
    """A file written before the variants were removed, trained at the kept algorithm's
    values, loads without a word and trains on exactly as the file it was made from."""
    _with_old_config(tmp_path)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        old = HDPG.load(tmp_path / "old.npz", env=toy())
    new = HDPG.load(tmp_path / "m.npz", env=toy())
    assert old.config == new.config
    for m in (old, new):
        m.learn(400)
    np.testing.assert_array_equal(old.actor.C, new.actor.C)
    np.testing.assert_array_equal(old.critic.M_re, new.critic.M_re)


@pytest.mark.parametrize("changed, field", [(dict(policy_step="natural"), "policy_step"),
                                            (dict(critic_solver="lstsq"), "critic_solver"),
                                            (dict(sigma_mode="progress"), "sigma_mode"),
                                            (dict(overlap_update=True), "overlap_update"),
                                            (dict(sde_every=4), "sde_every"),
                                            (dict(norm_adv_minibatch=True), "norm_adv_minibatch")])
def test_a_file_of_a_removed_variant_predicts_and_says_so(tmp_path, changed, field):
    model = _with_old_config(tmp_path, **changed)
    with pytest.warns(UserWarning, match=field):
        old = HDPG.load(tmp_path / "old.npz")
    obs = np.random.default_rng(0).standard_normal((5, 3))
    np.testing.assert_array_equal(old.predict(obs, deterministic=True)[0],
                                  model.predict(obs, deterministic=True)[0])


def test_a_file_from_before_the_c_update_loads_and_trains_on(tmp_path):
    """A file without the learner's generator state (written while the update was NumPy's)
    loads, starts the seed's stream afresh (counter 0) and trains, deterministically."""
    model = HDPG(toy(), seed=5, **TOY).learn(400)
    assert model.learn_rng[1] > 0
    model.save(tmp_path / "m.npz")
    arrays, meta = load_model(tmp_path / "m.npz")
    del meta["learn_rng"]
    save_model(tmp_path / "old.npz", arrays, meta)
    runs = []
    for _ in range(2):
        old = HDPG.load(tmp_path / "old.npz", env=toy())
        assert old.learn_rng[0] == model.learn_rng[0] and old.learn_rng[1] == 0
        old.learn(400)
        runs.append(old.actor.C.copy())
    np.testing.assert_array_equal(runs[0], runs[1])
    assert HDPG.load(tmp_path / "m.npz").learn_rng.tolist() == model.learn_rng.tolist()
