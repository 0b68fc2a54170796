"""hdpg_loop_defaults (csrc/loop.c) is hdpg/config.py's HDPGConfig(): the C program
that learns with no Python starts from the same hyperparameters as `hdpg train`. The
function is read through ctypes from a built extension, which links every csrc/*.c."""
import ctypes

import pytest

from hdpg import _learn
from hdpg.config import HDPGConfig

I, D = ctypes.c_int, ctypes.c_double

LEARN_FIELDS = [  # hdpg_learn_config, in csrc/hdpg_learn.h's order
    ("n", I), ("m", I), ("D", I), ("K", I), ("T_max", I), ("precision", I),
    ("gamma", D), ("gae_lambda", D), ("critic_target", I), ("norm_adv", I),
    ("reward_scale", I), ("reward_clip", D), ("normalize_obs", I), ("epochs", I),
    ("minibatch_size", I), ("clip_eps", D), ("lr", D), ("lr_sigma_power", D),
    ("lr_anneal", I), ("optimizer", I), ("adam_beta1", D), ("adam_beta2", D),
    ("adam_eps", D), ("target_kl", D), ("sigma_mode", I), ("sigma_init", D),
    ("sigma_min", D), ("sigma_half_life", D), ("log_sigma_lr", D), ("critic_epochs", I),
    ("critic_shuffle", I), ("critic_beta", D), ("reencode", I), ("math", I)]
# How the update runs, not what it computes (no HDPGConfig field): the loop keeps
# the batch's encodings and uses the portable exp / log / pow (HDPG_MATH_PORTABLE).
HOW_FIELDS = {"reencode": 0, "math": 1}


class LearnConfig(ctypes.Structure):
    _fields_ = LEARN_FIELDS


class LoopConfig(ctypes.Structure):
    _fields_ = [("learn", LearnConfig), ("obs_clip", D), ("bandwidth", D),
                ("draw_projection", I), ("total_steps", D)]


# The C enums' 0 for each string field's default.
ZERO_NAMES = {"precision": "float32", "critic_target": "gae", "reward_scale": "none",
              "optimizer": "adam", "sigma_mode": "schedule"}


@pytest.fixture(scope="module")
def defaults():
    lib = ctypes.CDLL(_learn.__file__)
    lib.hdpg_loop_defaults.restype = LoopConfig
    lib.hdpg_loop_defaults.argtypes = [I, I, I]
    return lib.hdpg_loop_defaults(3, 1, 500)


def test_loop_defaults_are_hdpg_config_defaults(defaults):
    py = HDPGConfig()
    c = defaults.learn
    assert (c.n, c.m, c.D, c.K, c.T_max) == (3, 1, 500, 1, py.update_every)
    for name, want in HOW_FIELDS.items():
        assert getattr(c, name) == want, name
    for name, _ in LEARN_FIELDS[5:-len(HOW_FIELDS)]:
        want = getattr(py, name)
        if name in ZERO_NAMES:
            assert want == ZERO_NAMES[name] and getattr(c, name) == 0, name
        else:
            assert getattr(c, name) == want, name
    assert (defaults.obs_clip, defaults.bandwidth) == (py.obs_clip, py.bandwidth)
    assert py.projection == "gaussian" and defaults.draw_projection == 1
