"""Building and checking the environments HDPG trains on.

HDPG needs 1-D Box observation and action spaces with finite action bounds.
An env is a gymnasium env, a gymnasium vector env (same-step or disabled
autoreset), an SB3 VecEnv (hdpg/sb3env.py), or a
:class:`hdpg.workers.WorkerPool` (K processes, one exchange per batch).
"""
import numpy as np

from .sb3env import SB3VecEnv, is_sb3_vec_env
from .workers import WorkerPool


class EnvError(ValueError):
    """The environment cannot be used: unknown id, not Box spaces, shapes that do not fit."""


def is_vector_env(env):
    import gymnasium as gym
    return isinstance(env, (gym.vector.VectorEnv, WorkerPool, SB3VecEnv))


def as_training_env(env):
    """``env`` as the collectors take it: an SB3 VecEnv wrapped (SB3VecEnv); a
    gymnasium vector env whose autoreset mode HDPG cannot train on refused
    (EnvError naming the fix); anything else as it is."""
    import gymnasium as gym
    if is_sb3_vec_env(env):
        return SB3VecEnv(env)
    if isinstance(env, gym.vector.VectorEnv):
        mode = env.metadata.get("autoreset_mode", gym.vector.AutoresetMode.NEXT_STEP)
        if mode == gym.vector.AutoresetMode.NEXT_STEP:
            raise EnvError(
                "this gymnasium vector env resets an ended episode at the next step "
                "(autoreset_mode NEXT_STEP, gymnasium's default), which puts a step that is "
                "not a transition into every batch; make it with "
                "vector_kwargs={'autoreset_mode': gym.vector.AutoresetMode.SAME_STEP} "
                "(or DISABLED), or pass the env id and num_envs to HDPG")
    return env


def autoreset_disabled(env):
    """Whether ``env`` is a gymnasium vector env that leaves ended envs to the caller."""
    import gymnasium as gym
    return (isinstance(env, gym.vector.VectorEnv)
            and env.metadata.get("autoreset_mode") == gym.vector.AutoresetMode.DISABLED)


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


def make_env(env_id, num_envs=1, vectorization="workers", processes=False):
    """A gymnasium env (num_envs == 1), or for num_envs > 1: a WorkerPool
    ("workers", the default: one process per env, one exchange per batch), or a
    gymnasium AsyncVectorEnv / SyncVectorEnv ("async" / "sync", same-step autoreset).
    ``processes``: a WorkerPool also for one env (``overlap_update`` collects in
    worker processes).

    Raises EnvError for an unknown id.
    """
    import gymnasium as gym
    route_mujoco_warnings()
    try:
        spec = gym.spec(env_id)
    except gym.error.Error as e:
        raise EnvError(f"unknown env id {env_id!r} ({e})") from None
    if num_envs == 1 and not processes:
        return gym.make(spec)
    if vectorization == "workers" or processes:
        return WorkerPool(env_id, num_envs)
    mode = gym.vector.AutoresetMode.SAME_STEP
    fns = [lambda: gym.make(spec) for _ in range(num_envs)]
    if vectorization == "async":
        return gym.vector.AsyncVectorEnv(fns, autoreset_mode=mode)
    if vectorization == "sync":
        return gym.vector.SyncVectorEnv(fns, autoreset_mode=mode)
    raise ValueError(f"vectorization={vectorization!r}: must be workers, async or sync")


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
