"""Several runs (seeds) of a task in one table: the statistics over seeds that
``hdpg report`` prints and ``bench/learning.py`` writes.

    from hdpg.report import load_run, group_runs, report
    runs = [load_run(p) for p in ("runs/w2d-s0", "runs/w2d-s1", "runs/w2d-s2")]
    text, tasks = report(runs)     # the markdown table and its notes; one summary per task

Per run (a run folder as ``hdpg train --out`` writes it): the final 100-episode
training mean, the best 100-episode mean during the run and the step where (over
the rows with 100 episodes behind them, when there are any), final / best (a run
that peaked and collapsed shows < 1; not defined when the best is <= 0), and a
deterministic evaluation of the final model: its mean return, lengths and falls
(episodes the env ended before its time limit). The evaluation is the run's
run.json when it has one (``bench/learning.py``'s: 10 episodes reset with seeds
100..109, in the model's precision), else :func:`evaluate_run` plays the final
model.npz the same way (episodes and first reset seed as given).

Per task (the runs of one env id and D), over the seeds, for the training means
and for the evaluation means: the interquartile mean, ``scipy.stats.trim_mean(x,
0.25)`` (int(0.25 n) seeds trimmed from each end: 1 of 5, none of 2 or 3), with a
95% percentile bootstrap interval (``scipy.stats.bootstrap``, 10000 resamples, a
fixed generator); rliable's stratified bootstrap resamples runs within each task,
which for one task is the bootstrap over its seeds. Also the worst seed, the
lowest final/best and the fall rate (falls / evaluation episodes over all seeds).
"""
import inspect
import json
import math
import os
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from .runformat import CONFIG, MODEL, PROGRESS, last_wall_s, read_progress

__all__ = ["BOOTSTRAP", "EVAL_SEED", "EVAL_EPISODES", "MD_HEADER", "RUN_EVAL_KEYS",
           "ReportError", "Run",
           "iqm_ci", "over_seeds", "seed_summary", "task_summary", "markdown_row", "notes",
           "seed_line", "format_table", "json_safe", "load_run", "evaluate_run", "group_runs",
           "summarise_runs", "report", "write_figure"]

EVAL_SEED = 100           # the final evaluation's episode i is reset with seed 100 + i
EVAL_EPISODES = 10        # and bench/learning.py plays 10 of them
BOOTSTRAP = dict(method="percentile", confidence=0.95, n_resamples=10_000, random_state=0)


# what a run.json's final evaluation holds (EvalResult.to_dict())
RUN_EVAL_KEYS = ("episodes", "mean_return", "std_return", "falls", "mean_length")


class ReportError(ValueError):
    """A folder that cannot be reported on (not a run, no progress.csv, ...)."""


# --------------------------------------------------------------- statistics
def iqm(values: Any) -> float:
    """The interquartile mean: ``scipy.stats.trim_mean(x, 0.25)`` (NaN for no values)."""
    from scipy import stats
    x = np.asarray(values, np.float64)
    return float(stats.trim_mean(x, 0.25)) if x.size else math.nan


def iqm_ci(values: Any, confidence: Any = BOOTSTRAP["confidence"],
           n_resamples: Any = BOOTSTRAP["n_resamples"],
           random_state: Any = BOOTSTRAP["random_state"]) -> Tuple[float, float, float]:
    """(IQM, low, high): ``scipy.stats.trim_mean(x, 0.25)`` and its percentile bootstrap
    interval over the values (NaN bounds for fewer than 2 values)."""
    from scipy import stats
    x = np.asarray(values, np.float64)
    mid = iqm(x)
    if x.size < 2:
        return mid, math.nan, math.nan
    # scipy >= 1.15 takes rng=, older releases random_state=
    params = inspect.signature(stats.bootstrap).parameters
    rng = ({"rng": np.random.default_rng(random_state)} if "rng" in params
           else {"random_state": random_state})
    res = stats.bootstrap((x,), lambda s, axis=-1: stats.trim_mean(s, 0.25, axis=axis),
                          n_resamples=n_resamples, confidence_level=confidence,
                          method="percentile", vectorized=True, **rng)
    return mid, float(res.confidence_interval.low), float(res.confidence_interval.high)


def over_seeds(seeds: Sequence[int], values: Any) -> Dict[str, Any]:
    """IQM with its interval, mean, and the worst seed of one number per seed."""
    iqm, lo, hi = iqm_ci(values)
    worst = int(np.argmin(values))
    return dict(iqm=iqm, ci=[lo, hi], mean=float(np.mean(values)), min=float(values[worst]),
                min_seed=seeds[worst], per_seed=[float(v) for v in values])


def _num(v):
    return math.nan if v is None else float(v)


def seed_summary(rows, run, report=()):
    """One seed's row (bench/learning.py's seeds.csv) from its progress rows and its
    run.json contents (env, dim, seed, steps, wall_s, eval: an EvalResult.to_dict())."""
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


def _reset_seeds(seed, episodes):
    return f"{seed}..{seed + episodes - 1}"


def task_summary(settings, seed_rows):
    """One task's summary (bench/learning.py's summary.json) from its settings and its
    seeds' rows (:func:`seed_summary`).

    ``settings``: env, steps (an int, or [fewest, most] when the runs differ), and
    optionally preset and overrides (copied), eval_episodes (per seed; default 10)
    and eval_seed (the first reset seed; default 100); or ``eval_protocols``, a list
    of {episodes, seed, seeds} when the runs were evaluated in different ways."""
    seeds = [r["seed"] for r in seed_rows]
    n = len(seeds)
    ratio = [r["final_over_best"] for r in seed_rows]
    worst_ratio = min(range(n), key=lambda i: (math.isnan(ratio[i]), ratio[i]))
    falls = sum(r["eval_falls"] for r in seed_rows)
    episodes = sum(r["eval_episodes"] for r in seed_rows)
    if "eval_protocols" in settings:
        protocol = dict(protocols=[dict(p, reset_seeds=_reset_seeds(p["seed"], p["episodes"]))
                                   for p in settings["eval_protocols"]])
    else:
        per_seed = settings.get("eval_episodes", EVAL_EPISODES)
        protocol = dict(episodes_per_seed=per_seed,
                        reset_seeds=_reset_seeds(settings.get("eval_seed", EVAL_SEED),
                                                 per_seed))
    return dict(
        env=settings["env"], dim=seed_rows[0]["dim"], steps=settings["steps"],
        **{k: settings[k] for k in ("preset", "overrides") if k in settings},
        seeds=seeds, n_seeds=n,
        iqm_trimmed_per_side=int(0.25 * n),
        bootstrap=dict(BOOTSTRAP, resampled="seeds (rliable's stratified bootstrap for one "
                                            "task)"),
        train=over_seeds(seeds, [r["final_mean_100"] for r in seed_rows]),
        best_train=over_seeds(seeds, [r["best_mean_100"] for r in seed_rows]),
        final_over_best=dict(min=ratio[worst_ratio], min_seed=seeds[worst_ratio],
                             per_seed=ratio),
        eval=dict(over_seeds(seeds, [r["eval_mean"] for r in seed_rows]), **protocol),
        falls=falls, eval_episodes=episodes, fall_rate=falls / episodes if episodes else math.nan)


# ------------------------------------------------------------------ outputs
MD_HEADER = ("| env | seeds × steps | training mean: IQM [95% CI] | worst seed | final / best "
             "(worst) | deterministic eval: IQM [95% CI] | worst seed | falls |\n"
             "|---|---|---|---|---|---|---|---|")


def _steps_text(steps):
    if isinstance(steps, (list, tuple)):  # runs of different lengths: [fewest, most]
        return "–".join(_steps_text(s) for s in steps)
    return f"{steps // 1_000_000}M" if steps % 1_000_000 == 0 else (
        f"{steps // 1000}k" if steps % 1000 == 0 else str(steps))


def _r(x):
    """A return for the table: whole numbers from 100 up, one decimal below."""
    return f"{x:.0f}" if abs(x) >= 100 else f"{x:.1f}"


def _ratio(x):
    """final / best for the table: n/a where it is undefined (a best that is not
    positive: a ratio of negative returns says nothing; see :func:`notes`)."""
    return "n/a" if math.isnan(x) else f"{x:.2f}"


def markdown_row(s):
    """The table row for one task."""
    def ci(d):
        if math.isnan(d["ci"][0]):  # one seed: no interval (see notes)
            return f"**{_r(d['iqm'])}** (one seed)"
        return f"**{_r(d['iqm'])}** [{_r(d['ci'][0])}, {_r(d['ci'][1])}]"
    fob = s["final_over_best"]
    worst = "n/a" if math.isnan(fob["min"]) else f"{fob['min']:.2f} (s{fob['min_seed']})"
    return (f"| {s['env']}, D = {s['dim']} | {s['n_seeds']} × {_steps_text(s['steps'])} | "
            f"{ci(s['train'])} | {_r(s['train']['min'])} (s{s['train']['min_seed']}) | "
            f"{worst} | {ci(s['eval'])} | "
            f"{_r(s['eval']['min'])} (s{s['eval']['min_seed']}) | "
            f"{s['falls']}/{s['eval_episodes']} ({100 * s['fall_rate']:.0f}%) |")


def _eval_text(ev):
    if "protocols" not in ev:
        return (f"{ev['episodes_per_seed']} deterministic episodes of each final model, reset "
                f"with seeds {ev['reset_seeds']}")
    return "deterministic episodes of each final model: " + "; ".join(
        f"{p['episodes']} reset with seeds {p['reset_seeds']} "
        f"({', '.join(f's{s}' for s in p['seeds'])})" for p in ev["protocols"])


def notes(s):
    """What the numbers are, for under the table."""
    b = s["bootstrap"]
    steps = s["steps"]
    steps = steps if not isinstance(steps, (list, tuple)) else f"{steps[0]} to {steps[1]}"
    return (f"IQM = scipy.stats.trim_mean(x, 0.25) over {s['n_seeds']} seeds: "
            f"int(0.25 × {s['n_seeds']}) = {s['iqm_trimmed_per_side']} trimmed from each end; "
            f"{100 * b['confidence']:.0f}% {b['method']} bootstrap over seeds "
            f"({b['n_resamples']} resamples, random_state {b['random_state']})"
            + ("; one seed has no interval: a bootstrap over seeds needs two or more"
               if s["n_seeds"] < 2 else "")
            + f". Training mean: "
            f"the last 100 episodes at {steps} steps; final / best: against the best "
            f"100-episode mean of the run (n/a where that best is not positive: a ratio of "
            f"negative returns says nothing). Eval: {_eval_text(s['eval'])}; falls: "
            f"episodes the env ended before its time limit.")


def seed_line(r):
    """One seed's line of the printed summary."""
    best_step = "-" if r["best_step"] is None else r["best_step"]
    return (f"  seed {r['seed']}: final {r['final_mean_100']:.1f}, best "
            f"{r['best_mean_100']:.1f} at {best_step} (final/best "
            f"{_ratio(r['final_over_best'])}); eval {r['eval_mean']:.1f} ± {r['eval_std']:.1f}, "
            f"{r['eval_falls']}/{r['eval_episodes']} fell, mean length "
            f"{r['eval_mean_length']:.0f}; training {r['wall_s']:.1f} s")


def format_table(results: Sequence[Tuple[Dict[str, Any], List[Dict[str, Any]]]],
                 extra: Optional[Callable[[Dict[str, Any]], List[str]]] = None) -> str:
    """The table of every task, then per task its notes and one line per seed.
    ``results``: (summary, seed rows) pairs; ``extra(summary)``: more lines of notes
    for a task (a list of strings), printed after its notes."""
    lines = [MD_HEADER] + [markdown_row(s) for s, _ in results]
    for summary, seed_rows in results:
        lines += ["", notes(summary)]
        lines += list(extra(summary) if extra else ())
        lines += ["", f"{summary['env']}, per seed:"] + [seed_line(r) for r in seed_rows]
    return "\n".join(lines) + "\n"


def json_safe(v):
    """``v`` with every non-finite float replaced by None (for strict JSON)."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_safe(x) for x in v]
    return v


# --------------------------------------------------------------- run folders
class Run:
    """One run folder read for a report: ``path``, ``config`` (config.json), ``rows``
    (progress.csv, :func:`hdpg.runformat.read_progress`), ``run`` (run.json's
    contents, or None: not evaluated yet)."""

    def __init__(self, path, config, rows, run=None):
        self.path, self.config, self.rows, self.run = path, config, rows, run

    @property
    def env(self):
        return self.config["env"]

    @property
    def dim(self):
        return self.config["dim"]

    @property
    def seed(self):
        return self.config["seed"]

    def __repr__(self):
        return f"Run({self.path!r})"


def _read_json(path, what):
    try:
        with open(path) as f:
            out = json.load(f)
    except (OSError, ValueError) as e:
        raise ReportError(f"{path}: cannot read the {what} ({e})") from None
    if not isinstance(out, dict):
        raise ReportError(f"{path}: not a {what} (a JSON object)")
    return out


def load_run(path: str) -> "Run":
    """A :class:`Run` from a run folder; ReportError (one line) when ``path`` is not
    one: not a folder, no progress.csv or config.json, rows without a training mean."""
    path = os.fspath(path)
    if not os.path.isdir(path):
        what = "not a folder" if os.path.exists(path) else "no such folder"
        raise ReportError(f"{path}: {what} (pass run folders, as hdpg train --out writes "
                          f"them)")
    progress = os.path.join(path, PROGRESS)
    if not os.path.isfile(progress):
        raise ReportError(f"{path}: no {PROGRESS}; not a run folder (hdpg train --out "
                          f"writes model.npz, progress.csv, config.json)")
    config_path = os.path.join(path, CONFIG)
    if not os.path.isfile(config_path):
        raise ReportError(f"{path}: no {CONFIG}; not a run folder (hdpg train --out "
                          f"writes one)")
    config = _read_json(config_path, "run's config.json")
    missing = [k for k in ("env", "dim", "seed") if config.get(k) is None]
    if missing:
        raise ReportError(f"{config_path}: no {', '.join(missing)}")
    try:
        rows = read_progress(progress)
    except (OSError, ValueError, KeyError) as e:
        raise ReportError(f"{progress}: cannot read it ({type(e).__name__}: {e})") from None
    missing = [c for c in ("env_steps", "mean_return_100") if rows and c not in rows[0]]
    if missing:
        raise ReportError(f"{progress}: no {', '.join(missing)} column; not hdpg's progress.csv")
    rows = [r for r in rows if r.get("env_steps") is not None]
    if not any(r.get("mean_return_100") is not None for r in rows):
        raise ReportError(f"{progress}: no update with a training mean yet")
    run_json = os.path.join(path, "run.json")
    run = _read_json(run_json, "run.json") if os.path.isfile(run_json) else None
    if run is not None:
        ev = run.get("eval")
        missing = [k for k in ("steps", "wall_s") if k not in run] + (
            [f"eval.{k}" for k in RUN_EVAL_KEYS if k not in ev] if isinstance(ev, dict)
            else ["eval"])
        if missing:
            raise ReportError(f"{run_json}: no {', '.join(missing)} (bench/learning.py's "
                              f"run.json holds the final evaluation)")
    if run is None and not os.path.isfile(os.path.join(path, MODEL)):
        raise ReportError(f"{path}: no {MODEL} to evaluate (and no run.json)")
    return Run(path, config, rows, run)


def evaluate_run(run: "Run", episodes: int = EVAL_EPISODES,
                 seed: int = EVAL_SEED) -> Dict[str, Any]:
    """run.json's contents for a run without one: its final model.npz played for
    ``episodes`` deterministic episodes, reset with ``seed + i``, in the model's own
    precision, on its env (id and keyword arguments as saved). Writes nothing.
    ReportError for a model or env that cannot be used."""
    from .agent import HDPG
    from .env import make_env
    from .errors import EnvError, ModelFormatError, ObservationError
    from .evaluate import evaluate
    path = os.path.join(run.path, MODEL)
    try:
        model = HDPG.load(path)
    except (OSError, ModelFormatError) as e:
        raise ReportError(f"{path}: {e}") from None
    try:
        env = make_env(model.env_id, env_kwargs=model.env_kwargs)
    except Exception as e:  # noqa: BLE001 - an unknown id or an env that fails to build
        raise ReportError(f"{path}: cannot make its env {model.env_id!r}: "
                          f"{type(e).__name__}: {e}") from None
    try:
        model.set_env(env)
        res = evaluate(model.policy(model.config.precision), env, episodes, seed)
    except (EnvError, ObservationError) as e:
        raise ReportError(f"{path}: {e}") from None
    finally:
        env.close()
    return dict(env=model.env_id, dim=model.dim, seed=model.seed, steps=model.num_timesteps,
                precision=model.config.precision,
                wall_s=last_wall_s(os.path.join(run.path, PROGRESS)), eval=res.to_dict())


def group_runs(runs: Sequence["Run"]) -> Dict[Tuple[str, int], List["Run"]]:
    """{(env, dim): [runs]}, in the order first met; the runs of a task by seed."""
    groups: Dict[Tuple[str, int], List[Run]] = {}
    for r in runs:
        groups.setdefault((r.env, r.dim), []).append(r)
    return {k: sorted(v, key=lambda r: r.seed) for k, v in groups.items()}


def _differences(group):
    """Notes on what differs between the runs of one task (other than the seed)."""
    out = []
    seeds = [r.seed for r in group]
    twice = sorted({s for s in seeds if seeds.count(s) > 1})
    if twice:
        out.append(f"note: seed {', '.join(map(str, twice))} appears more than once")
    for key in ("hyperparameters", "env_kwargs", "preset"):
        values = [json.dumps(r.config.get(key), sort_keys=True) for r in group]
        if len(set(values)) > 1:
            if key == "hyperparameters":
                hp = [r.config.get(key) or {} for r in group]
                names = sorted({k for h in hp for k in h
                                if len({json.dumps(x.get(k)) for x in hp}) > 1})
                out.append("note: the runs differ in hyperparameters: " + ", ".join(names))
            else:
                out.append(f"note: the runs differ in {key}")
    return out


def summarise_runs(runs, evaluated):
    """[(summary, seed rows, notes)] per task; ``evaluated``: run.json contents per run
    (the runs' own or :func:`evaluate_run`'s), in the order of ``runs``."""
    by_path = {id(r): e for r, e in zip(runs, evaluated)}
    out = []
    for (env, dim), group in group_runs(runs).items():
        seed_rows = []
        for r in group:
            ev = dict(by_path[id(r)])
            ev.update(env=env, dim=dim, seed=r.seed)  # the config's, which group them
            seed_rows.append(seed_summary(r.rows, ev))
        steps = sorted({row["steps"] for row in seed_rows})
        protocols = {}
        for r in group:
            e = by_path[id(r)]["eval"]
            protocols.setdefault((e["episodes"], e.get("seed", EVAL_SEED)), []).append(r.seed)
        settings = dict(env=env, steps=steps[0] if len(steps) == 1 else [steps[0], steps[-1]])
        presets = {r.config.get("preset") for r in group}
        if len(presets) == 1 and None not in presets:
            settings["preset"] = presets.pop()
        if len(protocols) == 1:
            (episodes, seed), = protocols
            settings.update(eval_episodes=episodes, eval_seed=seed)
        else:
            settings["eval_protocols"] = [dict(episodes=e, seed=s, seeds=seeds)
                                          for (e, s), seeds in protocols.items()]
        summary = task_summary(settings, seed_rows)
        summary["runs"] = [r.path for r in group]
        out.append((summary, seed_rows, _differences(group)))
    return out


def report(runs: Sequence["Run"], episodes: int = EVAL_EPISODES, seed: int = EVAL_SEED,
           log: Optional[Callable[[str], None]] = None) -> Tuple[str, List[Dict[str, Any]]]:
    """(text, tasks) for :class:`Run` s: the markdown table with its notes, and per task
    {"summary", "seeds"} (JSON-safe). Runs without a run.json are evaluated
    (:func:`evaluate_run`, ``log(message)`` before each)."""
    evaluated = []
    for r in runs:
        if r.run is None and log is not None:
            model = os.path.join(r.path, "model.npz")
            log(f"evaluating {model} ({episodes} episodes, reset seeds "
                f"{_reset_seeds(seed, episodes)})")
        evaluated.append(r.run if r.run is not None else evaluate_run(r, episodes, seed))
    results = summarise_runs(runs, evaluated)
    diffs = {id(s): d for s, _, d in results}
    text = format_table([(s, rows) for s, rows, _ in results], extra=lambda s: diffs[id(s)])
    tasks = [json_safe(dict(summary=s, seeds=rows, notes=[notes(s)] + d))
             for s, rows, d in results]
    return text, tasks


# ------------------------------------------------------------------ figure
def write_figure(runs: Sequence["Run"], path: str) -> None:
    """One figure: per task (a panel), every seed's training curve (mean_return_100
    against env_steps) with its periodic evaluations (eval_return) as markers of
    the same colour; written atomically, the format by ``path``'s extension (png,
    svg, pdf...). ImportError when matplotlib is missing."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .fileio import atomic_write
    from .runfolder import draw_curve
    groups = list(group_runs(runs).items())
    ext = os.path.splitext(path)[1].lstrip(".").lower() or "png"
    n = len(groups)
    fig, axes = plt.subplots(1, n, figsize=(6 * n, 4), squeeze=False)
    try:
        if ext not in fig.canvas.get_supported_filetypes():
            raise ReportError(f"{path}: matplotlib cannot write .{ext} figures (png, svg, "
                              f"pdf, ...)")
        for ax, ((env, dim), group) in zip(axes[0], groups):
            for i, r in enumerate(group):
                draw_curve(ax, r.rows, color=f"C{i % 10}", label=f"seed {r.seed}")
            # one legend entry for every seed's lines and one for their markers
            ax.plot([], [], color="gray", label="training mean (last 100 episodes)")
            ax.plot([], [], linestyle="none", marker="o", color="gray",
                    label="deterministic eval")
            ax.set_title(f"{env}, D = {dim}")
            ax.legend(fontsize="small")
        fig.tight_layout()
        with atomic_write(path, "wb") as f:
            fig.savefig(f, format=ext, dpi=100)
    finally:
        plt.close(fig)
