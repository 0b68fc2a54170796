"""hdpg/env.py: envs made from an id and checked."""
import gymnasium as gym
import pytest

from hdpg import HDPG, kernels
from hdpg.errors import EnvError

kernels.set_num_threads(1)


# ------------------------------------------------------------- bad inputs
def test_bad_envs():
    with pytest.raises(EnvError, match="unknown env id"):
        HDPG("NoSuchEnv-v0")
    with pytest.raises(EnvError, match="Box"):
        HDPG("CartPole-v1")


def test_next_step_autoreset_without_shared_memory_is_refused():
    """gymnasium's AsyncVectorEnv workers keep a pending NEXT_STEP autoreset through a
    reset when they do not write into shared memory, so that env would reset twice."""
    env = gym.make_vec("Pendulum-v1", 2, vectorization_mode="async",
                       vector_kwargs=dict(shared_memory=False))
    with pytest.raises(EnvError, match="shared_memory=True or autoreset_mode SAME_STEP"):
        HDPG(env, dim=32)
    env.close()


def test_mujoco_warnings_leave_no_log_file(tmp_path, monkeypatch, capfd):
    """MuJoCo's deprecation note on HalfCheetah's model no longer lands on stderr and in
    a MUJOCO_LOG.TXT in the working folder (issue 12)."""
    monkeypatch.chdir(tmp_path)
    from hdpg.env import make_env
    env = make_env("HalfCheetah-v4")
    env.close()
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert "settotalmass" not in capfd.readouterr().err
