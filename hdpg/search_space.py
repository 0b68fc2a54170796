"""The space ``hdpg tune`` searches: the default one, a space file read and checked
against HDPGConfig's fields, and a point of it drawn by an Optuna trial."""
from __future__ import annotations

import dataclasses
from typing import Any, Dict

from .config import HDPGConfig
from .errors import TuneError
from .hyperparams import HyperparamsError, read_document

# The default search space: the hyperparameters that moved learning in
# docs/algorithm.md's measurements, each over a range inside its field's domain
# (checked by check_space). "log" ranges are sampled on a log scale; "choices"
# default to the field's own (one_of) choices.
DEFAULT_SPACE: Dict[str, Dict[str, Any]] = {
    "lr": {"low": 3e-5, "high": 3e-3, "log": True},
    "sigma_init": {"low": 0.2, "high": 1.0},
    "sigma_half_life": {"low": 1e5, "high": 1e6, "log": True},
    "bandwidth": {"low": 0.5, "high": 8.0, "log": True},
    "gamma": {"low": 0.9, "high": 0.999},
    "gae_lambda": {"low": 0.8, "high": 1.0},
    "clip_eps": {"low": 0.1, "high": 0.4},
    "epochs": {"low": 3, "high": 20},
    "minibatch_size": {"choices": [64, 125, 250, 500, 1000]},
    "update_every": {"choices": [1000, 2000, 3000, 4000, 6000]},
    "critic_beta": {"low": 0.01, "high": 0.3, "log": True},
    "critic_epochs": {"low": 3, "high": 20},
    "reward_scale": {},
    "noise_color": {"low": 0.0, "high": 0.75},
}


def check_space(space: Dict[str, Dict[str, Any]], where: str = "the space") -> Dict[str, Dict]:
    """The space with each entry completed and checked: a name that is an HDPGConfig
    field, and either ``choices`` (non-empty, each in the field's domain; a one_of
    field's own choices when none are given) or ``low`` < ``high`` (both in the
    domain, integers for an integer field) with an optional ``log``."""
    fields = {f.name: f for f in dataclasses.fields(HDPGConfig)}
    out = {}
    for name, entry in space.items():
        if name not in fields:
            raise TuneError(f"{where}: unknown hyperparameter {name!r}")
        if not isinstance(entry, dict) or set(entry) - {"low", "high", "log", "choices"}:
            raise TuneError(f"{where}: {name} must be a table of low, high, log or choices")
        check = fields[name].metadata["check"]
        entry = dict(entry)
        if "choices" not in entry and "low" not in entry and check.choices:
            entry["choices"] = list(check.choices)
        if "choices" in entry:
            choices = entry["choices"]
            if not isinstance(choices, list) or not choices:
                raise TuneError(f"{where}: {name}: empty range (no choices)")
            values = choices
        else:
            if "low" not in entry or "high" not in entry:
                raise TuneError(f"{where}: {name} needs low and high, or choices")
            low, high = entry["low"], entry["high"]
            if not low < high:
                raise TuneError(f"{where}: {name}: empty range (low {low!r} >= high {high!r})")
            if entry.get("log") and low <= 0:
                raise TuneError(f"{where}: {name}: a log range needs low > 0")
            values = [low, high]
        for v in values:
            try:
                check.check(name, v)
            except ValueError as e:
                raise TuneError(f"{where}: {e}") from None
        out[name] = entry
    if not out:
        raise TuneError(f"{where}: no hyperparameter to search")
    return out


def read_space(path: str) -> Dict[str, Dict]:
    """A space file: TOML, one table per hyperparameter (``[lr]`` with ``low``,
    ``high``, ``log``, or ``choices``), checked by :func:`check_space`."""
    try:
        return check_space(read_document(path), path)
    except HyperparamsError as e:
        raise TuneError(str(e)) from None


def suggest(trial, space: Dict[str, Dict]) -> Dict[str, Any]:
    """One point of ``space`` drawn by an Optuna trial."""
    params = {}
    for name, e in space.items():
        if "choices" in e:
            params[name] = trial.suggest_categorical(name, e["choices"])
        elif isinstance(e["low"], int) and isinstance(e["high"], int):
            params[name] = trial.suggest_int(name, e["low"], e["high"], log=bool(e.get("log")))
        else:
            params[name] = trial.suggest_float(name, float(e["low"]), float(e["high"]),
                                               log=bool(e.get("log")))
    return params
