"""Building and checking the environments HDPG trains on.

HDPG needs 1-D Box observation and action spaces with finite action bounds.
An env is a gymnasium env, a gymnasium vector env (any autoreset mode), an
SB3 VecEnv (hdpg/sb3env.py), or a
:class:`hdpg.workers.WorkerPool` (K processes, one exchange per batch).
"""
import numpy as np

from .errors import EnvError
from .sb3env import SB3VecEnv, is_sb3_vec_env
from .workers import WorkerPool

__all__ = ["EnvError", "make_env", "as_training_env", "check_spaces", "check_fits",
           "env_id_of", "num_envs_of", "is_vector_env", "resets_ended_envs"]


def is_vector_env(env):
    import gymnasium as gym
    return isinstance(env, (gym.vector.VectorEnv, WorkerPool, SB3VecEnv))


def as_training_env(env):
    """``env`` as the collectors take it: an SB3 VecEnv wrapped (SB3VecEnv); a
    gymnasium vector env that would put a reset into a batch refused (EnvError);
    anything else as it is."""
    import gymnasium as gym
    if is_sb3_vec_env(env):
        return SB3VecEnv(env)
    if autoreset_mode(env) == gym.vector.AutoresetMode.NEXT_STEP:
        base = env.unwrapped
        if isinstance(base, gym.vector.AsyncVectorEnv) and not base.shared_memory:
            # its workers clear a pending autoreset only when they reset into shared memory
            raise EnvError("an AsyncVectorEnv with shared_memory=False and autoreset_mode "
                           "NEXT_STEP resets an env again at the step after its reset; make it "
                           "with shared_memory=True or autoreset_mode SAME_STEP")
    return env


def autoreset_mode(env):
    """The autoreset mode of a gymnasium vector env (gymnasium's default, NEXT_STEP, when
    it does not say, as gymnasium's own wrappers assume), else None."""
    import gymnasium as gym
    if not isinstance(env, gym.vector.VectorEnv):
        return None
    return env.metadata.get("autoreset_mode", gym.vector.AutoresetMode.NEXT_STEP)


def resets_ended_envs(env):
    """Whether the collector resets the ended envs of ``env`` itself (with
    ``options={"reset_mask": ...}``, right after the step that ended them): a gymnasium
    vector env with autoreset DISABLED, or NEXT_STEP, whose next step would otherwise
    spend on the reset an action that is not a transition (that reset cancels the
    pending autoreset). Either then gives the batches of SAME_STEP."""
    import gymnasium as gym
    return autoreset_mode(env) in (gym.vector.AutoresetMode.DISABLED,
                                   gym.vector.AutoresetMode.NEXT_STEP)


def route_mujoco_warnings():
    """MuJoCo's warnings to Python instead of stderr and a MUJOCO_LOG.TXT in the working
    folder: deprecation notes about gymnasium's own model files (HalfCheetah's
    'settotalmass', at every env made) to the "hdpg.mujoco" logger at debug level,
    any other (a simulation going unstable) as a Python RuntimeWarning, which Python
    shows once per message. Left alone when a handler is already installed."""
    try:
        import mujoco
    except ImportError:
        return
    if mujoco.get_mju_user_warning() is not None:
        return

    def warning(msg):
        text = str(msg).strip()
        if "deprecated" in text:
            import logging
            logging.getLogger("hdpg.mujoco").debug("MuJoCo: %s", text)
        else:
            import warnings
            warnings.warn(f"MuJoCo: {text}", RuntimeWarning, stacklevel=2)
    mujoco.set_mju_user_warning(warning)


def make_env(env_id, num_envs=1, vectorization="workers", env_kwargs=None):
    """The one place an env is made from an id: a gymnasium env (num_envs == 1), or for
    num_envs > 1 a WorkerPool ("workers", the default: one process per env, one
    exchange per batch), or a gymnasium AsyncVectorEnv / SyncVectorEnv ("async" /
    "sync", same-step autoreset).

    ``env_id`` may be gymnasium's "module:EnvId" (the module, which registers the env,
    is imported first; see docs/custom-envs.md); ``env_kwargs`` go to the env's
    constructor (gym.make's keyword arguments). Raises EnvError for an unknown id or a
    module that cannot be imported.
    """
    import gymnasium as gym
    route_mujoco_warnings()  # before a WorkerPool forks: its workers inherit it
    spec = env_spec(env_id)
    kwargs = dict(env_kwargs or {})
    if num_envs == 1:
        return gym.make(spec, **kwargs)
    if vectorization == "workers":
        return WorkerPool(spec, num_envs, kwargs)
    mode = gym.vector.AutoresetMode.SAME_STEP
    fns = [lambda: gym.make(spec, **kwargs) for _ in range(num_envs)]
    if vectorization == "async":
        return gym.vector.AsyncVectorEnv(fns, autoreset_mode=mode)
    if vectorization == "sync":
        return gym.vector.SyncVectorEnv(fns, autoreset_mode=mode)
    raise ValueError(f"vectorization={vectorization!r}: must be workers, async or sync")


def import_env_module(name):
    """Import a module that registers envs (``--gym-packages``, the "module:" of an id);
    EnvError when it cannot be imported.

    The current folder is importable, first, as under ``python -m`` (rl-zoo3's
    ``python -m rl_zoo3.train --env my_envs:Reach-v0`` finds ./my_envs.py): the
    ``hdpg`` script, unlike ``python -m``, does not put it on ``sys.path`` itself. It
    stays there, so that worker processes unpickle the env's classes from it too."""
    import importlib
    import os
    import sys
    cwd = os.getcwd()
    if not any(os.path.abspath(p or os.curdir) == cwd for p in sys.path):
        sys.path.insert(0, cwd)
    try:
        importlib.import_module(name)
    except ImportError as e:
        raise EnvError(f"cannot import {name!r}, the module that should register the env "
                       f"({e}); is it in the current folder, installed, "
                       "or on PYTHONPATH?") from None


def env_spec(env_id):
    """gymnasium's EnvSpec of ``env_id`` ("EnvId" or "module:EnvId"); EnvError if unknown."""
    import gymnasium as gym
    if not isinstance(env_id, str) or not env_id:
        raise EnvError(f"env id {env_id!r}: must be a non-empty string")
    module, _, name = env_id.rpartition(":")
    if module:
        import_env_module(module)
    try:
        return gym.spec(name)
    except gym.error.Error as e:
        hint = ("" if module else "; an env of your own: --env module:EnvId, with the module "
                "that registers it importable (docs/custom-envs.md)")
        raise EnvError(f"unknown env id {env_id!r} ({e}){hint}") from None


def check_spaces(env):
    """(single observation space, single action space) of ``env``, checked: 1-D Boxes
    with finite action bounds. Raises EnvError naming what does not fit."""
    import gymnasium as gym
    if is_vector_env(env):
        obs_space, act_space = env.single_observation_space, env.single_action_space
    else:
        obs_space, act_space = env.observation_space, env.action_space
    if not isinstance(act_space, gym.spaces.Box):
        raise EnvError(f"HDPG needs a continuous (Box) action space; this env has "
                       f"{type(act_space).__name__} {act_space}")
    if not isinstance(obs_space, gym.spaces.Box):
        raise EnvError(f"HDPG needs a Box observation space; this env has "
                       f"{type(obs_space).__name__}")
    if not (np.all(np.isfinite(act_space.low)) and np.all(np.isfinite(act_space.high))):
        raise EnvError("HDPG needs finite action bounds")
    if len(obs_space.shape) != 1 or len(act_space.shape) != 1:
        raise EnvError(f"HDPG needs 1-D Box spaces; got observations {obs_space.shape}, "
                       f"actions {act_space.shape}")
    return obs_space, act_space


def check_fits(env, n, m, act_low, act_high):
    """check_spaces, and that the spaces fit a model of observation size n, action
    size m and these action bounds; returns the spaces."""
    obs_space, act_space = check_spaces(env)
    name = env_id_of(env) or "given"
    if (obs_space.shape[0], act_space.shape[0]) != (n, m):
        raise EnvError(f"the model has observation size {n} and action size {m}; "
                       f"env {name} has {obs_space.shape[0]} and {act_space.shape[0]}")
    if not (np.array_equal(act_space.low, act_low) and np.array_equal(act_space.high, act_high)):
        raise EnvError(f"the model's action bounds differ from those of env {name}")
    return obs_space, act_space


def env_id_of(env):
    """The gymnasium id of ``env`` (of its sub-envs for a vector env), or None."""
    spec = getattr(env, "spec", None)
    if spec is None and is_vector_env(env):
        try:
            spec = env.get_attr("spec")[0]
        except Exception:  # a vector env that cannot say
            spec = None
    return getattr(spec, "id", None)


def num_envs_of(env):
    return env.num_envs if is_vector_env(env) else 1
