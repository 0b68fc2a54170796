"""csrc/envs/pendulum.c is gymnasium's Pendulum-v1, step for step: the C env, fed
gymnasium's reset states through its state setter, gives the same states, rewards,
observations and truncations on random float32 actions (some beyond the torque
bound, to exercise the clip), within 1e-9."""
import ctypes
import os
import shutil
import subprocess

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

CSRC = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "csrc")
pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler")

TOL = 1e-9


class Pendulum(ctypes.Structure):
    _fields_ = [("th", ctypes.c_double), ("thdot", ctypes.c_double), ("steps", ctypes.c_int)]


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    so = tmp_path_factory.mktemp("pendulum") / "libpendulum.so"
    subprocess.run(["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-shared", "-fPIC",
                    os.path.join(CSRC, "envs", "pendulum.c"), os.path.join(CSRC, "pmath.c"),
                    "-o", str(so), "-lm"], check=True)
    lib = ctypes.CDLL(str(so))
    dp, ip = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)
    lib.hdpg_pendulum_set_state.argtypes = [ctypes.POINTER(Pendulum), dp, ctypes.c_double,
                                            ctypes.c_double]
    lib.hdpg_pendulum_reset.argtypes = lib.hdpg_pendulum_set_state.argtypes
    lib.hdpg_pendulum_step.argtypes = [ctypes.POINTER(Pendulum), dp, dp, ip, ip, ctypes.c_float]
    return lib


def test_matches_gymnasium_on_random_actions_and_resets(lib):
    env = gym.make("Pendulum-v1")
    rng = np.random.default_rng(0)
    c_env, obs_c = Pendulum(), (ctypes.c_double * 3)()
    reward, term, trunc = ctypes.c_double(), ctypes.c_int(), ctypes.c_int()
    worst, steps = 0.0, 0
    for episode in range(6):
        obs, _ = env.reset(seed=int(rng.integers(2 ** 31)))
        th, thdot = env.unwrapped.state
        assert lib.hdpg_pendulum_set_state(ctypes.byref(c_env), obs_c, th, thdot) == 0
        assert np.array_equal(np.array(obs_c[:]), obs.astype(np.float64))
        while True:
            action = rng.uniform(-3.0, 3.0, 1).astype(np.float32)
            obs, r, te, tr, _ = env.step(action)
            assert lib.hdpg_pendulum_step(ctypes.byref(c_env), obs_c, ctypes.byref(reward),
                                          ctypes.byref(term), ctypes.byref(trunc),
                                          float(action[0])) == 0
            steps += 1
            state = env.unwrapped.state
            errors = [abs(c_env.th - state[0]), abs(c_env.thdot - state[1]),
                      abs(reward.value - r), *np.abs(np.array(obs_c[:]) - obs)]
            worst = max(worst, *errors)
            assert max(errors) <= TOL, (episode, steps, errors)
            assert (bool(term.value), bool(trunc.value)) == (te, tr)
            if te or tr:
                break
    assert steps == 6 * 200
    print(f"worst |C - gymnasium| over {steps} steps: {worst:.3g}")


def test_reset_maps_uniforms_to_gymnasium_ranges(lib):
    c_env, obs = Pendulum(), (ctypes.c_double * 3)()
    assert lib.hdpg_pendulum_reset(ctypes.byref(c_env), obs, 0.0, 0.0) == 0
    assert (c_env.th, c_env.thdot, c_env.steps) == (-np.pi, -1.0, 0)
    assert lib.hdpg_pendulum_reset(ctypes.byref(c_env), obs, 0.75, 0.5) == 0
    assert (c_env.th, c_env.thdot) == (-np.pi + 2 * np.pi * 0.75, 0.0)
    assert obs[:] == [np.float32(np.cos(c_env.th)), np.float32(np.sin(c_env.th)), 0.0]
    assert lib.hdpg_pendulum_reset(ctypes.byref(c_env), obs, 1.0, 0.5) == 3  # HDPG_ERR_VALUE
