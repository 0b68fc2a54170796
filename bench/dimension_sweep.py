"""Reward and runtime of HDPG against the hypervector dimension D (the paper's Figure 6).

Trains HDPG on one env (HalfCheetah-v4 by default) for D in --dims and every
seed, at a fixed step budget, with the sweep runner (``hdpg.sweep``: one folder
per trial under --work, resumable, a local process pool or Ray), then writes to
--out:

- ``dimension.csv``: one row per D: mean and std over seeds of the final
  100-episode mean, the wall time, steps/s, and the actor and critic update
  times per 3000-sample batch (medians over each run);
- ``dimension.md``: the same as a Markdown table, with the command;
- ``dimension.png``: reward and runtime bars against D (needs matplotlib).

The paper measures at 5000 episodes; HalfCheetah's episodes are all 1000 steps
long, so --steps 100000 is 100 episodes (a much smaller budget than the paper's).

    nice -n 5 python bench/dimension_sweep.py --steps 100000 --seeds 0 --out bench/results/dimension
    python bench/dimension_sweep.py --seeds 0 1 2 --workers 2 --out bench/results/dimension-3seeds
    python bench/dimension_sweep.py --backend ray --address auto --seeds 0 1 2 3 4 --out ...
"""
import argparse
import csv
import json
import math
import os
import statistics
import sys

HERE = os.path.dirname(os.path.abspath(__file__))

from hdpg.sweep import MissingExtra, SweepError, expand_grid, run_sweep  # noqa: E402

DIMS = [250, 500, 1000, 2000, 4000]
COLUMNS = ["dim", "seeds", "steps", "mean_return_100", "std_return_100", "wall_s",
           "steps_per_s", "actor_ms_per_batch", "critic_ms_per_batch"]


def _mean_std(xs):
    xs = [x for x in xs if x is not None and not math.isnan(x)]
    if not xs:
        return float("nan"), float("nan")
    return statistics.fmean(xs), (statistics.stdev(xs) if len(xs) > 1 else 0.0)


def table(rows, dims, steps):
    out = []
    for d in dims:
        rs = [r for r in rows if int(r["dim"]) == d]
        if not rs:
            continue
        m, s = _mean_std([float(r["final_mean_return_100"]) for r in rs])
        out.append(dict(dim=d, seeds=len(rs), steps=steps, mean_return_100=m, std_return_100=s,
                        wall_s=_mean_std([float(r["wall_s"]) for r in rs])[0],
                        steps_per_s=_mean_std([float(r["steps_per_s"]) for r in rs])[0],
                        actor_ms_per_batch=1e3 * _mean_std(
                            [float(r["actor_s_per_batch"]) for r in rs])[0],
                        critic_ms_per_batch=1e3 * _mean_std(
                            [float(r["critic_s_per_batch"]) for r in rs])[0]))
    return out


def markdown(tab, env, seeds, cmd):
    lines = [f"{env}, seeds {', '.join(map(str, seeds))}. Command: `{cmd}`.", "",
             "| D | seeds | steps | 100-episode mean (± std over seeds) | wall s | steps/s | "
             "actor ms/batch | critic ms/batch |", "|---|---|---|---|---|---|---|---|"]
    for t in tab:
        lines.append(f"| {t['dim']} | {t['seeds']} | {t['steps']} | {t['mean_return_100']:.1f}"
                     f" ± {t['std_return_100']:.1f} | {t['wall_s']:.0f} | {t['steps_per_s']:.0f}"
                     f" | {t['actor_ms_per_batch']:.1f} | {t['critic_ms_per_batch']:.1f} |")
    return "\n".join(lines) + "\n"


def plot(tab, env, steps, path):
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print('note: dimension.png not written (matplotlib missing: pip install "hdpg[plot]")',
              file=sys.stderr)
        return
    labels = [str(t["dim"]) for t in tab]
    fig, ax = plt.subplots(figsize=(6, 3.8))
    x = range(len(tab))
    ax.bar([i - 0.2 for i in x], [t["mean_return_100"] for t in tab], 0.4,
           yerr=[t["std_return_100"] for t in tab], color="C0", label="reward")
    ax.set_ylabel("mean return (last 100 episodes)")
    ax.set_xticks(list(x))
    ax.set_xticklabels(labels)
    ax.set_xlabel("dimension D")
    ax2 = ax.twinx()
    ax2.bar([i + 0.2 for i in x], [t["wall_s"] for t in tab], 0.4, color="C1", label="runtime")
    ax2.set_ylabel("runtime (s)")
    ax.set_title(f"{env}, {steps} steps")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--env", default="HalfCheetah-v4")
    ap.add_argument("--dims", type=int, nargs="+", default=DIMS)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--workers", type=int, default=1,
                    help="trials at once (local pool) or CPUs of a local Ray instance")
    ap.add_argument("--backend", choices=["local", "ray"], default="local")
    ap.add_argument("--address", default=None, help="Ray cluster to join (--backend ray)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--work", default=None, help="trial folders [default: OUT/trials]")
    args = ap.parse_args(argv)
    if min(args.dims) <= 0 or args.steps <= 0:
        ap.error("--dims and --steps must be positive")
    work = args.work or os.path.join(args.out, "trials")
    os.makedirs(args.out, exist_ok=True)
    cmd = "python bench/dimension_sweep.py " + " ".join(sys.argv[1:] if argv is None else argv)
    try:
        trials = expand_grid([args.env], args.seeds, dims=args.dims)
        rows = run_sweep(trials, work, args.steps, backend=args.backend, workers=args.workers,
                         address=args.address, threads=args.threads)
    except (MissingExtra, SweepError) as e:
        print(f"dimension_sweep: {e}", file=sys.stderr)
        return 1
    tab = table(rows, args.dims, args.steps)
    with open(os.path.join(args.out, "dimension.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        for t in tab:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in t.items()})
    md = markdown(tab, args.env, args.seeds, cmd)
    with open(os.path.join(args.out, "dimension.md"), "w") as f:
        f.write(md)
    plot(tab, args.env, args.steps, os.path.join(args.out, "dimension.png"))
    with open(os.path.join(args.out, "trials.json"), "w") as f:
        json.dump(rows, f, indent=1)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
