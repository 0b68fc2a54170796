"""``model.npz``: the checkpoint schema, and saving (atomically), loading and
validating model files.

The file is a plain NumPy ``.npz`` that loads with ``allow_pickle=False``:
arrays plus one entry ``__meta__``, a uint8 array holding UTF-8 JSON. What is
in it is :data:`ARRAYS` and :data:`META`, one row per entry: its name, its shape
(in n = observation size, m = action size, D = dimension) and dtype, and how to
get it from a model and set it back. The same rows drive :func:`state_of`
(save), :func:`restore` (load) and :func:`validate`, so a new piece of state is
one new row. A row with ``when`` exists only in models whose config passes that
test: the critic's int32 master copy of ``precision='int16'``
models, so that such a run resumes exactly (``M_re``/``M_im`` then hold the
float values it stands for, for the tools that read float models), and the
state of options that are off by default (reward scaling, the hash projection's seed).
A file without such a row (written before it existed, or resumed with the
option newly switched on) leaves that state as a new model has it; the int16
master copy is then loaded from ``M_re``/``M_im``.
"""
import json
import os
import zipfile
from typing import Any, Callable, Dict, NamedTuple, Optional, Tuple, Union

import numpy as np

from .config import HDPGConfig
from .errors import ModelFormatError
from .fileio import atomic_write

FORMAT_NAME = "hdpg-model"
FORMAT_VERSION = 1
META_KEY = "__meta__"

Arrays = Dict[str, np.ndarray]
MetaDict = Dict[str, Any]
PathLike = Union[str, "os.PathLike[str]"]


class Array(NamedTuple):
    name: str
    shape: Tuple[Optional[str], ...]   # sizes by name; None for any length
    dtype: Any
    get: Callable                      # model -> array
    set: Callable                      # (model, array) -> None
    finite: bool = False               # NaN or inf here means a broken model
    when: Optional[Callable] = None    # config dict -> bool: only in such models


class Meta(NamedTuple):
    name: str
    get: Callable
    set: Optional[Callable] = None     # None: read when the model is built, or derived


def _copy_into(path):
    """A setter that copies into the array at ``path`` (attribute names from the model)."""
    def set_(model, value):
        obj = model
        for attr in path.split("."):
            obj = getattr(obj, attr)
        obj[...] = value
    return set_


def _getter(path):
    def get(model):
        obj = model
        for attr in path.split("."):
            obj = getattr(obj, attr)
        return obj
    return get


def _array(name, shape, dtype, path, finite=False, when=None, set_=None):
    return Array(name, shape, dtype, _getter(path), set_ or _copy_into(path), finite, when)


def _option(config, name):
    """A field of a config dict (the file's meta); a field missing from an old file's
    config has its default."""
    config = config if isinstance(config, dict) else {}
    return config.get(name, HDPGConfig.__dataclass_fields__[name].default)


def _when(name, test):
    return lambda config: bool(test(_option(config, name)))


INT16 = _when("precision", lambda v: v == "int16")
REWARD_SCALE = _when("reward_scale", lambda v: v == "return_std")
HASH_PROJECTION = _when("projection", lambda v: v == "hash")


def _set_projection_seed(md, v):
    """Restore the generator of a projection='hash' model: H and B (restored before it)
    must be that generator's values."""
    try:
        md.encoder.check_generated(md.config.bandwidth, md.config.obs_clip, int(v))
    except ValueError as e:
        raise ModelFormatError(str(e)) from None


def _scaler_stat(i: int) -> Tuple[Callable, Callable]:
    """Row getter/setter of statistic i (mean, var, count) of the reward scaler."""
    def get(md):
        return np.array(md.reward_scaler.stats()[i], np.float64)

    def set_(md, v):
        st = list(md.reward_scaler.stats())
        st[i] = float(v)
        md.reward_scaler.set_stats(*st)
    return get, set_


ARRAYS = (
    _array("H", ("n", "D"), np.float32, "encoder.H", finite=True),
    _array("B", ("D",), np.float32, "encoder.B", finite=True),
    # projection='hash': the 32-bit seed that H and B are generated from.
    Array("projection_seed", (), np.uint32,
          lambda md: np.array(md.encoder.generator.seed, np.uint32), _set_projection_seed,
          when=HASH_PROJECTION),
    _array("C", ("D", "m"), np.float32, "actor.C", finite=True),
    Array("M_re", ("D",), np.float32, lambda md: md.critic.M_re,
          lambda md, v: md.critic.set_M_re(v), finite=True),
    Array("M_im", ("D",), np.float32, lambda md: md.critic.M_im,
          lambda md, v: md.critic.set_M_im(v), finite=True),
    _array("W_re", ("D",), np.int32, "critic.W_re", when=INT16),
    _array("W_im", ("D",), np.int32, "critic.W_im", when=INT16),
    Array("log_sigma", ("m",), np.float64, lambda md: md.actor.log_sigma.astype(np.float64),
          lambda md, v: md.actor.set_log_sigma(v), finite=True),
    Array("obs_mean", ("n",), np.float64, lambda md: md.normalizer.mean,
          lambda md, v: md.normalizer.set_state(v, md.normalizer.var, md.normalizer.count),
          finite=True),
    Array("obs_var", ("n",), np.float64, lambda md: md.normalizer.var,
          lambda md, v: md.normalizer.set_state(md.normalizer.mean, v, md.normalizer.count),
          finite=True),
    _array("obs_low", ("n",), np.float64, "obs_low"),
    _array("obs_high", ("n",), np.float64, "obs_high"),
    _array("act_low", ("m",), np.float64, "act_low"),
    _array("act_high", ("m",), np.float64, "act_high"),
    _array("adam_m", ("D", "m"), np.float32, "actor.adam_m"),
    _array("adam_v", ("D", "m"), np.float32, "actor.adam_v"),
    _array("adam_sigma_m", ("m",), np.float64, "actor.sigma_m"),
    _array("adam_sigma_v", ("m",), np.float64, "actor.sigma_v"),
    Array("recent_returns", (None,), np.float64,
          lambda md: np.array(md.recent_returns, np.float64),
          lambda md, v: md.recent_returns.extend(v.tolist())),
    # reward_scale='return_std' (hdpg/rewardscale.py): the running discounted return of
    # each env (one per env of the run that saved it) and the statistics of those returns.
    Array("reward_returns", (None,), np.float64, lambda md: md.reward_scaler.returns,
          lambda md, v: md.reward_scaler.set_returns(v), finite=True, when=REWARD_SCALE),
    Array("reward_ret_mean", (), np.float64, *_scaler_stat(0), finite=True, when=REWARD_SCALE),
    Array("reward_ret_var", (), np.float64, *_scaler_stat(1), finite=True, when=REWARD_SCALE),
    Array("reward_ret_count", (), np.float64, *_scaler_stat(2), finite=True, when=REWARD_SCALE),
)


def _set_rng_state(model, state):
    try:
        model.rng.bit_generator.state = state
    except (TypeError, ValueError, KeyError) as e:
        raise ModelFormatError(f"bad RNG state ({e})") from None


def _set_step(i):
    def set_(model, value):
        model.actor.adam_steps[i] = int(value)
    return set_


def _set_learn_rng(model, value):
    try:
        key, counter = (int(x) for x in value)
        model.learn_rng[:] = np.array([key, counter], np.uint64)
    except (TypeError, ValueError, OverflowError) as e:
        raise ModelFormatError(f"bad learn_rng state ({e})") from None


def _set_attr(name, kind):
    def set_(model, value):
        setattr(model, name, kind(value))
    return set_


def _meta(name, kind=None):
    """A counter kept as an attribute of the model."""
    return Meta(name, lambda md: getattr(md, name), _set_attr(name, kind) if kind else None)


META = (
    Meta("format", lambda md: FORMAT_NAME),
    Meta("format_version", lambda md: FORMAT_VERSION),
    Meta("hdpg_version", lambda md: _version()),
    _meta("env_id"),
    Meta("obs_shape", lambda md: [md.n]),
    Meta("action_shape", lambda md: [md.m]),
    _meta("dim"),
    Meta("config", lambda md: md.config.to_dict()),
    Meta("obs_count", lambda md: md.normalizer.count,
         lambda md, v: md.normalizer.set_state(md.normalizer.mean, md.normalizer.var, v)),
    Meta("sigma", lambda md: [float(x) for x in md.actor.sigma]),
    _meta("num_timesteps", int),
    _meta("num_updates", int),
    _meta("episodes", int),
    _meta("seed"),
    Meta("rng_state", lambda md: md.rng.bit_generator.state, _set_rng_state),
    Meta("adam_t", lambda md: int(md.actor.adam_steps[0]), _set_step(0)),
    Meta("adam_sigma_t", lambda md: int(md.actor.adam_steps[1]), _set_step(1)),
    # the learner's generator (key, words used); a file without it (written before
    # the update moved to C) starts the seed's stream afresh
    Meta("learn_rng", lambda md: [int(x) for x in md.learn_rng], _set_learn_rng),
    _meta("num_envs"),
    # the env's keyword arguments (HDPG(env_kwargs=...), --env-kwargs)
    Meta("env_kwargs", lambda md: md.env_kwargs,
         lambda md, v: setattr(md, "env_kwargs", dict(v or {}))),
)
# Keys a file may lack: written by later versions only ("num_envs" is informative).
OPTIONAL_META = ("num_envs", "env_kwargs", "learn_rng")
# Keys every file must have.
META_KEYS = tuple(k.name for k in META if k.name not in OPTIONAL_META)


def _version():
    from . import __version__
    return __version__


def _present(spec, config):
    """Whether a model of ``config`` (a dict, as in the file's meta) has row ``spec``."""
    return spec.when is None or spec.when(config)


def state_of(model: Any) -> Tuple[Arrays, MetaDict]:
    """(arrays, meta) of ``model``, as :func:`save_model` writes them."""
    config = model.config.to_dict()
    arrays = {a.name: a.get(model) for a in ARRAYS if _present(a, config)}
    return arrays, {k.name: k.get(model) for k in META}


def spaces_of(arrays: Arrays) -> Tuple[Any, Any]:
    """The (observation, action) Box spaces a model's arrays describe."""
    import gymnasium as gym
    obs = gym.spaces.Box(arrays["obs_low"], arrays["obs_high"], dtype=np.float64)
    act = gym.spaces.Box(arrays["act_low"].astype(np.float32),
                         arrays["act_high"].astype(np.float32), dtype=np.float32)
    return obs, act


def restore(model: Any, arrays: Arrays, meta: MetaDict) -> None:
    """Set ``model``'s state from validated ``arrays`` and ``meta``. The model must
    have been built with the file's sizes and config; rows without a setter were
    used to build it (or are derived)."""
    config = model.config.to_dict()
    for a in ARRAYS:
        if _present(a, config) and a.name in arrays:
            a.set(model, arrays[a.name])
    for k in META:
        if k.set is not None and k.name in meta:
            k.set(model, meta[k.name])


def save_model(path: PathLike, arrays: Arrays, meta: MetaDict) -> None:
    """Write ``arrays`` and ``meta`` to ``path`` atomically (hdpg.fileio)."""
    payload: Dict[str, Any] = dict(arrays)
    payload[META_KEY] = np.frombuffer(json.dumps(meta, sort_keys=True).encode("utf-8"), np.uint8)
    with atomic_write(path, "wb") as f:
        np.savez(f, **payload)


def load_model(path: PathLike) -> Tuple[Arrays, MetaDict]:
    """Read and validate a model file; return ``(arrays, meta)``.

    Raises FileNotFoundError when there is no file and ModelFormatError for
    anything else that is wrong with it.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no model file at {path}")
    with open(path, "rb") as f:
        head = f.read(8)
    if head == b"HDPGMODL":  # hdpg.export.MAGIC
        raise ModelFormatError(f"{path} is a policy exported for a board (hdpg export), not a "
                               f"model.npz: `hdpg info {path}` describes it, csrc's hdpg_run "
                               f"runs it; predict and eval take the model.npz it came from")
    if not zipfile.is_zipfile(path):
        raise ModelFormatError(f"{path}: not a readable model file (corrupt or truncated, "
                               f"or another kind of file: a model.npz is a zip archive, and "
                               f"this is none)")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError, zipfile.LargeZipFile) as e:
        raise ModelFormatError(f"{path}: not a readable model file "
                               f"(corrupt or truncated: {type(e).__name__}: {e})") from None
    if META_KEY not in data:
        raise ModelFormatError(f"{path}: no {META_KEY} entry; not an hdpg model")
    try:
        meta = json.loads(data.pop(META_KEY).tobytes().decode("utf-8"))
    except (ValueError, UnicodeDecodeError) as e:
        raise ModelFormatError(f"{path}: metadata is not valid JSON ({e})") from None
    validate(data, meta, where=path)
    return data, meta


def validate(arrays: Arrays, meta: Any, where: str = "model") -> None:
    """Check keys, version, shapes, dtypes and finiteness; raise ModelFormatError."""
    if not isinstance(meta, dict):
        raise ModelFormatError(f"{where}: metadata is not a JSON object")
    if meta.get("format") != FORMAT_NAME:
        raise ModelFormatError(f"{where}: format is {meta.get('format')!r}, not {FORMAT_NAME!r}")
    version = meta.get("format_version")
    if version != FORMAT_VERSION:
        raise ModelFormatError(f"{where}: format version {version!r} is not supported "
                               f"(this hdpg reads version {FORMAT_VERSION})")
    missing = [k for k in META_KEYS if k not in meta]
    if missing:
        raise ModelFormatError(f"{where}: metadata lacks {', '.join(missing)}")
    try:
        n = int(np.prod(meta["obs_shape"]))
        m = int(np.prod(meta["action_shape"]))
        D = int(meta["dim"])
    except (TypeError, ValueError):
        raise ModelFormatError(f"{where}: obs_shape/action_shape/dim are not sizes") from None
    if min(n, m, D) <= 0:
        raise ModelFormatError(f"{where}: non-positive size (n={n}, m={m}, D={D})")
    sizes = {"n": n, "m": m, "D": D}
    required = [a for a in ARRAYS if a.when is None]
    missing = [a.name for a in required if a.name not in arrays]
    if missing:
        raise ModelFormatError(f"{where}: missing array(s) {', '.join(missing)}")
    for spec in ARRAYS:
        if spec.name not in arrays or not _present(spec, meta.get("config")):
            continue
        a = arrays[spec.name]
        want = tuple(sizes[s] if s else a.shape[i] if i < a.ndim else -1
                     for i, s in enumerate(spec.shape))
        if a.shape != want:
            raise ModelFormatError(f"{where}: array {spec.name} has shape {a.shape}, "
                                   f"expected {want}")
        if a.dtype != spec.dtype:
            raise ModelFormatError(f"{where}: array {spec.name} has dtype {a.dtype}, "
                                   f"expected {np.dtype(spec.dtype)}")
        if spec.finite and not np.all(np.isfinite(a)):
            raise ModelFormatError(f"{where}: array {spec.name} holds NaN or inf")
    if not isinstance(meta.get("env_kwargs", {}), dict):
        raise ModelFormatError(f"{where}: env_kwargs is not a JSON object")
    if np.any(arrays["obs_var"] < 0):
        raise ModelFormatError(f"{where}: negative normaliser variance")
    for name in ("reward_ret_var", "reward_ret_count"):
        if name in arrays and arrays[name] < 0:
            raise ModelFormatError(f"{where}: negative {name}")
