"""The HDPG agent, with the user API of Stable-Baselines3.

    model = HDPG("Walker2d-v4", dim=1500, seed=0)
    model.learn(1_000_000, progress_bar=True)
    model.save("model.npz")
    model = HDPG.load("model.npz")
    action, _ = model.predict(obs, deterministic=True)

The agent is the model's state and SB3's surface; each stage lives in its own
module:

- hdpg/env.py: making envs from an id and checking them;
- hdpg/training.py: a learn() call, learn -> collect_rollouts -> train;
- hdpg/collect.py, hdpg/workers.py: one batch of ``update_every`` steps;
- hdpg/backend.py: the forward pass and critic in float32 or int16;
- hdpg/update.py: returns, advantages, the actor and critic updates;
- hdpg/modelio.py: the checkpoint schema, save and load;
- hdpg/callbacks.py: progress, logging, checkpoints during learn();
- hdpg/sb3api.py: SB3's arguments and methods.
"""
from __future__ import annotations

import collections
import os
from typing import Any, Callable, Dict, Optional, Tuple, Union

import numpy as np

from . import modelio, training
from .actor import Actor
from .backend import make_backend
from .collect import ValueOf
from .config import HDPGConfig
from .encoder import Encoder
from .env import as_training_env, check_fits, check_spaces, env_id_of, make_env, num_envs_of
from .errors import EnvError, ForcedStop, ModelFormatError, ObservationError
from .normalizer import RunningNormalizer
from .rewardscale import RewardScaler
from .sb3api import SB3Methods, learn_callbacks, load_path, parse_args, save_path

__all__ = ["HDPG", "EnvError", "ObservationError", "ForcedStop", "make_env"]

PathLike = Union[str, "os.PathLike[str]"]
Policy = Callable[[np.ndarray], np.ndarray]


def _count(name, value):
    """A positive whole number of steps (1e6 is accepted: SB3 users write it)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or value != int(value) or value <= 0:
        raise ValueError(f"{name}={value!r}: must be a positive integer")
    return int(value)


def _observation_rows(observation, n):
    """(rows (K x n) float64, whether one observation was given) of what predict() takes;
    ObservationError for a shape that does not fit or a NaN/inf."""
    obs = np.asarray(observation, np.float64)
    single = obs.ndim == 1
    rows = obs.reshape(1, -1) if single else obs
    if rows.ndim != 2 or rows.shape[1] != n:
        raise ObservationError(f"observation of shape {obs.shape} does not fit this model "
                               f"(observation size {n})")
    if not np.all(np.isfinite(rows)):
        raise ObservationError("observation holds NaN or inf")
    return rows, single


class HDPG(SB3Methods):
    """Hyperdimensional policy-based RL agent (see the module docstring).

    Parameters
    ----------
    env : gymnasium env, gymnasium vector env (any autoreset mode), or env id; or
        an SB3 policy name ("MlpPolicy"), followed by the env (``sb3_env``).
    sb3_env : the env, when ``env`` is an SB3 policy name; otherwise D may be given
        here, as ``HDPG(env, 1500)``.
    dim : hypervector dimension D (default by env id, see HDPGConfig.dim).
    seed : one integer from which H, B, the noise, the env resets and every
        shuffle are drawn (one np.random.Generator).
    num_envs : with an env id, the number of parallel envs.
    preset : "default" or "paper" (HDPGConfig.preset).
    config : an HDPGConfig (then ``preset`` and ``hyperparameters`` must be empty).
    vectorization : with num_envs > 1, "workers" (processes, one exchange per
        batch), "sync" or "async" (gymnasium's vector envs).
    env_kwargs : with an env id, the env's keyword arguments (saved with the model, so
        that evaluation and resuming make the same env).
    verbose : 1 prints a line of progress every ``log_interval`` updates of learn().
    **hyperparameters : any HDPGConfig field, or SB3 PPO's name for it
        (hdpg.sb3api.SB3_NAMES; SB3's ``HDPG("MlpPolicy", env, ...)`` works too).
    """

    def __init__(self, env: Any, sb3_env: Any = None, dim: Optional[int] = None, seed: int = 0,
                 num_envs: int = 1, preset: str = "default",
                 config: Optional[HDPGConfig] = None, vectorization: str = "workers",
                 verbose: int = 0, env_kwargs: Optional[Dict[str, Any]] = None,
                 **hyperparameters: Any) -> None:
        env, dim, num_envs, hyperparameters, tensorboard_log = parse_args(
            env, sb3_env, dim, num_envs, hyperparameters)
        env_id = env if isinstance(env, str) else env_id_of(env)
        if config is not None:
            if hyperparameters:
                raise ValueError("pass either config or hyperparameters, not both")
            cfg = HDPGConfig.from_dict(config.to_dict())
        else:
            cfg = HDPGConfig.preset(preset, env_id=env_id, **hyperparameters)
        if dim is not None:
            cfg.dim = dim
        self._setup(cfg, seed, env_id, verbose)
        self.tensorboard_log = tensorboard_log
        self.env_kwargs = dict(env_kwargs or {})
        owns = isinstance(env, str)
        if owns:
            env = make_env(env, num_envs, vectorization, self.env_kwargs)
        env = as_training_env(env)
        obs_space, act_space = check_spaces(env)
        self._build(obs_space, act_space, cfg.dim_for(env_id), self.rng)
        self._attach(env, owns)

    def _setup(self, cfg: HDPGConfig, seed: int, env_id: Optional[str], verbose: int = 0) -> None:
        """The state every model has before its arrays exist."""
        self.config = cfg
        self.tensorboard_log = None
        self.env_id = env_id
        self.env_kwargs = {}
        self.verbose = verbose
        self._seed_generators(seed)
        self.env = self.collector = None
        self._owns_env = False
        self.num_envs = 1
        self.num_timesteps = self.num_updates = self.episodes = 0
        self.recent_returns: collections.deque[float] = collections.deque(maxlen=100)
        # SB3's: {"r", "l"} of the last 100 episodes, the env's own when a Monitor says
        self.ep_info_buffer: collections.deque[Dict[str, Any]] = collections.deque(maxlen=100)
        self.last_stats: Dict[str, Any] = {}
        self.meta: Optional[Dict[str, Any]] = None  # a loaded model's file metadata

    def _seed_generators(self, seed):
        """The training generator of ``seed``, and predict's (never training's stream)."""
        self.seed = int(seed)
        self.rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(self.seed)))
        self._predict_rng = np.random.default_rng([self.seed, 1])
        # The learner's counter-based generator (csrc/rng.c): (key, words used).
        key = np.random.SeedSequence([self.seed, 2]).generate_state(1, np.uint64)[0]
        self.learn_rng = np.array([key, 0], np.uint64)

    def _build(self, obs_space, act_space, D, rng=None):
        """The model's parts for these spaces: H and B drawn from ``rng``, or zeros
        (to be filled by modelio.restore)."""
        cfg = self.config
        self.observation_space, self.action_space = obs_space, act_space
        self.n, self.m, self.dim = obs_space.shape[0], act_space.shape[0], int(D)
        self.obs_low = obs_space.low.astype(np.float64)
        self.obs_high = obs_space.high.astype(np.float64)
        self.act_low = act_space.low.astype(np.float64)
        self.act_high = act_space.high.astype(np.float64)
        if rng is not None and cfg.projection == "hash":
            self.encoder = Encoder.hashed(self.n, self.dim, cfg.bandwidth, cfg.obs_clip,
                                          seed=int(rng.integers(1 << 32)))
        elif rng is not None:
            self.encoder = Encoder.random(self.n, self.dim, cfg.bandwidth, rng)
        else:
            self.encoder = Encoder(np.zeros((self.n, self.dim), np.float32),
                                   np.zeros(self.dim, np.float32))
        self.actor = Actor(self.dim, self.m, cfg)
        self.normalizer = RunningNormalizer(self.n, cfg.obs_clip, enabled=cfg.normalize_obs)
        self.reward_scaler = RewardScaler()  # used with reward_scale='return_std'
        self.backend = make_backend(cfg.precision, self.encoder.H, self.encoder.B)
        self._forward_rows = ValueOf(self.n, self.m, self.dim)

    @property
    def critic(self):
        return self.backend.critic

    # ------------------------------------------------------------------ env
    def _attach(self, env, owns):
        self.env, self._owns_env = env, owns
        self.env_id = self.env_id or env_id_of(env)
        self.num_envs = num_envs_of(env)
        self.collector = training.make_collector(self, env)

    def set_env(self, env: Any) -> None:
        """Attach an env (or an env id) to this model; its shapes and bounds must fit."""
        owns = isinstance(env, str)
        if owns:
            env = make_env(env, env_kwargs=self.env_kwargs)
        env = as_training_env(env)
        obs_space, act_space = check_fits(env, self.n, self.m, self.act_low, self.act_high)
        self.observation_space, self.action_space = obs_space, act_space
        self._attach(env, owns)

    # --------------------------------------------------------------- learn
    def learn(self, total_timesteps: Union[int, float], callback: Any = None,
              log_interval: int = 1, tb_log_name: str = "HDPG",
              reset_num_timesteps: bool = False, progress_bar: bool = False) -> "HDPG":
        """Train for ``total_timesteps`` more env steps (counted over all envs).

        Steps come in batches of ``update_every`` (the last one shorter if needed)
        and each batch ends with one update, after which ``callback`` is told
        (hdpg.callbacks; a plain function ``f(model, stats)`` works too; False
        stops). SIGINT finishes the running update or drops the partial batch
        (the model stays at the last update), then raises KeyboardInterrupt, so a
        checkpoint saved afterwards is consistent. Returns self.

        SB3's arguments: with ``verbose`` >= 1 a line of progress is printed every
        ``log_interval`` updates; with ``tensorboard_log`` each update's figures go
        to TensorBoard in ``<tensorboard_log>/<tb_log_name>_<k>`` (SB3's tags);
        ``reset_num_timesteps=True`` starts the step and episode counts from 0, which
        also restarts σ's schedule (SB3's default is True; HDPG's is False, so that a
        second learn() call continues the run).
        """
        total = _count("total_timesteps", total_timesteps)
        if reset_num_timesteps:
            self.num_timesteps = self.episodes = 0
            self.recent_returns.clear()
        callback = learn_callbacks(self, callback, log_interval, tb_log_name,
                                   reset_num_timesteps, progress_bar)
        if self.env is None:
            if not self.env_id:
                raise ValueError("this model has no env; pass one with set_env()")
            self.set_env(self.env_id)
        training.learn(self, total, callback, progress_bar)
        return self

    def bound(self, precision=None):
        """The forward pass of the model as it stands (hdpg.forward.BoundModel), by the
        backend, or with ``precision="float32"`` by the float kernels."""
        norm = self.normalizer
        bind = self.backend.bind_float32 if precision == "float32" else self.backend.bind
        return bind(norm.mean32, norm.inv_std32, norm.clip, self.actor.C)

    @property
    def mean_return_100(self) -> float:
        return float(np.mean(self.recent_returns)) if self.recent_returns else float("nan")

    # ------------------------------------------------------------- predict
    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = False) -> Tuple[np.ndarray, Any]:
        """SB3's predict: actions (clipped to the bounds) for one or a batch of observations.

        ``observation`` is (n,) or (K, n); returns ``(action, state)`` with action
        (m,) or (K, m) of the action space's dtype; ``state`` is passed through
        (HDPG has no recurrent state). Stochastic actions draw from a generator
        of their own, so predicting never changes training's random stream.
        """
        rows, single = _observation_rows(observation, self.n)
        mu = self.action_mean(rows)
        if not deterministic:
            mu = mu + self.actor.sigma * self._predict_rng.standard_normal(mu.shape)
        action = np.clip(mu, self.act_low, self.act_high).astype(self.action_space.dtype)
        return (action[0] if single else action), state

    def action_mean(self, obs_rows: Any, precision: Optional[str] = None) -> np.ndarray:
        """μ (K x m, float64) for raw observations (K x n), by the model's backend, or
        with ``precision="float32"`` by the float kernels whatever the backend."""
        try:
            return self._forward_rows.means(self.bound(precision).forward,
                                            np.asarray(obs_rows, np.float64))
        except ValueError as e:
            raise ObservationError(f"observation rejected: {e}") from None

    def policy(self, precision: str = "float32") -> Policy:
        """A deterministic policy ``f(obs_rows (K x n)) -> actions (K x m)`` at ``precision``:
        "float32" runs the float kernels, "int16" quantises this model (the FPGA
        fixed-point model, docs/fixed-point.md). Actions are clipped to the bounds."""
        if precision == "float32":
            return lambda rows: np.clip(self.action_mean(rows, "float32"), self.act_low,
                                        self.act_high)
        if precision == "int16":
            from .q15.backend import int16_policy
            return int16_policy(modelio.state_of(self)[0], self.config, self.act_low,
                                self.act_high)
        raise ValueError(f"unknown precision {precision!r} (float32 or int16)")

    # ------------------------------------------------------------ save/load
    def save(self, path: PathLike) -> None:
        """Write the model to ``path`` (model.npz format, atomically); a path without a
        suffix gets ".zip", as in SB3."""
        modelio.save_model(save_path(path), *modelio.state_of(self))

    @classmethod
    def load(cls, path: PathLike, env: Any = None, num_envs: Optional[int] = None,
             **overrides: Any) -> "HDPG":
        """Load a model saved by :meth:`save`; ``overrides`` change hyperparameters.

        ``env`` (an env, an id, or None) is attached when given; its shapes must
        fit the model (EnvError otherwise). Without one the model predicts, and
        ``learn`` makes the env from the stored id. ``path`` may leave out the ".zip"
        that :meth:`save` added. Raises FileNotFoundError or
        hdpg.errors.ModelFormatError for a missing or bad file.
        """
        path = load_path(path)
        arrays, meta = modelio.load_model(path)
        try:
            cfg = HDPGConfig.from_saved(meta["config"])
        except (TypeError, ValueError) as e:
            raise ModelFormatError(f"{path}: bad hyperparameters ({e})") from None
        self = cls.__new__(cls)  # overrides: e.g. a longer run with another setting
        self._setup(cfg.with_overrides(**overrides), meta["seed"], meta["env_id"])
        self._build(*modelio.spaces_of(arrays), meta["dim"])
        try:
            modelio.restore(self, arrays, meta)
        except ModelFormatError as e:
            raise ModelFormatError(f"{path}: {e}") from None
        self.meta = meta
        if isinstance(env, str):
            env = make_env(env, num_envs or 1, env_kwargs=self.env_kwargs)
            self.set_env(env)
            self._owns_env = True
        elif env is not None:
            self.set_env(env)
        return self

    def close(self) -> None:
        """Close the env if this model made it."""
        if self.env is not None and self._owns_env:
            try:
                self.env.close()
            except Exception:  # a vector env whose workers died on SIGINT
                pass
        self.env = self.collector = None

    def __repr__(self):
        return f"HDPG(env={self.env_id!r}, dim={self.dim}, steps={self.num_timesteps})"
