"""The C program that learns with no Python (csrc/envs/main_pendulum_learn.c, the
firmware loop of csrc/hdpg_loop.h on the C Pendulum): `make -s -C csrc pendulum-learn
SEED=S STEPS=N` prints one line per update and nothing else -- the env steps so far,
then the mean return of the last 20 finished episodes -- and a seed prints the same
lines on every run. The full 150k-step runs are a benchmark (README of the loop
branch's report), not a test."""
import os
import re
import shutil
import subprocess

import pytest

CSRC = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "csrc")
pytestmark = pytest.mark.skipif(
    shutil.which("make") is None or shutil.which("cc") is None,
    reason="needs make and a C compiler")

LINE = re.compile(r"^(\d+) (-?\d+\.\d{3}|nan)$")


@pytest.fixture(scope="module")
def learn(tmp_path_factory):
    build = tmp_path_factory.mktemp("pendulum-learn")

    def run(seed, steps):
        # -O1: the library builds in a few seconds; the run is milliseconds.
        r = subprocess.run(["make", "-s", "-C", CSRC, "pendulum-learn", f"SEED={seed}",
                            f"STEPS={steps}", f"BUILD={build}", "CFLAGS=-O1"],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stdout + r.stderr
        assert r.stderr == ""
        return r.stdout
    return run


def test_one_line_per_update_steps_then_mean(learn):
    out = learn(0, 2000)
    assert out.endswith("\n")
    lines = out.splitlines()
    assert len(lines) == 4
    parsed = [LINE.match(line) for line in lines]
    assert all(parsed), lines
    assert [int(p.group(1)) for p in parsed] == [500, 1000, 1500, 2000]
    means = [float(p.group(2)) for p in parsed]
    # Pendulum's returns over 200 steps lie in [-16.3 * 200, 0]; 2.5 episodes per batch.
    assert all(-3300.0 < m < 0.0 for m in means), means


def test_a_seed_prints_the_same_lines_every_run(learn):
    first = learn(1, 1500)
    assert learn(1, 1500) == first
    assert learn(2, 1500) != first


def test_a_shorter_run_is_a_prefix(learn):
    assert learn(0, 2000).startswith(learn(0, 1250))
