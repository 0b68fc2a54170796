"""HDPG against Stable-Baselines3 PPO in the paper's configuration (paper §5.2-5.3).

For each env and seed, in one invocation: HDPG (hdpg's defaults, D by env:
HalfCheetah 1000, Walker2d 1500) and SB3 PPO with the paper's network (actor
and critic MLPs of two 128-unit layers, separate) and update period (3000
steps of one env), the same step budget, seed and number of threads, one run
after the other (never at the same time, so they do not share the CPU).

PPO: SB3's defaults otherwise (lr 3e-4, 10 epochs, minibatch 64, GAE 0.95,
clip 0.2), with VecNormalize (observations and rewards) by default, since
SB3 PPO learns far better with it here (docs/algorithm.md); ``--ppo-no-normalize``
turns it off. Episode returns are the raw env's (a Monitor under the
normalisation), 100-episode means from SB3's 100-episode buffer.

Timings of the updates, per 3000-sample batch (medians over the run):
  - HDPG: the agent's own timing of its actor update and of its critic update.
  - PPO: the whole ``train()`` of each batch is timed in the run (actor and
    critic together: SB3 backpropagates one summed loss). To split it, after
    training the last batch is replayed on a copy of the policy with the same
    epochs and minibatches, once with the actor's loss only (policy and
    entropy terms, features + pi net + action head + log σ) and once with the
    critic's only (value loss, features + vf net + value head), each with its
    own Adam and SB3's gradient clipping. The split is therefore an attribution
    measured on a replay; the combined in-run number is the measured one.

Outputs in --out: ``<env>-s<seed>-{hdpg,ppo}.csv`` (learning curves: steps,
wall, episodes, 100-episode mean, update timings), ``summary.csv``,
``summary.md`` (the tables), and plots ``curves_steps.png``,
``curves_wall.png`` and ``update_cost.png`` (the bars of the paper's Fig. 5).

Needs the compare extra: pip install "hdpg[compare]".

    nice -n 5 python bench/compare_ppo.py --env HalfCheetah-v4 --env Walker2d-v4 \\
        --steps 300000 --seed 0 --out bench/results/compare-ppo
    python bench/compare_ppo.py --env HalfCheetah-v4 --steps 6000 --out /tmp/cmp  # smoke
"""
import argparse
import csv
import json
import math
import os
import platform
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))

from hdpg.sweep import goal_for, summarise_curve, train_hdpg  # noqa: E402

INSTALL = 'pip install "hdpg[compare]"'
CURVE_COLUMNS = ["env_steps", "wall_s", "episodes", "mean_return_100", "batch_steps", "actor_s",
                 "critic_s", "update_s"]
PPO_NET = dict(pi=[128, 128], vf=[128, 128])


def require_compare():
    """Import the compare extra, or exit 1 with one line saying what to install."""
    missing = []
    for mod in ("torch", "stable_baselines3", "matplotlib"):
        try:
            __import__(mod)
        except ImportError:
            missing.append(mod)
    if missing:
        sys.stderr.write(f"compare_ppo needs {', '.join(missing)}: {INSTALL}\n")
        sys.exit(1)


# ---------------------------------------------------------------- PPO
def make_ppo_class():
    """PPO whose ``train()`` (one update over the batch) is timed."""
    from stable_baselines3 import PPO

    class TimedPPO(PPO):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            self.train_times = []

        def train(self):
            t0 = time.perf_counter()
            super().train()
            self.train_times.append(time.perf_counter() - t0)

    return TimedPPO


def ppo_split_replay(model, repeats=1):
    """(actor_s, critic_s): one update's worth of epochs over the last batch, per part.

    Runs on a copy of the policy (the trained model is untouched) and on
    the rollout buffer left by the last collection.
    """
    import torch
    import torch.nn.functional as F
    policy = model.policy_class(model.observation_space, model.action_space, model.lr_schedule,
                                **model.policy_kwargs)
    policy.load_state_dict(model.policy.state_dict())
    policy.set_training_mode(True)
    buf = model.rollout_buffer
    clip = model.clip_range(1.0) if callable(model.clip_range) else model.clip_range
    ent_coef, vf_coef, max_norm = model.ent_coef, model.vf_coef, model.max_grad_norm
    fe = list(policy.features_extractor.parameters())  # Flatten: no parameters
    actor_params = fe + list(policy.mlp_extractor.policy_net.parameters()) + \
        list(policy.action_net.parameters()) + [policy.log_std]
    critic_params = fe + list(policy.mlp_extractor.value_net.parameters()) + \
        list(policy.value_net.parameters())
    lr = model.lr_schedule(1.0)
    opt_a = torch.optim.Adam(actor_params, lr=lr, eps=1e-5)
    opt_c = torch.optim.Adam(critic_params, lr=lr, eps=1e-5)

    def actor_step(data):
        features = policy.extract_features(data.observations)
        latent_pi = policy.mlp_extractor.forward_actor(features)
        dist = policy._get_action_dist_from_latent(latent_pi)
        logp = dist.log_prob(data.actions)
        adv = data.advantages
        if model.normalize_advantage and len(adv) > 1:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        ratio = torch.exp(logp - data.old_log_prob)
        loss = -torch.min(adv * ratio, adv * torch.clamp(ratio, 1 - clip, 1 + clip)).mean()
        loss = loss - ent_coef * dist.entropy().mean()
        opt_a.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(actor_params, max_norm)
        opt_a.step()

    def critic_step(data):
        features = policy.extract_features(data.observations)
        values = policy.value_net(policy.mlp_extractor.forward_critic(features)).flatten()
        loss = vf_coef * F.mse_loss(data.returns, values)
        opt_c.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(critic_params, max_norm)
        opt_c.step()

    times = {}
    for name, step in (("actor", actor_step), ("critic", critic_step)):
        best = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _epoch in range(model.n_epochs):
                for data in buf.get(model.batch_size):
                    step(data)
            best.append(time.perf_counter() - t0)
        times[name] = min(best)
    return times["actor"], times["critic"]


def train_ppo(env_id, steps, seed, threads, normalize=True, batch_size=64, on_update=None):
    """Train SB3 PPO in the paper's configuration; return (result, curve)."""
    import gymnasium as gym
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
    torch.set_num_threads(threads)
    venv = DummyVecEnv([lambda: Monitor(gym.make(env_id))])
    if normalize:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=True, gamma=0.99)
    venv.seed(seed)
    TimedPPO = make_ppo_class()
    model = TimedPPO("MlpPolicy", venv, n_steps=3000, batch_size=batch_size, seed=seed,
                     device="cpu", verbose=0, policy_kwargs=dict(net_arch=PPO_NET))
    curve = []
    t0 = [None]

    class Record(BaseCallback):
        # called after each collection, i.e. after the previous batch's train()
        def _on_training_start(self):
            t0[0] = time.perf_counter()

        def _on_step(self):
            return True

        def _on_rollout_end(self):
            m = self.model
            eps = [e["r"] for e in m.ep_info_buffer]
            train_s = m.train_times[-1] if m.train_times else float("nan")
            row = dict(env_steps=m.num_timesteps, wall_s=time.perf_counter() - t0[0],
                       episodes=self.episodes(),
                       mean_return_100=float(sum(eps) / len(eps)) if eps else float("nan"),
                       batch_steps=m.n_steps, actor_s=float("nan"), critic_s=float("nan"),
                       update_s=train_s)
            curve.append(row)
            if on_update is not None:
                on_update(row)

        def episodes(self):
            mon = self.training_env.envs[0] if not normalize else self.training_env.venv.envs[0]
            return len(mon.get_episode_rewards())

    model.learn(steps, callback=Record())
    wall = time.perf_counter() - t0[0]
    # Each row was recorded when its batch was collected, before its train():
    # put that batch's train() time on it, and on its wall-clock, so that a
    # row means "after the update of this batch" as HDPG's rows do.
    times = model.train_times
    for i, row in enumerate(curve):
        row["update_s"] = times[i] if i < len(times) else float("nan")
        if i < len(times):
            row["wall_s"] += times[i]
    if curve:
        curve[-1]["wall_s"] = wall
    actor_s, critic_s = ppo_split_replay(model, repeats=2)
    result = summarise_curve(curve, goal_for(env_id), batch=3000)
    upd = sorted(t for t in times)
    result.update(env=env_id, seed=seed, steps=model.num_timesteps, threads=threads,
                  update_s_per_batch=_median(upd), actor_s_per_batch=actor_s,
                  critic_s_per_batch=critic_s, actor_s_total=float("nan"),
                  critic_s_total=float("nan"), update_s_total=sum(times),
                  normalize=normalize, batch_size=batch_size,
                  grad_steps_per_batch=model.n_epochs * math.ceil(3000 / batch_size))
    venv.close()
    return result, curve


def _median(xs):
    if not xs:
        return float("nan")
    n = len(xs)
    return xs[n // 2] if n % 2 else 0.5 * (xs[n // 2 - 1] + xs[n // 2])


# ------------------------------------------------------------- analysis
def value_at(curve, key, x, field="mean_return_100"):
    """``field`` at the last curve point with ``key`` <= x (nan before the first)."""
    v = float("nan")
    for row in curve:
        if row[key] <= x * (1 + 1e-5) + 1e-9:  # the CSVs keep 6 digits
            v = row[field]
        else:
            break
    return v


def write_curve(path, curve):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CURVE_COLUMNS, extrasaction="ignore")
        w.writeheader()
        for row in curve:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})


def read_curve(path):
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def fmt(v, nd=1):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def markdown(rows, machine, cmd):
    by = {}
    for r in rows:
        by.setdefault((r["env"], r["seed"]), {})[r["method"]] = r
    out = [f"Machine: {machine}. Command: `{cmd}`.", ""]
    out += ["| env | seed | method | steps | final 100-ep mean | at equal wall-clock "
            "| steps/s | wall s | goal | steps to goal | episodes to goal | s to goal |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for (env, seed), d in by.items():
        for m in ("hdpg", "ppo"):
            r = d.get(m)
            if r is None:
                continue
            out.append(f"| {env} | {seed} | {r['label']} | {r['steps']} | "
                       f"{fmt(r['final_mean_return_100'])} | {fmt(r['at_equal_wall'])} "
                       f"(at {fmt(r['equal_wall_s'], 0)} s) | {fmt(r['steps_per_s'], 0)} | "
                       f"{fmt(r['wall_s'], 0)} | {fmt(r['goal'], 0)} | {fmt(r['goal_steps'])} | "
                       f"{fmt(r['goal_episodes'])} | {fmt(r['goal_wall_s'], 0)} |")
    out += ["", "Update cost per 3000-sample batch (median over the run, milliseconds):", "",
            "| env | seed | method | actor ms | critic ms | whole update ms (fastest) | "
            "PPO/HDPG actor | PPO/HDPG critic | PPO/HDPG whole update |",
            "|---|---|---|---|---|---|---|---|---|"]
    for (env, seed), d in by.items():
        h, p = d.get("hdpg"), d.get("ppo")
        for m in ("hdpg", "ppo"):
            r = d.get(m)
            if r is None:
                continue
            ra = rc = ru = "—"
            if m == "ppo" and h is not None:
                ra = f"{r['actor_s_per_batch'] / h['actor_s_per_batch']:.1f}×"
                rc = f"{r['critic_s_per_batch'] / h['critic_s_per_batch']:.1f}×"
                ru = (f"{r['update_s_per_batch'] / h['update_s_per_batch']:.1f}× "
                      f"({r['update_s_min'] / h['update_s_min']:.1f}×)")
            out.append(f"| {env} | {seed} | {r['label']} | {1e3 * r['actor_s_per_batch']:.1f} | "
                       f"{1e3 * r['critic_s_per_batch']:.1f} | "
                       f"{1e3 * r['update_s_per_batch']:.1f} ({1e3 * r['update_s_min']:.1f}) | "
                       f"{ra} | {rc} | {ru} |")
        del p
    scaled = []
    for (env, seed), d in by.items():
        h, p = d.get("hdpg"), d.get("ppo")
        if h is None or p is None:
            continue
        split = p["actor_s_per_batch"] + p["critic_s_per_batch"]
        k = p["update_s_per_batch"] / split
        scaled.append(f"- {env} s{seed}: PPO's replayed actor + critic = {1e3 * split:.0f} ms, "
                      f"{split / p['update_s_per_batch']:.2f}× its in-run update; scaled to the "
                      f"in-run update: actor {1e3 * k * p['actor_s_per_batch']:.0f} ms "
                      f"({k * p['actor_s_per_batch'] / h['actor_s_per_batch']:.1f}× HDPG's), "
                      f"critic {1e3 * k * p['critic_s_per_batch']:.0f} ms "
                      f"({k * p['critic_s_per_batch'] / h['critic_s_per_batch']:.1f}× HDPG's).")
    if scaled:
        out += ["", "PPO's split scaled so that it adds up to its measured in-run update "
                "(the conservative reading: two separate passes repeat the shared work):", ""]
        out += scaled
    out += ["", "Medians over the run's 3000-sample batches; in brackets the fastest batch "
            "(the least disturbed by other load). HDPG's actor and critic are timed by the agent "
            "in the run; PPO's whole update (actor and critic in one backward pass) is timed in "
            "the run, and its actor/critic split comes from replaying the last batch with each "
            "loss alone (fastest of 2 replays; bench/compare_ppo.py)."]
    return "\n".join(out) + "\n"


def plots(out, curves, rows):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    envs = sorted({k[0] for k in curves})
    for key, label, name in (("env_steps", "env steps", "curves_steps.png"),
                             ("wall_s", "wall-clock (s)", "curves_wall.png")):
        fig, axes = plt.subplots(1, len(envs), figsize=(5.5 * len(envs), 3.8), squeeze=False)
        for ax, env in zip(axes[0], envs):
            for (e, seed, method), c in sorted(curves.items()):
                if e != env:
                    continue
                ax.plot([r[key] for r in c], [r["mean_return_100"] for r in c],
                        label=f"{'HDPG' if method == 'hdpg' else 'SB3 PPO'} s{seed}",
                        color="C0" if method == "hdpg" else "C3")
            g = goal_for(env)
            if g is not None:
                ax.axhline(g, color="gray", ls="--", lw=0.8, label=f"goal {g:g}")
            ax.set_title(env)
            ax.set_xlabel(label)
            ax.set_ylabel("mean return (last 100 episodes)")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(os.path.join(out, name), dpi=80)
        plt.close(fig)
    # Figure 5: actor / critic update time per batch
    import numpy as np
    keys = [(r["env"], r["seed"]) for r in rows if r["method"] == "hdpg"]
    fig, ax = plt.subplots(figsize=(2.6 + 2.2 * len(keys), 3.8))
    x = np.arange(len(keys))
    w = 0.2
    for i, (method, part, color) in enumerate((("hdpg", "actor", "C0"), ("ppo", "actor", "C3"),
                                               ("hdpg", "critic", "C9"), ("ppo", "critic", "C1"))):
        vals = []
        for k in keys:
            r = next((r for r in rows if (r["env"], r["seed"]) == k and r["method"] == method),
                     None)
            vals.append(1e3 * r[f"{part}_s_per_batch"] if r else float("nan"))
        ax.bar(x + (i - 1.5) * w, vals, w, color=color,
               label=f"{'HDPG' if method == 'hdpg' else 'PPO'} {part}")
    ax.set_xticks(x)
    ax.set_xticklabels([f"{e} s{s}" for e, s in keys], fontsize=8)
    ax.set_yscale("log")
    top = max((r[f"{p}_s_per_batch"] for r in rows for p in ("actor", "critic")), default=1.0)
    ax.set_ylim(top=1e3 * top * 8)  # room for the legend above the bars
    ax.set_title("Actor and critic update cost")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8, ncol=2, loc="upper center")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "update_cost.png"), dpi=80)
    plt.close(fig)


def machine_line(threads):
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, {threads} thread(s) per method"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--env", action="append", help="env id (repeat); default: HalfCheetah-v4 "
                    "and Walker2d-v4")
    ap.add_argument("--steps", type=int, default=300_000, help="env steps per method")
    ap.add_argument("--seed", type=int, action="append", help="seed (repeat); default 0")
    ap.add_argument("--threads", type=int, default=1, help="threads of each method (torch and "
                    "the hdpg kernels)")
    ap.add_argument("--dim", type=int, default=None, help="HDPG's D (default by env)")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="HDPG hyperparameter overrides")
    ap.add_argument("--ppo-no-normalize", action="store_true",
                    help="PPO without VecNormalize")
    ap.add_argument("--ppo-batch-size", type=int, default=64, help="PPO minibatch (SB3's 64)")
    ap.add_argument("--only", choices=["hdpg", "ppo"], help="run one method (and reuse the "
                    "other's CSV in --out for the summary)")
    ap.add_argument("--summarise", action="store_true", help="train nothing: rebuild the "
                    "summary, tables and plots from the results and curves in --out")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    if args.steps <= 0 or args.threads <= 0:
        ap.error("--steps and --threads must be positive")
    require_compare()
    envs = args.env or ["HalfCheetah-v4", "Walker2d-v4"]
    seeds = args.seed or [0]
    params = {}
    for item in args.set:
        k, _, v = item.partition("=")
        try:
            params[k] = json.loads(v)
        except ValueError:
            params[k] = v
    os.makedirs(args.out, exist_ok=True)
    cmd = "python bench/compare_ppo.py " + " ".join(sys.argv[1:] if argv is None else argv)
    rows, curves = [], {}
    if args.summarise and os.path.isfile(os.path.join(args.out, "command.txt")):
        with open(os.path.join(args.out, "command.txt")) as f:
            cmd = f.read().strip()  # the command that trained the runs
    elif not args.summarise and not args.only:
        with open(os.path.join(args.out, "command.txt"), "w") as f:
            f.write(cmd + "\n")
    results_path = os.path.join(args.out, "results.json")
    old = {}
    if os.path.isfile(results_path):
        with open(results_path) as f:
            old = {(r["env"], r["seed"], r["method"]): r for r in json.load(f)}
    for env in envs:
        for seed in seeds:
            for method in ("hdpg", "ppo"):
                csv_path = os.path.join(args.out, f"{env}-s{seed}-{method}.csv")
                if args.summarise or (args.only and args.only != method):
                    if (env, seed, method) in old and os.path.isfile(csv_path):
                        rows.append(old[(env, seed, method)])
                        curves[(env, seed, method)] = read_curve(csv_path)
                    continue
                print(f"{env} seed {seed}: {method} for {args.steps} steps ...", file=sys.stderr,
                      flush=True)
                if method == "hdpg":
                    res, curve = train_hdpg(env, args.steps, seed=seed, dim=args.dim,
                                            threads=args.threads, params=params)
                    res["update_s_per_batch"] = _median(sorted(
                        r["update_s"] for r in curve if r["batch_steps"] == 3000))
                    res["label"] = f"HDPG D={res['dim']}"
                else:
                    res, curve = train_ppo(env, args.steps, seed, args.threads,
                                           normalize=not args.ppo_no_normalize,
                                           batch_size=args.ppo_batch_size)
                    res["label"] = "SB3 PPO" + (" +VecNormalize" if res["normalize"] else "")
                res["method"] = method
                write_curve(csv_path, curve)
                curves[(env, seed, method)] = curve
                rows.append(res)
                print(f"  final 100-episode mean {res['final_mean_return_100']:.1f}, "
                      f"{res['steps_per_s']:.0f} steps/s, {res['wall_s']:.0f} s", file=sys.stderr,
                      flush=True)
    if not rows:
        print(f"compare_ppo: no results in {args.out}", file=sys.stderr)
        return 1
    for r in rows:  # the fastest combined update of the run, from its curve (shared machine)
        c = curves[(r["env"], r["seed"], r["method"])]
        r["update_s_min"] = min((x["update_s"] for x in c if x["batch_steps"] == 3000
                                 and not math.isnan(x["update_s"])), default=float("nan"))
    # equal wall-clock: both methods at the shorter of the two runs' wall time
    for r in rows:
        other = [o for o in rows if (o["env"], o["seed"]) == (r["env"], r["seed"])]
        W = min(o["wall_s"] for o in other)
        r["equal_wall_s"] = W
        r["at_equal_wall"] = value_at(curves[(r["env"], r["seed"], r["method"])], "wall_s", W)
    with open(results_path, "w") as f:
        json.dump(rows, f, indent=1, default=str)
    cols = ["env", "seed", "method", "label", "steps", "final_mean_return_100", "episodes",
            "wall_s", "steps_per_s", "equal_wall_s", "at_equal_wall", "goal", "goal_steps",
            "goal_episodes", "goal_wall_s", "actor_s_per_batch", "critic_s_per_batch",
            "update_s_per_batch", "update_s_min", "threads"]
    with open(os.path.join(args.out, "summary.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    md = markdown(rows, machine_line(args.threads), cmd)
    with open(os.path.join(args.out, "summary.md"), "w") as f:
        f.write(md)
    plots(args.out, curves, rows)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
