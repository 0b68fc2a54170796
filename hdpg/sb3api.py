"""The parts of Stable-Baselines3's model API that apply to HDPG, so that an SB3
script with ``PPO`` replaced by ``HDPG`` keeps working.

- ``HDPG("MlpPolicy", env, ...)``: SB3 passes the policy first (:func:`parse_args`). HDPG has one
  policy (the linear actor over the encoding), SB3's "MlpPolicy" counterpart: that name
  is accepted and the env is taken from the next argument; "CnnPolicy" and
  "MultiInputPolicy" (images, dict observations) are refused.
- SB3's hyperparameter names are translated (:data:`SB3_NAMES`); ``n_steps``
  is per env in SB3 and ``update_every`` counts all envs, so it is multiplied
  by ``num_envs``. ``device`` may only be "cpu" or "auto" (HDPG has no GPU
  path) and ``policy_kwargs`` must be empty (there is no network to shape).
- :class:`SB3Methods`: ``get_env``, ``n_envs``, ``set_random_seed``,
  ``get_parameters`` / ``set_parameters``, ``get_vec_normalize_env`` and
  ``logger`` / ``set_logger`` (SB3's Logger when SB3 is installed, which its
  callbacks record into; a :class:`NullLogger` otherwise).
"""
import os
import re
import sys

import numpy as np

from .callbacks import BaseCallback
from .env import is_vector_env

# SB3 PPO's name -> HDPGConfig's field.
SB3_NAMES = {
    "learning_rate": "lr",
    "n_steps": "update_every",
    "batch_size": "minibatch_size",
    "n_epochs": "epochs",
    "clip_range": "clip_eps",
    "normalize_advantage": "norm_adv",
}


def is_policy_name(value):
    """SB3's first argument ("MlpPolicy", "MultiInputPolicy", ...)."""
    return isinstance(value, str) and value.endswith("Policy")


def positive_int(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
        raise ValueError(f"{name}={value!r}: must be a positive integer")
    return int(value)


def parse_args(env, sb3_env, dim, num_envs, hyperparameters):
    """HDPG's constructor arguments as SB3 users write them: ``HDPG("MlpPolicy", env)``
    or ``HDPG(env, D)``. Returns (env, dim, num_envs, hyperparameters in HDPG's names,
    tensorboard_log)."""
    if is_policy_name(env):  # SB3's PPO("MlpPolicy", env, ...): HDPG has one policy
        if env != "MlpPolicy":
            raise ValueError(f"HDPG({env!r}, env): HDPG has one policy, SB3's 'MlpPolicy' "
                             f"counterpart (linear over an encoding of a 1-D Box "
                             f"observation); images (CnnPolicy) and dict observations "
                             f"(MultiInputPolicy) have none")
        if sb3_env is None:
            raise ValueError(f"HDPG({env!r}, env): pass the env after the policy name")
        env = sb3_env
    elif sb3_env is not None:  # HDPG(env, D)
        if dim is not None or isinstance(sb3_env, bool) or \
                not isinstance(sb3_env, (int, np.integer)):
            raise TypeError(f"HDPG(env, {sb3_env!r}): the second argument is D (an "
                            f"integer), or the env after an SB3 policy name")
        dim = sb3_env
    if env is None:
        raise ValueError("HDPG needs an env (or use HDPG.load)")
    hyperparameters = dict(hyperparameters)
    tensorboard_log = hyperparameters.pop("tensorboard_log", None)
    if tensorboard_log is not None:
        summary_writer_class()  # a clear error now, not at learn()
    num_envs = positive_int("num_envs", num_envs)
    if dim is not None:
        dim = positive_int("dim", dim)
    return env, dim, num_envs, translate(hyperparameters, num_envs), tensorboard_log


def save_path(path):
    """Where ``save(path)`` writes: ``path``, with ".zip" added when it has no suffix, as
    SB3's save does (a model file is a zip archive whatever its name)."""
    path = os.fspath(path)
    return path if os.path.splitext(path)[1] else path + ".zip"


def load_path(path):
    """The file ``load(path)`` reads: ``path``, or ``path + ".zip"`` when only that exists
    (SB3 loads "final" and "final.zip" alike)."""
    path = os.fspath(path)
    if not os.path.exists(path) and not path.endswith(".zip") and os.path.isfile(path + ".zip"):
        return path + ".zip"
    return path


def translate(hyperparameters, num_envs):
    """HDPG's hyperparameters from a dict that may use SB3's names (a new dict);
    raises ValueError for an SB3 option HDPG cannot honour."""
    hp = dict(hyperparameters)
    device = hp.pop("device", "auto")
    if device not in ("auto", "cpu"):
        raise ValueError(f"device={device!r}: HDPG runs on the CPU only; use 'cpu' or 'auto'")
    if hp.pop("policy_kwargs", None):
        raise ValueError("policy_kwargs: HDPG has no network to configure (its policy is "
                         "linear over the encoding; set dim= for its size)")
    for sb3, ours in SB3_NAMES.items():
        if sb3 in hp:
            if ours in hp:
                raise ValueError(f"pass {sb3} or {ours}, not both")
            value = hp.pop(sb3)
            hp[ours] = value * num_envs if sb3 == "n_steps" else value
    return hp


class NullLogger:
    """SB3's Logger interface doing nothing (without SB3 installed)."""

    def record(self, key, value, exclude=None):
        pass

    def record_mean(self, key, value, exclude=None):
        pass

    def dump(self, step=0):
        pass

    def get_dir(self):
        return None


class SB3Methods:
    """SB3's model methods, for :class:`hdpg.agent.HDPG`."""

    @property
    def logger(self):
        """SB3's Logger (printing with verbose >= 1), made on first use; SB3's callbacks
        record their figures into it."""
        if getattr(self, "_logger", None) is None:
            try:
                from stable_baselines3.common.logger import HumanOutputFormat, Logger
            except ImportError:
                self._logger = NullLogger()
            else:
                import sys
                formats = [HumanOutputFormat(sys.stdout)] if self.verbose >= 1 else []
                self._logger = Logger(folder=None, output_formats=formats)
        return self._logger

    def set_logger(self, logger):
        """Use ``logger`` (e.g. ``stable_baselines3.common.logger.configure(...)``)."""
        self._logger = logger

    @property
    def n_envs(self):
        return self.num_envs

    def get_env(self):
        """The env the model trains on as SB3's ``get_env`` gives it, a VecEnv: an SB3
        VecEnv as it was given; with SB3 installed, a single gymnasium env in a
        ``DummyVecEnv`` over that same env (made once; SB3's EvalCallback expects the
        training env to be a VecEnv, like its eval env); otherwise the env as it is.
        None when there is none."""
        from .sb3env import SB3VecEnv
        if isinstance(self.env, SB3VecEnv):
            return self.env.venv
        if self.env is None or is_vector_env(self.env) or "stable_baselines3" not in sys.modules:
            return self.env
        cached = getattr(self, "_vec_view", None)
        if cached is None or cached[0] is not self.env:
            from stable_baselines3.common.vec_env import DummyVecEnv
            env = self.env
            cached = self._vec_view = (env, DummyVecEnv([lambda: env]))
        return cached[1]

    def get_vec_normalize_env(self):
        """The VecNormalize the training env is or wraps, when it is an SB3 VecEnv;
        otherwise None (HDPG normalises observations itself, in the model)."""
        from .sb3env import SB3VecEnv
        if not isinstance(self.env, SB3VecEnv):
            return None
        from stable_baselines3.common.vec_env import unwrap_vec_normalize
        return unwrap_vec_normalize(self.env.venv)

    def set_random_seed(self, seed=None):
        """Draw everything random from here on from ``seed``: the noise, the shuffles and
        the env resets (the envs restart at the next learn()). H and B are part of the
        model and stay as drawn."""
        self._seed_generators(0 if seed is None else seed)
        if self.collector is not None:
            self.collector.obs = None

    def get_parameters(self):
        """Every array of the model, by the names of its file format (copies)."""
        from . import modelio
        arrays, _ = modelio.state_of(self)
        return {name: np.array(a, copy=True) for name, a in arrays.items()}

    def set_parameters(self, load_path_or_dict, exact_match=True):
        """Set the model's arrays from :meth:`get_parameters`'s dict or from a model file
        of the same sizes; with ``exact_match`` every array must be given."""
        from . import modelio
        if isinstance(load_path_or_dict, dict):
            given = dict(load_path_or_dict)
        else:
            given, _ = modelio.load_model(load_path_or_dict)
        arrays, meta = modelio.state_of(self)
        unknown = sorted(set(given) - set(arrays))
        if unknown:
            raise ValueError(f"unknown parameter(s): {', '.join(unknown)}")
        missing = sorted(set(arrays) - set(given))
        if exact_match and missing:
            raise ValueError(f"missing parameter(s): {', '.join(missing)}")
        arrays.update(given)
        modelio.validate(arrays, meta, where="parameters")
        modelio.restore(self, arrays, meta)


# ---- tensorboard_log -----------------------------------------------------------------
# progress stats -> TensorBoard tag (SB3's names where SB3 has one)
TENSORBOARD_TAGS = {
    "mean_return_100": "rollout/ep_rew_mean", "approx_kl": "train/approx_kl",
    "clip_frac": "train/clip_fraction", "explained_variance": "train/explained_variance",
    "sigma": "train/std", "steps_per_s": "time/fps", "eval_return": "eval/mean_reward",
    "eval_length": "eval/mean_ep_length",
}


def summary_writer_class():
    """tensorboardX's SummaryWriter, or torch's; ValueError saying what to install."""
    try:
        from tensorboardX import SummaryWriter
    except ImportError:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            raise ValueError("tensorboard_log needs a TensorBoard writer: pip install "
                             "'hdpg[tensorboard]' (tensorboardX), or torch with tensorboard") \
                from None
    return SummaryWriter


def run_folder(tensorboard_log, tb_log_name, reset_num_timesteps):
    """SB3's run folder: ``<log>/<name>_<k>``, k one past the latest, or the latest
    itself when a learn() call continues (``reset_num_timesteps=False``) a run."""
    pattern = re.compile(re.escape(tb_log_name) + r"_(\d+)$")
    ids = [int(m.group(1)) for m in map(pattern.match, os.listdir(tensorboard_log)
                                        if os.path.isdir(tensorboard_log) else []) if m]
    latest = max(ids, default=0)
    k = latest if (latest and not reset_num_timesteps) else latest + 1
    return os.path.join(tensorboard_log, f"{tb_log_name}_{k}")


class VerboseLog(BaseCallback):
    """verbose >= 1: one printed line every ``every`` updates (SB3's log_interval)."""

    def __init__(self, every):
        super().__init__()
        self.every = every

    def _on_update(self):
        stats, model = self.stats, self.model
        if stats["updates"] % self.every == 0:
            print(f"steps {stats['env_steps']}  updates {stats['updates']}  episodes "
                  f"{stats['episodes']}  mean return (last {len(model.recent_returns)}) "
                  f"{stats['mean_return_100']:.1f}  sigma {stats['sigma']:.3f}  "
                  f"{stats['steps_per_s']:.0f} steps/s", flush=True)
        return True


def learn_callbacks(model, callback, log_interval, tb_log_name, reset_num_timesteps,
                    progress_bar=False):
    """``callback`` with SB3's own outputs of learn() added: the printed line of
    ``verbose`` >= 1 every ``log_interval`` updates (not beside a progress bar, which
    shows the same), and TensorBoard scalars with ``tensorboard_log``."""
    extra = []
    if model.verbose >= 1 and not progress_bar:
        extra.append(VerboseLog(max(1, int(log_interval or 1))))
    if model.tensorboard_log:
        extra.append(TensorBoardCallback(run_folder(model.tensorboard_log, tb_log_name,
                                                    reset_num_timesteps)))
    if not extra:
        return callback
    return ([] if callback is None else [callback]) + extra


class TensorBoardCallback(BaseCallback):
    """Each update's figures as TensorBoard scalars at the model's step count."""

    def __init__(self, folder):
        super().__init__()
        self.folder = folder
        self.writer = None

    def _on_training_start(self):
        # One event file per learn() call; the suffix keeps two calls in the same second
        # (a continued run) from writing the same file name.
        self.writer = summary_writer_class()(self.folder,
                                             filename_suffix=f".from{self.num_timesteps}")

    def _on_update(self):
        for key, tag in TENSORBOARD_TAGS.items():
            value = self.stats.get(key)
            if isinstance(value, (int, float, np.floating)) and np.isfinite(value):
                self.writer.add_scalar(tag, float(value), self.num_timesteps)
        return True

    def _on_training_end(self):
        if self.writer is not None:
            self.writer.close()
