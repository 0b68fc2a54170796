"""Evaluation of a policy on an env: returns, episode lengths and falls.

    from hdpg.evaluate import evaluate
    result = evaluate(model.policy("float32"), env, episodes=10, seed=0)
    result.mean, result.std, result.lengths, result.falls

``policy`` maps observation rows (K x n, float64) to actions (K x m); HDPG's
deterministic policies are ``model.policy(precision)``. Episode i is reset with
seed ``seed + i``, so one seed always plays the same episodes (``hdpg eval``,
:class:`hdpg.callbacks.EvalCallback` and ``bench/learning.py`` all run this).

A *fall* is an episode that the env ended itself (``terminated``: Hopper or
Walker2d falling, the pendulum tipping over) rather than the time limit
(``truncated``). An episode whose last step is both terminated and truncated
counts as a fall: the env said it ended.
"""
import dataclasses
from typing import Any, Callable, Dict, Tuple

import numpy as np

from .errors import ObservationError

__all__ = ["EvalResult", "evaluate", "ObservationError"]


@dataclasses.dataclass(frozen=True)
class EvalResult:
    """The episodes of one evaluation, in the order played."""

    returns: Tuple[float, ...]
    lengths: Tuple[int, ...]
    terminated: Tuple[bool, ...]  # per episode: ended by the env, not the time limit
    seed: int = 0                 # episode i was reset with seed + i

    @property
    def episodes(self) -> int:
        return len(self.returns)

    @property
    def falls(self) -> int:
        """Episodes that ended before the time limit (``terminated``)."""
        return int(sum(self.terminated))

    @property
    def mean(self) -> float:
        return float(np.mean(self.returns))

    @property
    def std(self) -> float:
        """Population standard deviation of the returns (ddof 0, as ``hdpg eval`` always gave)."""
        return float(np.std(self.returns))

    @property
    def mean_length(self) -> float:
        return float(np.mean(self.lengths))

    def to_dict(self) -> Dict[str, Any]:
        """Plain numbers and lists, for JSON."""
        return dict(episodes=self.episodes, seed=self.seed, mean_return=self.mean,
                    std_return=self.std, returns=list(self.returns), lengths=list(self.lengths),
                    falls=self.falls, mean_length=self.mean_length)


def evaluate(policy: Callable[[np.ndarray], np.ndarray], env: Any, episodes: int,
             seed: int = 0) -> EvalResult:
    """Play ``episodes`` episodes of ``policy`` (rows -> actions) on ``env`` (one
    gymnasium env, not a vector env); episode i is reset with ``seed + i``.

    Raises ObservationError (hdpg.errors) when the env returns an observation
    holding NaN or inf. Returns an :class:`EvalResult`.
    """
    if isinstance(episodes, bool) or int(episodes) != episodes or episodes < 1:
        raise ValueError(f"episodes={episodes!r}: must be a positive integer")
    returns, lengths, terminated = [], [], []
    for i in range(int(episodes)):
        obs, _ = env.reset(seed=int(seed) + i)
        total, steps, term, trunc = 0.0, 0, False, False
        while not (term or trunc):
            obs = np.asarray(obs, np.float64)
            if not np.all(np.isfinite(obs)):
                raise ObservationError(f"episode {i}: the env returned an observation "
                                       f"holding NaN or inf")
            action = policy(obs.reshape(1, -1))[0]
            obs, r, term, trunc, _ = env.step(action)
            total += float(r)
            steps += 1
        returns.append(total)
        lengths.append(steps)
        terminated.append(bool(term))
    return EvalResult(tuple(returns), tuple(lengths), tuple(terminated), int(seed))
