"""Training throughput against the bare env, measured in one run.

For each env: (1) the env stepped with random actions (pre-drawn, so the
baseline pays for env.step and reset only), (2) HDPG training (collection and
updates, everything), and the split of the agent's time: per-step overhead on
top of env.step, and update time per step. The ratio train/random is the
issue's goal (>= 0.85 single env). The two alternate in --rounds rounds and
the medians are reported, so that a load that changes during the run (the
machine is shared) biases neither side.

The goal is judged with hdpg train's defaults, its periodic evaluation included
(hdpg.callbacks.DEFAULT_EVAL_EVERY, DEFAULT_EVAL_EPISODES): the cost of one
evaluation step is measured on the trained model, and ``ratio_with_eval`` charges
the worst case (every episode runs to the time limit) to every
DEFAULT_EVAL_EVERY training steps.

    python bench/train_throughput.py --env Walker2d-v4 --dim 1500 --steps 30000
    python bench/train_throughput.py --env HalfCheetah-v4 --dim 1000 --num-envs 2
    python bench/train_throughput.py --env HalfCheetah-v4 --dim 1000 --precision both
    python bench/train_throughput.py --api-vs-cli [--busy]  # HDPG(...).learn() against hdpg train

``--precision both`` trains a float32 and an int16 model of the same env in the same
rounds (each side once per round), and prints int16's steps/s over float32's, and the
ratio of the agent's own time per step (the run's wall time less the env's step and
reset, timed inside the run): the two models walk different trajectories, on which the
env's step does not cost the same.
With one env the env's ``step`` and ``reset`` are also timed inside the training run:
``ratio_in_run`` is the env's time over the run's (training's speed against the
simulator steps it took itself), which does not depend on how much the random actions'
trajectory costs the simulator against the policy's (on Walker2d a fallen walker's
contacts make the random baseline's step up to 1.5x dearer than the policy's).
``--busy`` keeps a busy loop running on one core for the whole measurement (a
user's laptop running something else). ``--api-vs-cli`` times, round after
round, ``hdpg train`` (a subprocess with the CLI's defaults; its own steps/s of
training, from progress.csv) against ``HDPG(env_id, dim=D).learn(steps)`` at
the Python API's defaults, in this process; ``--threads`` then sets neither
(each side keeps its default), so that the defaults are what is compared.
"""
import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np


class RandomRunner:
    """The bare env stepped with pre-drawn random actions."""

    def __init__(self, env_id, seed=0):
        import gymnasium as gym
        self.env = gym.make(env_id)
        self.env.reset(seed=seed)
        self.rng = np.random.default_rng(seed)

    def steps_per_s(self, steps):
        env = self.env
        low, high = env.action_space.low, env.action_space.high
        acts = self.rng.uniform(low, high, (steps, low.shape[0]))
        t0 = time.perf_counter()
        for t in range(steps):
            _, _, term, trunc, _ = env.step(acts[t])
            if term or trunc:
                env.reset()
        return steps / (time.perf_counter() - t0)


class TrainRunner:
    """HDPG training, continued round after round (one model). With one env, its
    ``step`` and ``reset`` are timed inside the run, so that the agent's own time
    (the run's wall time less the env's) is known apart from what the env costs on
    this model's trajectory, which the random-action baseline does not pay alike
    (MuJoCo's step costs more in some states than in others)."""

    def __init__(self, env_id, dim, num_envs, seed=0, **hyperparameters):
        from hdpg import HDPG
        self.model = HDPG(env_id, dim=dim, seed=seed, num_envs=num_envs, **hyperparameters)
        self.env_s = [0.0]
        if num_envs == 1:
            env = self.model.collector.env
            env.step, env.reset = (self._timed(env.step), self._timed(env.reset))
        self.model.learn(self.model.config.update_every)  # warm-up (first touch of buffers)

    def _timed(self, fn):
        acc, clock = self.env_s, time.perf_counter

        def timed(*args, **kwargs):
            t = clock()
            out = fn(*args, **kwargs)
            acc[0] += clock() - t
            return out
        return timed

    def steps_per_s(self, steps):
        """(steps/s, update s per step, env s per step or nan) of ``steps`` more steps."""
        upd = []
        s0 = self.model.num_timesteps
        self.env_s[0] = 0.0
        t0 = time.perf_counter()
        self.model.learn(steps, callback=lambda m, s: upd.append(s["update_s"]))
        dt = time.perf_counter() - t0
        done = self.model.num_timesteps - s0
        env = self.env_s[0] / done if self.model.num_envs == 1 else float("nan")
        return done / dt, sum(upd) / done, env


def eval_us_per_step(model, env_id, episodes):
    """Microseconds per step of the deterministic evaluation of ``model``, and the
    env's time limit."""
    import gymnasium as gym
    from hdpg.evaluate import evaluate
    env = gym.make(env_id)
    try:
        t0 = time.perf_counter()
        res = evaluate(model.policy(model.config.precision), env, episodes, seed=0)
        dt = time.perf_counter() - t0
        return 1e6 * dt / sum(res.lengths), env.spec.max_episode_steps
    finally:
        env.close()


def with_eval(train_steps_per_s, eval_us, limit):
    """Training steps/s with hdpg train's default evaluation, at worst (full episodes)."""
    from hdpg.callbacks import DEFAULT_EVAL_EPISODES, DEFAULT_EVAL_EVERY
    eval_s = eval_us * 1e-6 * DEFAULT_EVAL_EPISODES * (limit or 1000)
    return 1.0 / (1.0 / train_steps_per_s + eval_s / DEFAULT_EVAL_EVERY)


def cli_steps_per_s(env_id, dim, steps, seed=0):
    """hdpg train's own training steps/s (the last progress.csv row), CLI defaults."""
    with tempfile.TemporaryDirectory() as d:
        subprocess.run([sys.executable, "-m", "hdpg.cli.main", "train", "--env", env_id,
                        "--dim", str(dim), "--steps", str(steps), "--seed", str(seed),
                        "--out", os.path.join(d, "run"), "--quiet"],
                       check=True, capture_output=True)
        with open(os.path.join(d, "run", "progress.csv")) as f:
            return float(list(csv.DictReader(f))[-1]["steps_per_s"])


def api_steps_per_s(env_id, dim, steps, seed=0):
    """HDPG(env_id, dim=dim).learn(steps) at the API's defaults, steps/s of learn()."""
    from hdpg import HDPG
    model = HDPG(env_id, dim=dim, seed=seed)
    try:
        t0 = time.perf_counter()
        model.learn(steps)
        return steps / (time.perf_counter() - t0)
    finally:
        model.close()


def api_vs_cli(envs, dims, args):
    rows = []
    for env_id, dim in zip(envs, dims):
        clis, apis = [], []
        for r in range(args.rounds):
            clis.append(cli_steps_per_s(env_id, dim, args.steps, seed=r))
            apis.append(api_steps_per_s(env_id, dim, args.steps, seed=r))
        cli_sps, api_sps = float(np.median(clis)), float(np.median(apis))
        rows.append(dict(env=env_id, dim=dim, steps=args.steps, rounds=args.rounds,
                         busy=args.busy, cli_steps_per_s=round(cli_sps, 1),
                         api_steps_per_s=round(api_sps, 1),
                         api_over_cli=round(api_sps / cli_sps, 3)))
        if not args.json:
            print(f"{env_id} D={dim}{' (a busy core)' if args.busy else ''}: hdpg train "
                  f"{cli_sps:.0f} steps/s, HDPG(...).learn() {api_sps:.0f} steps/s, "
                  f"API / CLI {api_sps / cli_sps:.3f}")
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--env", action="append", help="env id (repeatable)")
    ap.add_argument("--dim", type=int, action="append", help="D per env (repeatable)")
    ap.add_argument("--steps", type=int, default=15000, help="steps per round and side")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--num-envs", type=int, default=1)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--precision", choices=["float32", "int16", "both"], default="float32",
                    help="the trainer's precision; both: float32 and int16 side by side")
    ap.add_argument("--api-vs-cli", action="store_true",
                    help="hdpg train against HDPG(...).learn(), each at its defaults")
    ap.add_argument("--busy", action="store_true", help="a busy loop on one core throughout")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    envs = args.env or ["Walker2d-v4", "HalfCheetah-v4"]
    dims = args.dim or [{"Walker2d-v4": 1500, "HalfCheetah-v4": 1000}.get(e, 1000) for e in envs]
    busy = (subprocess.Popen([sys.executable, "-c", "while True: pass"]) if args.busy
            else None)
    try:
        if args.api_vs_cli:
            rows = api_vs_cli(envs, dims, args)
        else:
            rows = measure(envs, dims, args)
    finally:
        if busy is not None:
            busy.kill()
    if args.json:
        print(json.dumps(rows))


def measure(envs, dims, args):
    rows = []
    from hdpg import kernels
    kernels.set_num_threads(args.threads)
    precisions = ["float32", "int16"] if args.precision == "both" else [args.precision]
    for env_id, dim in zip(envs, dims):
        rr = RandomRunner(env_id)
        trs = {p: TrainRunner(env_id, dim, args.num_envs, precision=p) for p in precisions}
        rnds = []
        trns, upds, envs_s = ({p: [] for p in precisions} for _ in range(3))
        for _ in range(args.rounds):  # every side once per round, one after the other
            rnds.append(rr.steps_per_s(args.steps))
            for p, tr in trs.items():
                t, u, e = tr.steps_per_s(args.steps)
                trns[p].append(t)
                upds[p].append(u)
                envs_s[p].append(e)
        rnd = float(np.median(rnds))
        env_rows = {}
        for p, tr in trs.items():
            eval_us, limit = eval_us_per_step(tr.model, env_id, 5)
            tr.model.close()
            env_rows[p] = row = result_row(env_id, dim, args, p, rnd, float(np.median(trns[p])),
                                           float(np.median(upds[p])), eval_us, limit)
            # The agent's own time per step: the run's wall time less the env's, per round.
            own = [1e6 * (1.0 / t - e) for t, e in zip(trns[p], envs_s[p])]
            env_us = 1e6 * float(np.median(envs_s[p]))
            row["env_us_per_step_in_training"] = round(env_us, 2)
            row["agent_own_us_per_step"] = round(float(np.median(own)), 2)
            # Training's speed against its own simulator steps, both timed in this run.
            row["ratio_in_run"] = round(env_us / (env_us + row["agent_own_us_per_step"]), 3)
            rows.append(row)
            if not args.json:
                print(f"{env_id} D={dim} K={args.num_envs} {p}: random {rnd:.0f} steps/s, "
                      f"train {row['train_steps_per_s']:.0f} steps/s, ratio {row['ratio']:.3f}; "
                      f"agent {row['agent_us_per_step']:.1f} us/step = update "
                      f"{row['update_us_per_step']:.1f} + collection "
                      f"{row['collect_overhead_us_per_step']:.1f}; with the default evaluation "
                      f"({row['eval_us_per_step']:.0f} us per evaluation step, full episodes) "
                      f"{row['train_steps_per_s_with_eval']:.0f} steps/s, ratio "
                      f"{row['ratio_with_eval']:.3f}")
                if args.num_envs == 1:
                    print(f"  the env's step and reset in training "
                          f"{row['env_us_per_step_in_training']:.1f} us/step (bare, random "
                          f"actions: {1e6 / rnd:.1f}); the agent's own time "
                          f"{row['agent_own_us_per_step']:.1f} us/step; training at "
                          f"{row['ratio_in_run']:.3f}x the speed of its own env steps")
        if len(env_rows) == 2:
            i16, f32 = env_rows["int16"], env_rows["float32"]
            ratio = i16["train_steps_per_s"] / f32["train_steps_per_s"]
            i16["int16_over_float32"] = round(ratio, 3)
            if args.num_envs == 1:
                i16["agent_own_int16_over_float32"] = round(
                    i16["agent_own_us_per_step"] / f32["agent_own_us_per_step"], 3)
            if not args.json:
                print(f"{env_id} D={dim}: int16 training at {ratio:.3f}x float32's steps/s"
                      + (f"; the agent's own time per step int16 / float32 "
                         f"{i16['agent_own_int16_over_float32']:.3f}"
                         if args.num_envs == 1 else ""))
    return rows


def result_row(env_id, dim, args, precision, rnd, trn, upd_per_step, eval_us, limit):
    """The figures of one env and precision: medians over the rounds (steps/s, s per step)."""
    trn_eval = with_eval(trn, eval_us, limit)
    per_step_total = 1e6 / trn
    return dict(env=env_id, dim=dim, num_envs=args.num_envs, precision=precision,
                steps=args.steps, rounds=args.rounds, threads=args.threads,
                random_steps_per_s=round(rnd, 1), train_steps_per_s=round(trn, 1),
                ratio=round(trn / rnd, 3), eval_us_per_step=round(eval_us, 2),
                train_steps_per_s_with_eval=round(trn_eval, 1),
                ratio_with_eval=round(trn_eval / rnd, 3),
                agent_us_per_step=round(per_step_total - 1e6 / rnd, 2),
                update_us_per_step=round(upd_per_step * 1e6, 2),
                collect_overhead_us_per_step=round(per_step_total - 1e6 / rnd
                                                   - upd_per_step * 1e6, 2),
                busy=args.busy)


if __name__ == "__main__":
    main()
