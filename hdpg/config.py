"""Every hyperparameter of HDPG, its default and its meaning, in one place.

The CLI options (``cli/_options.py``) and ``config.json`` are generated from
:class:`HDPGConfig`; nothing else lists hyperparameters. Each field carries its
help text in ``metadata["help"]`` and its domain in ``metadata["check"]``: one of
the named :class:`Constraint` objects below, which both checks a value
(:meth:`HDPGConfig.validate`) and gives the click type of the field's option, so
a domain is stated once, beside its field. Rules that tie two fields together
live in :meth:`HDPGConfig.validate`.

The defaults are the settings that learned best in the measurements recorded in
``docs/algorithm.md`` ("The reference measurements" and after): bandwidth 3,
Adam at 1e-4·σ/σ₀, σ₀ = 0.6 halving every 300k steps to 0.05, GAE λ = 0.95,
per-batch advantage normalisation, a critic trained for 10 shuffled epochs at
β = 0.05. ``preset="paper"`` gives the settings the paper states or implies
(see :data:`PRESETS`); where the paper gives no number, the one we chose is
named there.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, Optional, Tuple

from . import hyperparams
from .hyperparams import env_family  # noqa: F401 - the name the package has long used

# Hypervector dimension by environment family when --dim is not given: the
# paper's D for its two tasks, 1000 otherwise.
DIM_BY_ENV = {"HalfCheetah": 1000, "Walker2d": 1500, "Pendulum": 500}
DEFAULT_DIM = 1000

# Per-env differences from the "default" preset: the tables of the hyperparameter
# file the package ships (hdpg/hyperparams.toml, read at the end of this module),
# chosen for an env id by hdpg.hyperparams.lookup (its exact id, else its family);
# explicit options override them. The file says which measurements chose each entry.
ENV_DEFAULTS: Dict[str, Dict[str, Any]] = {}


class Constraint:
    """The domain of a hyperparameter, stated once beside its field.

    :meth:`check` raises ValueError ``"name=value: why"`` for a value outside the
    domain; :meth:`click_type` is the click type of the field's CLI option (click is
    imported only then), so that the CLI refuses the same values before a config is
    built and ``--help`` shows the range. Where a click type cannot say all of it
    (click's FloatRange lets ``inf`` through), :meth:`check` still runs on the built
    config and the CLI reports its ValueError against the same option.
    """

    def __init__(self, why: str, test: Callable[[Any], bool], click_type: Callable[[Any], Any],
                 choices: Tuple[str, ...] = ()):
        self.why = why
        self.choices = choices
        self._test = test
        self._click_type = click_type

    def accepts(self, value) -> bool:
        return bool(self._test(value))

    def check(self, name: str, value) -> None:
        if not self.accepts(value):
            raise ValueError(f"{name}={value!r}: {self.why}")

    def click_type(self):
        import click
        return self._click_type(click)

    def __repr__(self):
        return f"Constraint({self.why!r})"


def _is_int(v):
    return isinstance(v, int) and not isinstance(v, bool)


def _is_real(v):
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


positive_int = Constraint("must be a positive integer", lambda v: _is_int(v) and v > 0,
                          lambda click: click.IntRange(min=1))
non_negative_int = Constraint("must be a non-negative integer", lambda v: _is_int(v) and v >= 0,
                              lambda click: click.IntRange(min=0))
unit_interval = Constraint("must be in [0, 1]", lambda v: _is_real(v) and 0 <= v <= 1,
                           lambda click: click.FloatRange(0.0, 1.0))
unit_interval_open_above = Constraint(
    "must be in [0, 1)", lambda v: _is_real(v) and 0 <= v < 1,
    lambda click: click.FloatRange(0.0, 1.0, max_open=True))
unit_interval_open_below = Constraint(
    "must be in (0, 1]", lambda v: _is_real(v) and 0 < v <= 1,
    lambda click: click.FloatRange(0.0, 1.0, min_open=True))
positive_finite = Constraint(
    "must be a positive finite number", lambda v: _is_real(v) and math.isfinite(v) and v > 0,
    lambda click: click.FloatRange(min=0.0, min_open=True))
non_negative = Constraint("must be >= 0", lambda v: _is_real(v) and v >= 0,  # nan fails
                          lambda click: click.FloatRange(min=0.0))
colour_exponent = Constraint("must be in [0, 2] (white to brown)",
                             lambda v: _is_real(v) and 0 <= v <= 2,
                             lambda click: click.FloatRange(0.0, 2.0))
finite = Constraint("must be a finite number", lambda v: _is_real(v) and math.isfinite(v),
                    lambda click: click.FLOAT)
boolean = Constraint("must be true or false", lambda v: isinstance(v, bool),
                     lambda click: click.BOOL)


def one_of(*choices: str) -> Constraint:
    """One of a few names (a click.Choice on the CLI)."""
    return Constraint(f"must be one of {', '.join(choices)}", lambda v: v in choices,
                      lambda click: click.Choice(choices), choices=choices)


# One message wherever int16 meets a model without observation normalisation.
INT16_NEEDS_NORMALIZATION = ("int16 needs observation normalisation (normalize_obs: its clip "
                             "bounds |s| for the fixed-point scale)")


def _f(default, help, check: Constraint):
    """A dataclass field with its help text and its domain as metadata. A field whose
    default is None also takes None (meaning: chosen elsewhere, e.g. D by env)."""
    return field(default=default, metadata=dict(help=help, check=check))


@dataclass
class HDPGConfig:
    """Hyperparameters of HDPG (symbols as in docs/algorithm.md, "The contract")."""

    dim: Optional[int] = _f(
        None, "Hypervector dimension D. Default by env id: HalfCheetah 1000, Walker2d 1500, "
              "Pendulum 500, anything else 1000.", check=positive_int)
    update_every: int = _f(
        3000, "Environment steps collected per update (summed over --num-envs; rounded up to "
              "a multiple of it).", check=positive_int)
    gamma: float = _f(0.99, "Discount factor γ.", check=unit_interval)
    gae_lambda: float = _f(
        0.95, "GAE λ for advantages and critic targets; 1.0 is the paper's Monte Carlo "
              "return R_t - V(S_t).", check=unit_interval)
    critic_target: str = _f(
        "gae", "What the critic regresses on: 'gae' (λ-return Â_t + V(S_t)) or 'mc' (the paper's "
               "R_t: the discounted return to go plus γ^k·V at a truncation or batch end, "
               "whatever λ the advantages use).", check=one_of("gae", "mc"))
    clip_eps: float = _f(0.2, "PPO clip range ε of the probability ratio.", check=positive_finite)
    bandwidth: float = _f(
        3.0, "Kernel bandwidth: H ~ N(0, 1/bandwidth²). 1 is the paper's N(0, 1).",
        check=positive_finite)
    projection: str = _f(
        "gaussian", "How H and B are drawn from the seed: 'gaussian' (NumPy's generator) "
                    "or 'hash' (a counter-based generator that a board reruns from a "
                    "32-bit seed, so that `hdpg export --projection generated` leaves H "
                    "and B out of flash; H is then an Irwin-Hall approximation of the "
                    "same Gaussian, exactly on the int16 grid; docs/embedding.md).",
        check=one_of("gaussian", "hash"))
    normalize_obs: bool = _f(
        True, "Normalise observations with running mean/variance (updated once per batch, "
              "saved in the model).", check=boolean)
    obs_norm_every: int = _f(
        0, "Merge the observations collected so far into the normaliser's statistics every "
           "k env steps while a batch is collected (k = 1: per step, as SB3's VecNormalize); "
           "0 merges the batch once, after its update (as docs/algorithm.md says). Not "
           "with --num-envs worker processes.", check=non_negative_int)
    obs_clip: float = _f(10.0, "Clip normalised observations to ±obs_clip.",
                         check=positive_finite)
    reward_scale: str = _f(
        "none", "Scale the rewards the update trains on: 'none', or 'return_std' (SB3 "
                "VecNormalize's norm_reward: divide by the running std of the discounted "
                "return per env, statistics merged per batch and saved with the model; "
                "episode returns stay raw). docs/algorithm.md, 'Reward scaling'.",
        check=one_of("none", "return_std"))
    reward_clip: float = _f(
        10.0, "Clip the scaled rewards to ±reward_clip (reward_scale='return_std'; SB3's "
              "clip_reward).", check=positive_finite)

    sigma_mode: str = _f(
        "schedule", "How σ evolves: 'schedule' (σ = max(σ_min, σ₀·0.5^(steps/half_life)), "
                    "the paper's annealing) or 'learned' (a state-independent log σ trained "
                    "by Adam on the same clipped loss).",
        check=one_of("schedule", "learned"))
    sigma_init: float = _f(0.6, "Initial policy standard deviation σ₀.", check=positive_finite)
    sigma_min: float = _f(0.05, "Floor of σ (both modes).", check=positive_finite)
    sigma_half_life: float = _f(
        300_000.0, "Env steps over which the scheduled σ halves; 0 keeps σ constant.",
        check=non_negative)
    noise_color: float = _f(
        0.0, "Colour β of the exploration noise over time: each env's noise in a batch has "
             "power spectrum 1/f^β (0: white, as PPO; 1: pink; Hollenstein et al. 2024, "
             "'Colored noise in PPO'). Every step's noise stays exactly N(0, σ²), so the "
             "update's probabilities are unchanged; only consecutive steps are correlated.",
        check=colour_exponent)
    log_sigma_lr: float = _f(3e-4, "Adam rate of log σ when sigma_mode='learned'.",
                             check=positive_finite)
    optimizer: str = _f(
        "adam", "Actor optimiser: 'adam' or 'sgd' (plain gradient ascent, the paper's).",
        check=one_of("adam", "sgd"))
    lr: float = _f(1e-4, "Actor learning rate at σ = σ₀.", check=positive_finite)
    lr_sigma_power: float = _f(
        1.0, "The actor rate is lr·(σ/σ₀)^p: 1 for Adam (docs/algorithm.md: fixed rate with a "
             "shrinking σ diverges), 2 suits plain gradient ascent, 0 keeps it fixed.",
        check=finite)
    adam_beta1: float = _f(0.9, "Adam β₁.", check=unit_interval_open_above)
    adam_beta2: float = _f(0.999, "Adam β₂.", check=unit_interval_open_above)
    adam_eps: float = _f(1e-8, "Adam ε.", check=positive_finite)
    lr_anneal: bool = _f(
        True, "Decay the actor rate linearly to 0 over the learn() call's target step count "
              "(CleanRL's anneal_lr: factor 1 - steps_before_batch/target; with hdpg train "
              "the target is --steps, so a resumed run continues the same decay). On by "
              "default: on five seeds "
              "it ended no run below 92% of its best (docs/algorithm.md, 'Five seeds').",
        check=boolean)
    epochs: int = _f(10, "Actor epochs over each batch.", check=positive_int)
    minibatch_size: int = _f(250, "Actor minibatch size (3000/250 = 12 minibatches).",
                             check=positive_int)
    norm_adv: bool = _f(True, "Normalise advantages to zero mean, unit std per batch.",
                        check=boolean)
    target_kl: float = _f(
        0.0, "Stop the actor epochs early when the approximate KL exceeds this; 0 = never.",
        check=non_negative)
    critic_beta: float = _f(
        0.05, "Critic step β of paper eq. 6 (moves V(S_t) by β·δ, so 0 < β ≤ 1).",
        check=unit_interval_open_below)
    critic_epochs: int = _f(10, "Critic epochs over each batch.", check=positive_int)
    critic_shuffle: bool = _f(
        True, "Shuffle the critic's sample order every epoch (in trajectory order the "
              "critic tracks only the latest samples; docs/algorithm.md).", check=boolean)
    parallel_update: bool = _f(
        True, "Run the critic's update in a second thread while the actor's runs (they are "
              "independent given the advantages; the result is bit-identical either way).",
        check=boolean)
    precision: str = _f(
        "float32", "Arithmetic of training: 'float32', or 'int16' (every forward pass and the "
                   "critic update in fixed point with int64 accumulators and an int32 critic "
                   "master copy; the actor's master copy of C stays float32; "
                   "hdpg/q15/backend.py).",
        check=one_of("float32", "int16"))

    # ------------------------------------------------------------------
    def validate(self) -> "HDPGConfig":
        """Raise ValueError naming the first field whose value is out of its domain (the
        field's ``check``), then the rules that tie fields together."""
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is None and f.default is None:
                continue  # "not given": chosen elsewhere (D by env)
            f.metadata["check"].check(f.name, value)
        if self.sigma_min > self.sigma_init:
            raise ValueError(f"sigma_min={self.sigma_min!r}: must not exceed sigma_init")
        if self.precision == "int16":
            try:
                self.check_int16()
            except ValueError as e:
                raise ValueError(f"precision='int16': {e}") from None
        return self

    def check_int16(self) -> "HDPGConfig":
        """Raise ValueError (one message, :data:`INT16_NEEDS_NORMALIZATION`) unless a model
        with this config can run in int16: the fixed-point scale of the normalised
        observation comes from obs_clip, so there must be a normaliser. For a trained
        model's config too (``hdpg export``, ``policy("int16")``), whatever precision it
        was trained in."""
        if not self.normalize_obs:
            raise ValueError(INT16_NEEDS_NORMALIZATION)
        return self

    def with_overrides(self, **overrides) -> "HDPGConfig":
        """This config with ``overrides`` set in place (an unknown name is a ValueError),
        then validated."""
        names = {f.name for f in dataclasses.fields(self)}
        for k, v in overrides.items():
            if k not in names:
                raise ValueError(f"unknown hyperparameter {k!r}")
            setattr(self, k, v)
        return self.validate()

    def dim_for(self, env_id: Optional[str]) -> int:
        """D for this env: the explicit ``dim``, else the per-env default."""
        if self.dim is not None:
            return self.dim
        family = env_family(env_id)
        for prefix, d in DIM_BY_ENV.items():
            if family and family.startswith(prefix):
                return d
        return DEFAULT_DIM

    def to_dict(self) -> Dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Dict[str, Any]) -> "HDPGConfig":
        """Build from a dict, refusing unknown keys (a typo must not pass silently)."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown hyperparameter(s): {', '.join(unknown)}")
        return cls(**d).validate()

    @classmethod
    def from_saved(cls, d: Dict[str, Any]) -> "HDPGConfig":
        """The config stored in a model file, which may hold the fields of variants that
        were removed (:data:`REMOVED`). A removed field at the value the kept algorithm
        runs is dropped; at any other value the file was trained by a removed variant,
        and a UserWarning says that training would continue with the kept one (the
        model's arrays do not depend on the variant: it predicts as it did)."""
        d = dict(d)
        for name, (inert, why) in REMOVED.items():
            if name not in d:
                continue
            value = d.pop(name)
            if inert is not _ANY and value != inert:
                warnings.warn(f"this model was trained with {name}={value!r}, which hdpg no "
                              f"longer has ({why}); it predicts as it did, and further "
                              f"training runs the default algorithm", UserWarning, stacklevel=3)
        if d.get("sigma_mode") == "progress":
            d["sigma_mode"] = "schedule"
            warnings.warn("this model was trained with sigma_mode='progress', which hdpg no "
                          f"longer has ({REMOVED_WHY}); further training schedules σ by "
                          f"env steps", UserWarning, stacklevel=3)
        return cls.from_dict(d)

    @classmethod
    def preset(cls, name: str = "default", env_id: Optional[str] = None,
               **overrides) -> "HDPGConfig":
        """The named preset, then (for "default") the env's entry of ENV_DEFAULTS, then
        ``overrides``."""
        if name not in PRESETS:
            raise ValueError(f"unknown preset {name!r} (known: {', '.join(PRESETS)})")
        per_env = env_defaults(env_id)[1] if name == "default" else {}
        return cls.from_dict({**PRESETS[name], **per_env, **overrides})


# Fields of variants that lost on five seeds and were removed (docs/algorithm.md keeps
# their tables; git keeps their code): name -> (the value at which the kept algorithm
# ran, or _ANY for a parameter of a removed variant; why it went). Model files that
# hold them still load (HDPGConfig.from_saved); so does sigma_mode='progress'.
_ANY = object()
REMOVED_WHY = "it lost to the defaults on five seeds: docs/algorithm.md"
REMOVED: Dict[str, Tuple[Any, str]] = {
    "policy_step": ("adam", REMOVED_WHY),
    "target_kl_step": (_ANY, REMOVED_WHY),
    "natural_damping": (_ANY, REMOVED_WHY),
    "critic_solver": ("eq6", REMOVED_WHY),
    "critic_ridge": (_ANY, REMOVED_WHY),
    "lr_adapt_kl": (0.0, REMOVED_WHY),
    "overlap_update": (False, REMOVED_WHY),
    "critic_shuffle_block": (1, "a leftover of an older kernel; 1 shuffles single samples"),
    "sde_every": (0, "gSDE's state-dependent noise lost on every seed it ran: docs/algorithm.md"),
    "norm_adv_minibatch": (False, "advantages normalised per minibatch lost on the held-out "
                                  "seeds: docs/algorithm.md"),
}

# Presets: differences from the defaults.
PRESETS: Dict[str, Dict[str, Any]] = {
    "default": {},
    # The paper (DAC 2022) taken literally: H ~ N(0,1), Monte Carlo advantage
    # R_t - V(S_t) (λ = 1) without normalisation, plain gradient ascent at a fixed
    # rate, the critic trained sample by sample in trajectory order, σ annealed at
    # a fixed rate. The paper states no rate, no σ₀/σ_min/annealing rate and no
    # epoch counts: lr = 1e-5 (1e-3 and 1e-4 diverge: approx KL > 100 per update on
    # HalfCheetah once σ is small), σ halving every 30k steps from 0.6 to 0.05 and
    # 10 epochs are our choices, named here so that config.json shows them.
    "paper": dict(bandwidth=1.0, gae_lambda=1.0, norm_adv=False, optimizer="sgd", lr=1e-5,
                  lr_anneal=False,
                  lr_sigma_power=0.0, sigma_half_life=30_000.0, critic_shuffle=False),
}


def check_values(values: Dict[str, Any], where: str) -> Dict[str, Any]:
    """``values`` when every key is an HDPGConfig field and every value is in that field's
    domain; a ValueError (hdpg.hyperparams.HyperparamsError) naming ``where`` otherwise.
    The ``check`` of the hyperparameter file readers (hdpg.hyperparams)."""
    fields = {f.name: f for f in dataclasses.fields(HDPGConfig)}
    for name, value in values.items():
        if name not in fields:
            raise hyperparams.HyperparamsError(f"{where}: unknown hyperparameter {name!r}")
        try:
            fields[name].metadata["check"].check(name, value)
        except ValueError as e:
            raise hyperparams.HyperparamsError(f"{where}: {e}") from None
    return values


def read_hyperparams(path: str) -> Dict[str, Dict[str, Any]]:
    """The checked tables of a hyperparameter file (``hdpg train --hyperparams FILE``)."""
    return hyperparams.read(path, check_values)


def env_defaults(env_id: Optional[str]) -> Tuple[Optional[str], Dict[str, Any]]:
    """``(table, values)``: the per-env defaults that the "default" preset applies to
    ``env_id`` (:data:`ENV_DEFAULTS`, the exact id's table, else its family's)."""
    return hyperparams.lookup(ENV_DEFAULTS, env_id)


ENV_DEFAULTS.update(read_hyperparams(hyperparams.SHIPPED))
