"""``model.npz``: save (atomically), load and validate an HDPG model.

The file is a plain NumPy ``.npz`` that loads with ``allow_pickle=False``:
arrays (below) plus one entry ``__meta__``, a uint8 array holding UTF-8 JSON
(format name and version, env id, shapes, D, hyperparameters, normaliser count,
σ, steps done, RNG state, ...). ``load_model`` checks every key, shape, dtype and
the format version, and raises :class:`ModelFormatError` naming what is wrong.

Arrays, with n = observation size, m = action size, D = dimension:

============== ========= ======== =========================================
name           shape     dtype    meaning
============== ========= ======== =========================================
H              (n, D)    float32  base hypervectors
B              (D,)      float32  bias
C              (D, m)    float32  actor model hypervectors
M_re, M_im     (D,)      float32  critic model (real, imaginary)
log_sigma      (m,)      float64  log σ of the policy
obs_mean       (n,)      float64  normaliser mean
obs_var        (n,)      float64  normaliser variance
obs_low/high   (n,)      float64  observation space bounds (may be ±inf)
act_low/high   (m,)      float64  action space bounds
adam_m, adam_v (D, m)    float32  actor Adam moments (resume)
adam_sigma_m/v (m,)      float64  log σ Adam moments (resume)
recent_returns (k,)      float64  last ≤100 episode returns (progress)
============== ========= ======== =========================================
"""
import json
import os
import zipfile

import numpy as np

from .fileio import atomic_write

FORMAT_NAME = "hdpg-model"
FORMAT_VERSION = 1
META_KEY = "__meta__"

# name -> (shape in terms of n, m, D, or None for any length; dtype)
ARRAYS = {
    "H": (("n", "D"), np.float32),
    "B": (("D",), np.float32),
    "C": (("D", "m"), np.float32),
    "M_re": (("D",), np.float32),
    "M_im": (("D",), np.float32),
    "log_sigma": (("m",), np.float64),
    "obs_mean": (("n",), np.float64),
    "obs_var": (("n",), np.float64),
    "obs_low": (("n",), np.float64),
    "obs_high": (("n",), np.float64),
    "act_low": (("m",), np.float64),
    "act_high": (("m",), np.float64),
    "adam_m": (("D", "m"), np.float32),
    "adam_v": (("D", "m"), np.float32),
    "adam_sigma_m": (("m",), np.float64),
    "adam_sigma_v": (("m",), np.float64),
    "recent_returns": ((None,), np.float64),
}
# Arrays whose values must be finite (a NaN here means a broken model).
FINITE = ("H", "B", "C", "M_re", "M_im", "log_sigma", "obs_mean", "obs_var")
META_KEYS = ("format", "format_version", "hdpg_version", "env_id", "obs_shape", "action_shape",
             "dim", "config", "obs_count", "num_timesteps", "num_updates", "episodes",
             "seed", "rng_state", "adam_t", "adam_sigma_t")


class ModelFormatError(ValueError):
    """A model file is missing pieces, corrupt, truncated or of another format version."""


def save_model(path, arrays, meta):
    """Write ``arrays`` and ``meta`` to ``path`` atomically (hdpg.fileio)."""
    payload = dict(arrays)
    payload[META_KEY] = np.frombuffer(json.dumps(meta, sort_keys=True).encode("utf-8"), np.uint8)
    with atomic_write(path, "wb") as f:
        np.savez(f, **payload)


def load_model(path):
    """Read and validate a model file; return ``(arrays, meta)``.

    Raises FileNotFoundError when there is no file and ModelFormatError for
    anything else that is wrong with it.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no model file at {path}")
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


def validate(arrays, meta, where="model"):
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
    missing = [k for k in ARRAYS if k not in arrays]
    if missing:
        raise ModelFormatError(f"{where}: missing array(s) {', '.join(missing)}")
    for name, (shape, dtype) in ARRAYS.items():
        a = arrays[name]
        want = tuple(sizes[s] if s else a.shape[i] if i < a.ndim else -1
                     for i, s in enumerate(shape))
        if a.shape != want:
            raise ModelFormatError(f"{where}: array {name} has shape {a.shape}, expected {want}")
        if a.dtype != dtype:
            raise ModelFormatError(f"{where}: array {name} has dtype {a.dtype}, "
                                   f"expected {np.dtype(dtype)}")
    for name in FINITE:
        if not np.all(np.isfinite(arrays[name])):
            raise ModelFormatError(f"{where}: array {name} holds NaN or inf")
    if np.any(arrays["obs_var"] < 0):
        raise ModelFormatError(f"{where}: negative normaliser variance")
