"""Learning results over seeds: train HDPG on an env x seeds, evaluate each final model
deterministically, and summarise the seeds as rliable recommends.

    nice python bench/learning.py --env Walker2d-v4 --dim 1500 --seeds 0 1 2 3 4 \\
        --steps 1000000 --out bench/results/w2d-5s
    python bench/learning.py --summarise bench/results/w2d-5s bench/results/hc-5s

Per seed (``OUT/seed-S/``, a run folder as ``hdpg train`` writes it: model.npz,
progress.csv, config.json, best_model.npz with --eval-every; and run.json,
written last): the final 100-episode training mean, the best 100-episode mean
during the run and the step where (over the rows with 100 episodes behind them,
when there are any), final / best (a run that peaked and collapsed shows < 1;
not defined when the best is <= 0), and a deterministic evaluation of the final
model: --eval-episodes episodes reset with seeds 100, 101, ... in the model's
precision, their mean, lengths and falls (episodes the env ended before its
time limit).

Per task, over the seeds, for the training means and for the evaluation means:
the interquartile mean, ``scipy.stats.trim_mean(x, 0.25)`` (int(0.25 n) seeds
trimmed from each end: 1 of 5, none of 2 or 3), with a 95% percentile bootstrap
interval (``scipy.stats.bootstrap``, 10000 resamples, a fixed generator); rliable's
stratified bootstrap resamples runs within each task, which for one task is the
bootstrap over its seeds. Also the worst seed, the lowest final/best and the
fall rate (falls / evaluation episodes over all seeds).

Writes OUT/bench.json (the settings; a rerun with others is refused),
OUT/seeds.csv (one row per seed), OUT/curves.csv (every seed's progress rows),
OUT/summary.json and OUT/summary.md (a README table row), and prints the
summary. A rerun of the same command skips the finished seeds (run.json) and
resumes an unfinished one from its checkpoint; --summarise OUT... recomputes the
summary from the seed folders without training.
"""
import argparse
import csv
import inspect
import io
import json
import math
import os
import sys
import time

import numpy as np

EVAL_SEED = 100           # the final evaluation's episode i is reset with seed 100 + i
CHECKPOINT_EVERY = 10     # updates between checkpoints (a killed seed resumes from one)
BOOTSTRAP = dict(method="percentile", confidence=0.95, n_resamples=10_000, random_state=0)
SEED_COLUMNS = ["env", "dim", "seed", "steps", "final_mean_100", "best_mean_100", "best_step",
                "final_over_best", "eval_mean", "eval_std", "eval_falls", "eval_episodes",
                "eval_mean_length", "best_periodic_eval", "best_periodic_eval_step", "wall_s"]
CURVE_COLUMNS = ["env", "seed", "env_steps", "wall_s", "episodes", "mean_return_100", "sigma",
                 "eval_return", "eval_std", "eval_falls", "eval_length"]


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


# ------------------------------------------------------------------ training
def run_seed(settings, seed, seed_dir, threads=1):
    """Train (or resume) one seed into ``seed_dir``, evaluate its final model and
    write run.json last. Runs in a worker process; returns run.json's contents."""
    from hdpg import HDPG, kernels
    from hdpg.callbacks import DEFAULT_EVAL_EPISODES, last_wall_s
    from hdpg.env import make_env
    from hdpg.evaluate import evaluate
    from hdpg.fileio import write_json
    from hdpg.runfolder import RunFolder
    kernels.set_num_threads(threads)
    run = RunFolder(seed_dir)
    if run.has_checkpoint():
        model = run.load()
    else:
        run.create(exist_ok=True)
        model = HDPG(settings["env"], dim=settings["dim"], seed=seed, preset=settings["preset"],
                     **settings["overrides"])
        run.write_config(model, settings["steps"], preset=settings["preset"],
                         command=settings["command"])
    try:
        run.train(model, settings["steps"], checkpoint_every=CHECKPOINT_EVERY,
                  eval_every=settings["eval_every"], eval_episodes=DEFAULT_EVAL_EPISODES)
    finally:
        model.close()
    env = make_env(model.env_id)
    try:
        res = evaluate(model.policy(model.config.precision), env, settings["eval_episodes"],
                       EVAL_SEED)
    finally:
        env.close()
    out = dict(env=model.env_id, dim=model.dim, seed=seed, steps=model.num_timesteps,
               precision=model.config.precision, wall_s=last_wall_s(run.progress_path),
               eval=res.to_dict())
    write_json(os.path.join(seed_dir, "run.json"), out)
    return out


def _run_seed_job(settings, seed, seed_dir, threads):
    # In a pool worker: a failure comes back as a value, so one seed does not stop the others.
    try:
        return seed, run_seed(settings, seed, seed_dir, threads), None
    except Exception as e:  # noqa: BLE001 - reported by the driver
        return seed, None, f"{type(e).__name__}: {e}"


def train_seeds(settings, seeds, out, jobs=2, threads=1, log=print):
    """Run the seeds without a run.json in ``out``, ``jobs`` at a time (processes;
    1: in this process). Returns {seed: error message} of the seeds that failed."""
    todo = [s for s in seeds if not os.path.isfile(os.path.join(out, f"seed-{s}", "run.json"))]
    if len(todo) < len(seeds):
        log(f"seeds {sorted(set(seeds) - set(todo))} are finished in {out}; kept")
    jobs_args = [(settings, s, os.path.join(out, f"seed-{s}"), threads) for s in todo]
    failed, t0 = {}, time.perf_counter()

    def done(seed, run, err):
        if err is not None:
            failed[seed] = err
            log(f"seed {seed} failed: {err}")
            return
        ev = run["eval"]
        log(f"seed {seed} done ({time.perf_counter() - t0:.0f} s): eval {ev['mean_return']:.1f} "
            f"over {ev['episodes']} episodes, {ev['falls']} fell")

    if jobs <= 1 or len(todo) <= 1:
        for a in jobs_args:
            done(*_run_seed_job(*a))
        return failed
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    # spawn, not fork: the driver has loaded the kernels (OpenMP) already.
    with ProcessPoolExecutor(max_workers=min(jobs, len(todo)),
                             mp_context=multiprocessing.get_context("spawn")) as pool:
        for f in as_completed([pool.submit(_run_seed_job, *a) for a in jobs_args]):
            done(*f.result())
    return failed


def check_out(out, settings):
    """Write OUT/bench.json, or check that the one there has the same settings."""
    from hdpg.fileio import write_json
    path = os.path.join(out, "bench.json")
    keys = [k for k in settings if k not in ("command", "report")]  # what the seeds depend on
    if os.path.isfile(path):
        with open(path) as f:
            old = json.load(f)
        diff = [k for k in keys if old.get(k) != settings[k]]
        if diff:
            raise SystemExit(f"{out} holds a run with other settings ("
                             + ", ".join(f"{k}: {old.get(k)!r} there, {settings[k]!r} here"
                                         for k in diff) + "); choose another --out")
        return
    os.makedirs(out, exist_ok=True)
    write_json(path, settings)


# --------------------------------------------------------------- statistics
def iqm_ci(values, confidence=BOOTSTRAP["confidence"], n_resamples=BOOTSTRAP["n_resamples"],
           random_state=BOOTSTRAP["random_state"]):
    """(IQM, low, high): ``scipy.stats.trim_mean(x, 0.25)`` and its percentile bootstrap
    interval over the values (NaN bounds for fewer than 2 values)."""
    from scipy import stats
    x = np.asarray(values, np.float64)
    iqm = float(stats.trim_mean(x, 0.25))
    if x.size < 2:
        return iqm, math.nan, math.nan
    # scipy >= 1.15 takes rng=, older releases random_state=
    params = inspect.signature(stats.bootstrap).parameters
    rng = ({"rng": np.random.default_rng(random_state)} if "rng" in params
           else {"random_state": random_state})
    res = stats.bootstrap((x,), lambda s, axis=-1: stats.trim_mean(s, 0.25, axis=axis),
                          n_resamples=n_resamples, confidence_level=confidence,
                          method="percentile", vectorized=True, **rng)
    return iqm, float(res.confidence_interval.low), float(res.confidence_interval.high)


def over_seeds(seeds, values):
    """IQM with its interval, mean, and the worst seed of one number per seed."""
    iqm, lo, hi = iqm_ci(values)
    worst = int(np.argmin(values))
    return dict(iqm=iqm, ci=[lo, hi], mean=float(np.mean(values)), min=float(values[worst]),
                min_seed=seeds[worst], per_seed=[float(v) for v in values])


def _num(v):
    return math.nan if v is None else float(v)


def seed_summary(rows, run, report=()):
    """One seeds.csv row from a seed's progress rows and its run.json."""
    curve = [r for r in rows if not math.isnan(_num(r.get("mean_return_100")))]
    full = [r for r in curve if (r.get("episodes") or 0) >= 100] or curve
    best = max(full, key=lambda r: r["mean_return_100"], default=None)
    final = _num(curve[-1]["mean_return_100"]) if curve else math.nan
    best_v = _num(best["mean_return_100"]) if best else math.nan
    evals = [r for r in rows if not math.isnan(_num(r.get("eval_return")))]
    best_eval = max(evals, key=lambda r: r["eval_return"], default=None)
    ev = run["eval"]
    out = dict(env=run["env"], dim=run["dim"], seed=run["seed"], steps=run["steps"],
               final_mean_100=final, best_mean_100=best_v,
               best_step=best["env_steps"] if best else None,
               final_over_best=final / best_v if best_v > 0 else math.nan,
               eval_mean=ev["mean_return"], eval_std=ev["std_return"], eval_falls=ev["falls"],
               eval_episodes=ev["episodes"], eval_mean_length=ev["mean_length"],
               best_periodic_eval=best_eval["eval_return"] if best_eval else None,
               best_periodic_eval_step=best_eval["env_steps"] if best_eval else None,
               wall_s=run["wall_s"])
    for step in report:
        at = next((r for r in curve if r["env_steps"] >= step), None)
        out[f"at_{step}"] = _num(at["mean_return_100"]) if at else math.nan
    return out


def task_summary(settings, seed_rows):
    """summary.json's contents from the settings and the seeds.csv rows."""
    seeds = [r["seed"] for r in seed_rows]
    n = len(seeds)
    ratio = [r["final_over_best"] for r in seed_rows]
    worst_ratio = min(range(n), key=lambda i: (math.isnan(ratio[i]), ratio[i]))
    falls = sum(r["eval_falls"] for r in seed_rows)
    episodes = sum(r["eval_episodes"] for r in seed_rows)
    return dict(
        env=settings["env"], dim=seed_rows[0]["dim"], steps=settings["steps"],
        preset=settings["preset"], overrides=settings["overrides"], seeds=seeds, n_seeds=n,
        iqm_trimmed_per_side=int(0.25 * n),
        bootstrap=dict(BOOTSTRAP, resampled="seeds (rliable's stratified bootstrap for one "
                                            "task)"),
        train=over_seeds(seeds, [r["final_mean_100"] for r in seed_rows]),
        best_train=over_seeds(seeds, [r["best_mean_100"] for r in seed_rows]),
        final_over_best=dict(min=ratio[worst_ratio], min_seed=seeds[worst_ratio],
                             per_seed=ratio),
        eval=dict(over_seeds(seeds, [r["eval_mean"] for r in seed_rows]),
                  episodes_per_seed=settings["eval_episodes"],
                  reset_seeds=f"{EVAL_SEED}..{EVAL_SEED + settings['eval_episodes'] - 1}"),
        falls=falls, eval_episodes=episodes, fall_rate=falls / episodes if episodes else math.nan)


# ------------------------------------------------------------------ outputs
MD_HEADER = ("| env | seeds × steps | training mean: IQM [95% CI] | worst seed | final / best "
             "(worst) | deterministic eval: IQM [95% CI] | worst seed | falls |\n"
             "|---|---|---|---|---|---|---|---|")


def _steps_text(steps):
    return f"{steps // 1_000_000}M" if steps % 1_000_000 == 0 else (
        f"{steps // 1000}k" if steps % 1000 == 0 else str(steps))


def _r(x):
    """A return for the table: whole numbers from 100 up, one decimal below."""
    return f"{x:.0f}" if abs(x) >= 100 else f"{x:.1f}"


def markdown_row(s):
    """summary.md's table row for one task."""
    def ci(d):
        return f"**{_r(d['iqm'])}** [{_r(d['ci'][0])}, {_r(d['ci'][1])}]"
    fob = s["final_over_best"]
    return (f"| {s['env']}, D = {s['dim']} | {s['n_seeds']} × {_steps_text(s['steps'])} | "
            f"{ci(s['train'])} | {_r(s['train']['min'])} (s{s['train']['min_seed']}) | "
            f"{fob['min']:.2f} (s{fob['min_seed']}) | {ci(s['eval'])} | "
            f"{_r(s['eval']['min'])} (s{s['eval']['min_seed']}) | "
            f"{s['falls']}/{s['eval_episodes']} ({100 * s['fall_rate']:.0f}%) |")


def notes(s):
    """What the numbers are, for under the table."""
    b = s["bootstrap"]
    return (f"IQM = scipy.stats.trim_mean(x, 0.25) over {s['n_seeds']} seeds: "
            f"int(0.25 × {s['n_seeds']}) = {s['iqm_trimmed_per_side']} trimmed from each end; "
            f"{100 * b['confidence']:.0f}% {b['method']} bootstrap over seeds "
            f"({b['n_resamples']} resamples, random_state {b['random_state']}). Training mean: "
            f"the last 100 episodes at {s['steps']} steps; final / best: against the best "
            f"100-episode mean of the run. Eval: {s['eval']['episodes_per_seed']} deterministic "
            f"episodes of each final model, reset with seeds {s['eval']['reset_seeds']}; falls: "
            f"episodes the env ended before its time limit.")


def _csv_text(columns, rows):
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({k: ("" if v is None else f"{v:.6g}" if isinstance(v, float) else v)
                    for k, v in row.items()})
    return buf.getvalue()


def _json_safe(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_safe(x) for x in v]
    return v


def summarise(out, report=()):
    """Recompute and write OUT's summary files from its seed folders; returns
    (summary, seed rows)."""
    from hdpg.callbacks import read_progress
    from hdpg.fileio import write_json, write_text
    with open(os.path.join(out, "bench.json")) as f:
        settings = json.load(f)
    report = report or settings.get("report", ())
    seed_rows, curves = [], []
    dirs = sorted((d for d in os.listdir(out) if d.startswith("seed-")),
                  key=lambda d: int(d.split("-", 1)[1]))
    for d in dirs:
        path = os.path.join(out, d)
        if not os.path.isfile(os.path.join(path, "run.json")):
            continue  # unfinished
        with open(os.path.join(path, "run.json")) as f:
            run = json.load(f)
        rows = read_progress(os.path.join(path, "progress.csv"))
        seed_rows.append(seed_summary(rows, run, report))
        curves += [dict(r, env=run["env"], seed=run["seed"]) for r in rows]
    if not seed_rows:
        raise SystemExit(f"{out}: no finished seed (seed-S/run.json) to summarise")
    summary = task_summary(settings, seed_rows)
    columns = SEED_COLUMNS + [k for k in seed_rows[0] if k.startswith("at_")]
    write_text(os.path.join(out, "seeds.csv"), _csv_text(columns, seed_rows))
    write_text(os.path.join(out, "curves.csv"), _csv_text(CURVE_COLUMNS, curves))
    write_json(os.path.join(out, "summary.json"), _json_safe(summary))
    write_text(os.path.join(out, "summary.md"),
               f"{MD_HEADER}\n{markdown_row(summary)}\n\n{notes(summary)}\n")
    return summary, seed_rows


def print_summary(results, file=None):
    """The table of every task, its notes and one line per seed."""
    file = file or sys.stdout
    print(MD_HEADER, file=file)
    for summary, _ in results:
        print(markdown_row(summary), file=file)
    for summary, seed_rows in results:
        print(f"\n{notes(summary)}\n\n{summary['env']}, per seed:", file=file)
        for r in seed_rows:
            best_step = "-" if r["best_step"] is None else r["best_step"]
            print(f"  seed {r['seed']}: final {r['final_mean_100']:.1f}, best "
                  f"{r['best_mean_100']:.1f} at {best_step} (final/best "
                  f"{r['final_over_best']:.2f}); eval {r['eval_mean']:.1f} ± {r['eval_std']:.1f}, "
                  f"{r['eval_falls']}/{r['eval_episodes']} fell, mean length "
                  f"{r['eval_mean_length']:.0f}; training {r['wall_s']:.1f} s", file=file)


# --------------------------------------------------------------------- main
def parse_args(argv=None):
    from hdpg.callbacks import DEFAULT_EVAL_EVERY
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--env", help="gymnasium env id (required unless --summarise)")
    ap.add_argument("--dim", type=int, default=None)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--steps", type=int, default=1_000_000)
    ap.add_argument("--preset", default="default")
    ap.add_argument("--set", nargs="*", help="hyperparameter overrides key=value")
    ap.add_argument("--report", type=int, nargs="*", default=[],
                    help="also give each seed's 100-episode mean at these steps (at_STEP)")
    ap.add_argument("--jobs", type=int, default=2, help="seeds trained at once, as processes")
    ap.add_argument("--eval-episodes", type=int, default=10,
                    help="deterministic episodes of each final model (seeds 100, 101, ...)")
    ap.add_argument("--eval-every", type=int, default=DEFAULT_EVAL_EVERY,
                    help="periodic evaluation during training, as hdpg train's (0: none)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", help="output folder")
    ap.add_argument("--summarise", nargs="+", metavar="OUT",
                    help="recompute the summary of these output folders; no training")
    args = ap.parse_args(argv)
    if not args.summarise and not (args.env and args.out):
        ap.error("--env and --out are required (unless --summarise)")
    if args.eval_episodes < 1 or args.jobs < 1 or args.eval_every < 0:
        ap.error("--eval-episodes and --jobs must be >= 1, --eval-every >= 0")
    return args


def main(argv=None):
    args = parse_args(argv)
    if args.summarise:
        print_summary([summarise(out, args.report) for out in args.summarise])
        return 0
    settings = dict(env=args.env, dim=args.dim, steps=args.steps, preset=args.preset,
                    overrides=parse_set(args.set), eval_episodes=args.eval_episodes,
                    eval_every=args.eval_every, report=sorted(args.report),
                    command=[sys.argv[0]] + list(sys.argv[1:] if argv is None else argv))
    check_out(args.out, settings)
    failed = train_seeds(settings, args.seeds, args.out, args.jobs, args.threads)
    print_summary([summarise(args.out)])
    if failed:
        print(f"failed seeds: {sorted(failed)} (rerun the command to retry them)",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
