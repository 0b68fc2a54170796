"""Learning results: train HDPG on env x seeds and record the 100-episode mean return.

Writes OUT/curves.csv (one row per update per seed: env, seed, env_steps,
mean_return_100, sigma, wall_s) and OUT/summary.csv (one row per seed, and one
"mean" row: the 100-episode training mean at the end, at each --report step,
and the wall time), and prints the summary.

    nice python bench/learning.py --env HalfCheetah-v4 --dim 1000 --seeds 0 1 2 \\
        --steps 1000000 --out bench/results/hc-1m
    python bench/learning.py --env Walker2d-v4 --dim 1500 --seeds 0 --steps 300000 \\
        --set gae_lambda=1.0 --preset paper
"""
import argparse
import csv
import json
import os
import time

import numpy as np


def parse_set(items):
    """--set key=value pairs -> dict with values parsed as JSON where possible."""
    out = {}
    for item in items or []:
        k, _, v = item.partition("=")
        try:
            out[k] = json.loads(v)
        except ValueError:
            out[k] = v
    return out


def run(env_id, dim, seed, steps, preset, overrides, report, curve_writer):
    from hdpg import HDPG
    model = HDPG(env_id, dim=dim, seed=seed, preset=preset, **overrides)
    at = {}
    t0 = time.perf_counter()
    marks = sorted(report)

    def cb(m, s):
        wall = time.perf_counter() - t0
        curve_writer.writerow(dict(env=env_id, seed=seed, env_steps=m.num_timesteps,
                                   mean_return_100=round(s["mean_return_100"], 2),
                                   sigma=round(s["sigma"], 5), wall_s=round(wall, 2),
                                   explained_variance=round(s["explained_variance"], 4),
                                   approx_kl=round(s["approx_kl"], 5)))
        while marks and m.num_timesteps >= marks[0]:
            at[marks.pop(0)] = s["mean_return_100"]
        return True

    model.learn(steps, callback=cb)
    wall = time.perf_counter() - t0
    final = model.mean_return_100
    model.close()
    return final, at, wall


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--env", required=True)
    ap.add_argument("--dim", type=int, default=None)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--steps", type=int, default=1_000_000)
    ap.add_argument("--preset", default="default")
    ap.add_argument("--set", nargs="*", help="hyperparameter overrides key=value")
    ap.add_argument("--report", type=int, nargs="*", default=[300_000, 600_000],
                    help="also report the mean return at these steps")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", required=True, help="output folder")
    args = ap.parse_args()
    from hdpg import kernels
    kernels.set_num_threads(args.threads)
    overrides = parse_set(args.set)
    os.makedirs(args.out, exist_ok=True)
    report = [r for r in args.report if r < args.steps]
    curve_f = open(os.path.join(args.out, "curves.csv"), "w", newline="")
    cw = csv.DictWriter(curve_f, fieldnames=["env", "seed", "env_steps", "mean_return_100",
                                             "sigma", "wall_s", "explained_variance",
                                             "approx_kl"])
    cw.writeheader()
    rows = []
    for seed in args.seeds:
        final, at, wall = run(args.env, args.dim, seed, args.steps, args.preset, overrides,
                              report, cw)
        curve_f.flush()
        row = dict(env=args.env, dim=args.dim, seed=seed, steps=args.steps, preset=args.preset,
                   overrides=json.dumps(overrides, sort_keys=True),
                   final_mean_return_100=round(final, 1), wall_s=round(wall, 1))
        for r in report:
            row[f"at_{r}"] = round(at.get(r, float("nan")), 1)
        rows.append(row)
        print(json.dumps(row), flush=True)
    curve_f.close()
    keys = list(rows[0])
    mean = {k: "" for k in keys}
    mean.update(env=args.env, seed="mean", steps=args.steps, preset=args.preset,
                overrides=rows[0]["overrides"], dim=args.dim)
    for k in ["final_mean_return_100", "wall_s"] + [f"at_{r}" for r in report]:
        vals = [r[k] for r in rows]
        mean[k] = round(float(np.mean(vals)), 1)
    with open(os.path.join(args.out, "summary.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows + [mean])
    finals = [r["final_mean_return_100"] for r in rows]
    print(f"{args.env} D={args.dim} seeds {args.seeds} {args.steps} steps: 100-episode mean "
          f"{np.mean(finals):.1f} ± {np.std(finals):.1f} (per seed {finals})")


if __name__ == "__main__":
    main()
