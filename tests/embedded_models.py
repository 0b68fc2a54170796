"""Model files for the export / embedded tests: a briefly trained one and synthetic ones.

``synthetic_model`` writes a valid model.npz (hdpg.modelio format) from the
random arrays of ``hdpg.q15.synthetic.random_model`` (trained-like magnitudes) without
training, so tests can use HalfCheetah-sized models (n=17, m=6, D=1000) in
milliseconds; ``trained_model`` trains InvertedPendulum-v4 briefly through the
Python API (a real model, as a user would export it).
"""
import numpy as np


def synthetic_model(path, n=17, D=1000, m=6, seed=0, act_bound=1.0, mu_scale=1.0, **config):
    """Write a model.npz of sizes n, D, m and return its path.

    ``mu_scale`` multiplies C (so that some action means leave the bounds and
    the clipping is exercised); ``config`` overrides HDPGConfig fields. With
    ``projection="hash"`` H and B are the hash generator's for the 32-bit seed
    ``seed + 12345`` (as training with that option draws them).
    """
    from hdpg import __version__
    from hdpg.config import HDPGConfig
    from hdpg.modelio import FORMAT_NAME, FORMAT_VERSION, save_model
    from hdpg.q15.synthetic import random_model
    r = random_model(n=n, D=D, m=m, seed=seed)
    cfg = HDPGConfig.preset("default", **config)
    cfg.dim = D
    lo = -act_bound * np.ones(m)
    arrays = {
        "H": r["H"], "B": r["B"], "C": (r["C"] * mu_scale).astype(np.float32),
        "M_re": r["M_re"], "M_im": r["M_im"],
        "log_sigma": np.full(m, np.log(0.3)), "obs_mean": r["obs_mean"], "obs_var": r["obs_var"],
        "obs_low": np.full(n, -np.inf), "obs_high": np.full(n, np.inf),
        "act_low": lo, "act_high": -lo,
        "adam_m": np.zeros((D, m), np.float32), "adam_v": np.zeros((D, m), np.float32),
        "adam_sigma_m": np.zeros(m), "adam_sigma_v": np.zeros(m),
        "recent_returns": np.zeros(0),
    }
    if cfg.projection == "hash":
        from hdpg.encoder import generated_arrays, generator_for
        gen = generator_for(cfg.bandwidth, cfg.obs_clip, seed + 12345)
        arrays["H"], arrays["B"] = generated_arrays(gen, n, D)
        arrays["projection_seed"] = np.array(gen.seed, np.uint32)
    meta = {
        "format": FORMAT_NAME, "format_version": FORMAT_VERSION, "hdpg_version": __version__,
        "env_id": "Synthetic-v0", "obs_shape": [n], "action_shape": [m], "dim": D,
        "config": cfg.to_dict(), "obs_count": 1000.0, "sigma": [0.3] * m,
        "num_timesteps": 0, "num_updates": 0, "episodes": 0, "seed": seed,
        "rng_state": np.random.Generator(np.random.PCG64(seed)).bit_generator.state,
        "adam_t": 0, "adam_sigma_t": 0, "num_envs": 1,
    }
    save_model(path, arrays, meta)
    return path


def trained_model(path, steps=3000, dim=64, seed=0, env_id="InvertedPendulum-v4", **config):
    """Train ``env_id`` (InvertedPendulum-v4) for ``steps`` steps at D = ``dim`` and save it
    (``config``: more HDPGConfig fields, e.g. projection="hash")."""
    from hdpg.agent import HDPG
    model = HDPG(env_id, dim=dim, seed=seed, update_every=1000, epochs=2,
                 critic_epochs=2, minibatch_size=250, **config)
    try:
        model.learn(steps)
        model.save(path)
    finally:
        model.close()
    return path


def observations(n, count, seed=0, scale=3.0):
    """Raw observations (count x n) spanning the normaliser's range and beyond its clip."""
    rng = np.random.default_rng(seed)
    obs = rng.standard_normal((count, n)) * scale
    obs[: max(1, count // 20)] *= 40.0        # some far outside +-10 std: the clip
    return obs


def obs_text(obs):
    """Observations as `hdpg predict` reads them: one line each, repr (exact) floats."""
    return "".join(" ".join(repr(float(v)) for v in row) + "\n" for row in obs)


def deepest_stack(folder, root="Reset_Handler"):
    """(bytes, call chain) of the deepest stack from ``root``, from the GCC
    ``-fcallgraph-info=su`` files (*.ci) in ``folder`` and below: the sum of the static
    frame sizes along the worst call path. Functions without a frame size
    (libgcc's soft-float helpers, libc) count 0: allow for them separately.
    Raises ValueError on recursion or a dynamic frame (neither is bounded)."""
    import glob
    import re
    frames, edges = {}, {}
    for path in glob.glob(f"{folder}/**/*.ci", recursive=True):
        text = open(path).read()
        for title, label in re.findall(r'node: \{ title: "([^"]+)" label: "([^"]*)"', text):
            m = re.search(r"\\n(\d+) bytes \((\w+)", label)
            if m:
                if m.group(2) != "static":
                    raise ValueError(f"{title}: {m.group(2)} stack frame")
                frames[title] = int(m.group(1))
        for src, dst in re.findall(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"', text):
            edges.setdefault(src, set()).add(dst)

    def name(t):   # static functions are titled "file.c:fn"
        return t.rsplit(":", 1)[-1]

    by_name = {}
    for t in list(frames) + list(edges):
        by_name.setdefault(name(t), set()).add(t)
    memo = {}

    def depth(t, stack):
        if t in stack:
            raise ValueError("recursion through " + " -> ".join(stack + (t,)))
        if t not in memo:
            best = (0, ())
            for c in edges.get(t, ()):
                targets = by_name.get(name(c), {c}) if c not in frames else {c}
                for u in targets:
                    best = max(best, depth(u, stack + (t,)))
            memo[t] = (frames.get(t, 0) + best[0], (name(t),) + best[1])
        return memo[t]

    roots = by_name.get(root)
    if not roots:
        raise ValueError(f"no {root} in {folder}")
    return max(depth(r, ()) for r in roots)


def env_observations(env_id, count, seed=0):
    """Raw observations (count x n) of ``env_id`` under random actions, as an env gives them."""
    import gymnasium as gym
    env = gym.make(env_id)
    try:
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        rows = []
        while len(rows) < count:
            rows.append(np.asarray(obs, np.float64))
            obs, _, term, trunc, _ = env.step(env.action_space.sample())
            if term or trunc:
                obs, _ = env.reset()
        return np.array(rows)
    finally:
        env.close()
