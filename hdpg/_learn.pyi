# Type stub of the compiled extension hdpg._learn (hdpg/_learn.pyx and the
# hdpg/_checks.pxi it includes): one HDPG update in C (csrc/hdpg_learn.h).

from typing import Any, Protocol, Sequence, Union

import numpy as np
from numpy.typing import NDArray
from typing_extensions import TypeAlias

from hdpg._kernels import KernelError as KernelError

__all__ = ["Learner", "stats_merge", "gae", "rng_words", "rng_permutation", "rng_normal"]

# hdpg_status code -> its C name (hdpg/_checks.pxi)
STATUS_NAMES: dict[int, str]

# a C double argument: a Python float (or int) or a NumPy floating scalar (e.g. np.float32)
_Float: TypeAlias = Union[float, np.floating[Any]]

# terminated / truncated flags: bool, or uint8 (bool is read as uint8, a view)
_Flags: TypeAlias = Union[NDArray[np.bool_], NDArray[np.uint8]]
# the generator's state (key, counter)
_RngState: TypeAlias = Union[Sequence[int], NDArray[np.uint64]]

# what Learner.update reads of a batch (an hdpg.rollout.RolloutBuffer)
class _Batch(Protocol):
    @property
    def T(self) -> int: ...
    @property
    def K(self) -> int: ...
    @property
    def cos(self) -> NDArray[np.float32]: ...
    @property
    def sin(self) -> NDArray[np.float32]: ...
    @property
    def actions(self) -> NDArray[np.float32]: ...
    @property
    def logp(self) -> NDArray[np.float32]: ...
    @property
    def values(self) -> NDArray[np.float32]: ...
    @property
    def rewards(self) -> NDArray[np.float64]: ...
    @property
    def terminated(self) -> _Flags: ...
    @property
    def truncated(self) -> _Flags: ...
    @property
    def trunc_values(self) -> NDArray[np.float64]: ...
    @property
    def last_values(self) -> NDArray[np.float64]: ...
    @property
    def raw_obs(self) -> NDArray[np.float64]: ...
    @property
    def merged_rows(self) -> int: ...

class Learner:
    # config: an HDPGConfig or any object with its fields (e.g. a SimpleNamespace)
    def __init__(self, config: Any, n: int, m: int, D: int, K: int, T_max: int) -> None: ...
    @property
    def n(self) -> int: ...
    @property
    def m(self) -> int: ...
    @property
    def D(self) -> int: ...
    @property
    def K(self) -> int: ...
    @property
    def T_max(self) -> int: ...
    @property
    def q15(self) -> bool: ...
    # sigma of the schedule after `steps` env steps, in place on state's arrays
    def begin_batch(self, state: dict[str, NDArray[Any]], steps: _Float) -> None: ...
    # one update of state's arrays (by name, hdpg.update.learn_state) -> diagnostics
    def update(
        self,
        state: dict[str, NDArray[Any]],
        buf: _Batch,
        progress: _Float,
        parallel: bool = False,
    ) -> dict[str, float]: ...

# merge rows (nb, n) into mean, var (n,), count (1,); refresh mean32, inv_std32; in place
def stats_merge(
    mean: NDArray[np.float64],
    var: NDArray[np.float64],
    count: NDArray[np.float64],
    mean32: NDArray[np.float32],
    inv_std32: NDArray[np.float32],
    rows: NDArray[np.float64],
    eps: _Float,
) -> None: ...

# (returns, advantages), float64 (T, K)
def gae(
    rewards: NDArray[np.float64],
    values: NDArray[np.float32],
    terminated: _Flags,
    truncated: _Flags,
    trunc_values: NDArray[np.float64],
    last_values: NDArray[np.float64],
    gamma: _Float,
    lam: _Float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...

# (count uint64 words, the state (key, counter) after them)
def rng_words(state: _RngState, count: int) -> tuple[NDArray[np.uint64], tuple[int, int]]: ...
# (a permutation of 0..N-1, the state after it)
def rng_permutation(state: _RngState, N: int) -> tuple[NDArray[np.int64], tuple[int, int]]: ...
# (count standard normals, the state after them)
def rng_normal(state: _RngState, count: int) -> tuple[NDArray[np.float64], tuple[int, int]]: ...
