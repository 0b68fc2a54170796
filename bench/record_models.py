"""Record, or compare against, the model.npz of short training runs.

A refactoring must not change what training computes. Before the change:

    python bench/record_models.py --out /tmp/before

after it (same machine, same build flags):

    python bench/record_models.py --out /tmp/after --compare /tmp/before

Each run is ``hdpg train`` (through the installed CLI) on Hopper-v4, which
terminates and truncates episodes, so every branch of the collectors runs: float32
and int16, one env and ``--num-envs 2``, the in-batch normaliser merge, and a run
resumed part-way. The comparison reads every array the two files have in common
and the metadata that is state (RNG, counters, σ), and prints one line per run;
it exits 1 when any run differs.
"""
import argparse
import json
import os
import subprocess
import sys

import numpy as np

COMMON = ["--env", "Hopper-v4", "--dim", "256", "--update-every", "2000", "--quiet",
          "--epochs", "3", "--critic-epochs", "3"]
RUNS = {
    "f32-1env": ["--steps", "6000"],
    "f32-2env": ["--steps", "6000", "--num-envs", "2"],
    "f32-normevery": ["--steps", "6000", "--obs-norm-every", "7"],
    "int16-1env": ["--steps", "6000", "--precision", "int16"],
    "int16-2env": ["--steps", "6000", "--precision", "int16", "--num-envs", "2"],
    "f32-learned-sigma": ["--steps", "6000", "--sigma-mode", "learned", "--target-kl", "0.02"],
    "f32-returnstd": ["--steps", "6000", "--reward-scale", "return_std", "--sigma-half-life",
                      "450000"],
    "int16-returnstd": ["--steps", "6000", "--precision", "int16", "--reward-scale",
                        "return_std"],
    "f32-hash": ["--steps", "6000", "--projection", "hash"],
    "int16-hash-2env": ["--steps", "6000", "--projection", "hash", "--precision", "int16",
                        "--num-envs", "2"],
    "f32-paper-mc": ["--steps", "6000", "--preset", "paper", "--critic-target", "mc"],
    "f32-eval": ["--steps", "6000", "--eval-every", "2000", "--eval-episodes", "2"],
    "f32-no-parallel": ["--steps", "6000", "--no-parallel-update", "--no-lr-anneal"],
}
# Runs trained in two parts: to 4000 steps, then resumed to 6000.
RESUMED = {
    "f32-resumed": [],
    "int16-resumed": ["--precision", "int16"],
}
STATE_META = ("num_timesteps", "num_updates", "episodes", "obs_count", "sigma", "rng_state",
              "adam_t", "adam_sigma_t")


def train(out, extra):
    cmd = ["hdpg", "train", *COMMON, "--out", out, *extra]
    done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                          cwd=os.path.dirname(out))
    if done.returncode:
        sys.exit(f"{' '.join(cmd)} failed:\n{done.stderr}")


def record(out):
    os.makedirs(out, exist_ok=False)
    for name, extra in RUNS.items():
        train(os.path.join(out, name), extra)
    for name, extra in RESUMED.items():
        run = os.path.join(out, name)
        train(run, ["--steps", "4000", *extra])
        train(run, ["--steps", "6000", "--resume", *extra])


def read(path):
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(arrays.pop("__meta__").tobytes().decode())
    return arrays, meta


def compare(out, ref):
    bad = 0
    for name in [*RUNS, *RESUMED]:
        a, ma = read(os.path.join(out, name, "model.npz"))
        b, mb = read(os.path.join(ref, name, "model.npz"))
        common = sorted(set(a) & set(b))
        diff = [k for k in common if a[k].dtype != b[k].dtype or not np.array_equal(a[k], b[k])]
        diff += [k for k in STATE_META if ma.get(k) != mb.get(k)]
        only = sorted(set(a) ^ set(b))
        status = "same" if not diff else "DIFFERS in " + ", ".join(diff)
        print(f"{name:18s} {status}  ({len(common)} arrays compared"
              + (f"; in one file only: {', '.join(only)}" if only else "") + ")")
        bad += bool(diff)
    return bad


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="new folder for the runs")
    p.add_argument("--compare", help="a folder recorded earlier")
    args = p.parse_args()
    out = os.path.abspath(args.out)
    record(out)
    if args.compare:
        sys.exit(1 if compare(out, os.path.abspath(args.compare)) else 0)
    print(f"recorded {len(RUNS) + len(RESUMED)} runs in {out}")


if __name__ == "__main__":
    main()
