"""Stable-Baselines3's VecEnvs as HDPG training envs.

An SB3 VecEnv (``DummyVecEnv``, ``SubprocVecEnv``, ``VecNormalize`` or any
other wrapper) resets its sub-envs itself when an episode ends and reports the
end in ``dones`` and ``infos`` (``terminal_observation``,
``TimeLimit.truncated``). :class:`SB3VecEnv` presents it as a gymnasium vector
env with same-step autoreset, which is what hdpg.collect.VectorEnvCollector
reads: ``terminated`` and ``truncated`` flags, and the final observations in
``info["final_obs"]``. A VecNormalize stays what it is: HDPG then trains on its
normalised observations and rewards (and normalises the observations again,
which changes nothing but the scale).
"""
import sys

import numpy as np


def is_sb3_vec_env(env):
    """Whether ``env`` is an SB3 VecEnv (SB3 already imported)."""
    mod = sys.modules.get("stable_baselines3.common.vec_env")
    return mod is not None and isinstance(env, mod.VecEnv)


class SB3VecEnv:
    """An SB3 VecEnv with gymnasium's vector-env interface, same-step autoreset."""

    metadata = {"autoreset_mode": "same-step (SB3 VecEnv)"}

    def __init__(self, venv):
        self.venv = venv
        self.num_envs = venv.num_envs
        self.single_observation_space = venv.observation_space
        self.single_action_space = venv.action_space
        try:
            self.spec = venv.get_attr("spec")[0]
        except Exception:  # a VecEnv whose sub-envs cannot say
            self.spec = None

    def get_attr(self, name):
        return self.venv.get_attr(name)

    def reset(self, seed=None, options=None):
        if seed is not None:
            self.venv.seed(int(seed))  # SB3: env k gets seed + k at the next reset
        return self.venv.reset(), {}

    def step(self, actions):
        obs, rewards, dones, infos = self.venv.step(np.asarray(actions))
        dones = np.asarray(dones, bool)
        truncated = np.array([bool(i.get("TimeLimit.truncated", False)) for i in infos])
        truncated &= dones
        terminated = dones & ~truncated
        final = np.empty(self.num_envs, dtype=object)
        for k in np.flatnonzero(dones):
            final[k] = infos[k].get("terminal_observation")
        info = {"final_obs": final, "_final_obs": dones}
        episodes = [infos[k].get("episode") if dones[k] else None for k in range(self.num_envs)]
        if any(ep is not None for ep in episodes):  # SB3's Monitor, under any VecEnv wrapper
            info["episode"] = {key: np.array([ep[key] if ep is not None else 0
                                              for ep in episodes]) for key in ("r", "l")}
            info["_episode"] = np.array([ep is not None for ep in episodes])
        return obs, np.asarray(rewards, np.float64), terminated, truncated, info

    def close(self):
        self.venv.close()
