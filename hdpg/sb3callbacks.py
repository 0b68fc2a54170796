"""Stable-Baselines3's own callbacks in :meth:`HDPG.learn` (issue 12).

SB3 calls a callback's ``on_step`` after every env step (every step of all the
envs at once, for a vector env) while it collects a rollout, and
``on_rollout_start`` / ``on_rollout_end`` around it. HDPG collects a batch in
one loop with no Python call per step to spare (hdpg/collect.py), so
:class:`SB3Callback` replays a batch's steps when it is complete, before its
update: ``on_step`` is called once per step of the batch, with the model's
``num_timesteps`` advanced step by step as SB3 would have it, then
``on_rollout_end``. An SB3 callback therefore sees what it would see in SB3
(the policy that collected the batch, the step counts it expects), except that
an ``on_step`` returning False stops training at the end of that batch, which
is then not trained on, rather than in the middle of it.

Works with SB3's ``CheckpointCallback``, ``EvalCallback`` (and its
``StopTrainingOnRewardThreshold``), ``CallbackList``, ``EveryNTimesteps`` and a
user's ``BaseCallback`` subclass; SB3 is not imported unless one is passed.
``self.locals`` holds ``{"total_timesteps", "batch_steps", "step"}`` (SB3's
rollout locals, the buffers and tensors of its PPO, have no HDPG equivalent).
"""
import sys

from .callbacks import BaseCallback


def is_sb3_callback(obj):
    """Whether ``obj`` is a Stable-Baselines3 callback (SB3 already imported)."""
    mod = sys.modules.get("stable_baselines3.common.callbacks")
    return mod is not None and isinstance(obj, mod.BaseCallback)


class SB3Callback(BaseCallback):
    """An SB3 callback driven by HDPG's learn() loop (see the module docstring)."""

    def __init__(self, callback):
        super().__init__()
        self.callback = callback

    def _init_callback(self):
        self.callback.init_callback(self.model)

    def _on_training_start(self):
        self.callback.on_training_start({"total_timesteps": self.total_timesteps}, {})

    def _on_rollout_start(self):
        self.callback.on_rollout_start()

    def _on_rollout_end(self, batch_steps):
        model, K = self.model, self.model.num_envs
        end = model.num_timesteps
        start = end - batch_steps
        go_on = True
        try:
            for t in range(-(-batch_steps // K)):
                model.num_timesteps = min(start + (t + 1) * K, end)
                self.callback.update_locals(
                    {"total_timesteps": self.total_timesteps, "batch_steps": batch_steps,
                     "step": t})
                if not self.callback.on_step():
                    go_on = False
                    break
        finally:
            model.num_timesteps = end
        self.callback.on_rollout_end()
        return go_on

    def _on_training_end(self):
        self.callback.on_training_end()
