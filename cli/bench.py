"""``hdpg bench``: speed, accuracy and a static cost model of the float32 and int16 paths."""
import json

import click


def _best_ns(fn, budget=0.3):
    """Fastest of many short repeats of fn (ns per call).

    A shared machine adds time, never removes it, so the minimum over many
    short repeats (about 2 ms each, up to 200 of them within ``budget`` seconds)
    is the estimate: a few long repeats would each include someone else's load.
    """
    import timeit
    fn()
    number = 1
    while timeit.timeit(fn, number=number) < 0.002:
        number *= 2
    t1 = timeit.timeit(fn, number=number)
    reps = int(min(200, max(5, budget / max(t1, 1e-9))))
    return min(timeit.repeat(fn, number=number, repeat=reps)) / number * 1e9


def cost_model(n, D, m):
    """MACs, table reads and bytes per act step (K = 1) for each precision."""
    f32 = {
        "macs": n * D + D * m + 2 * D,
        "table_reads": 0,
        "transcendentals": 2 * D,                       # cos and sin by polynomial
        "model_bytes": 4 * (n * D + D + D * m + 2 * D + 2 * n),
        # the float act kernel writes s, cos P, sin P, mu, V (the trainer keeps them)
        "work_bytes": 4 * (n + 2 * D + m + 1),
    }
    from hdpg.q15.formats import LUT_SIZE
    try:
        from hdpg import _q15
        work = _q15.act_work_bytes(n, m)
    except ImportError:
        work = 8 * (m + 1) + 64 * 8
    i16 = {
        "macs": n * D + D * m + 2 * D,
        "table_reads": 4 * D,                           # 2 entries each for cos and sin
        "transcendentals": 0,
        "model_bytes": 2 * n * D + 2 * D + 2 * D * m + 4 * D + m + 16 * n + 8 + 12
                       + 2 * (LUT_SIZE + 1),
        "work_bytes": work + 2 * n + 4 * (m + 1),       # acc + stack blocks + s_q + outputs
        "accumulators": {"phase": "uint32 (mod 2^32)", "actor": "int64", "critic": "int64"},
    }
    return {"float32": f32, "int16": i16}


def run_bench(precision, D, n, m, N, threads, seed=0):
    import numpy as np
    from hdpg.q15 import formats, golden as q
    from hdpg.q15.policy import QuantizedPolicy
    from hdpg.q15.synthetic import random_model

    mdl = random_model(n=n, D=D, m=m, seed=seed)
    rng = np.random.default_rng(seed + 1)
    obs = mdl["obs_mean"] + rng.standard_normal((N, n)) * np.sqrt(mdl["obs_var"]) * 2
    out = {"config": {"dim": D, "obs_dim": n, "act_dim": m, "batch": N, "threads": threads,
                      "seed": seed}}
    H, B, C = mdl["H"], mdl["B"], mdl["C"]
    Mre, Mim = mdl["M_re"], mdl["M_im"]
    mean32 = mdl["obs_mean"].astype(np.float32)
    inv32 = mdl["obs_inv_std"].astype(np.float32)
    S32 = np.clip((obs.astype(np.float32) - mean32) * inv32, -10, 10).astype(np.float32)
    try:
        from hdpg import kernels as K
        K.set_num_threads(threads)
        out["config"]["openmp"] = bool(K.has_openmp())
    except ImportError:
        K = None
    Cf = np.asfortranarray(C)
    res_f = {}
    if K is not None:
        cos_f, sin_f = K.encode(S32, H, B)
        mu_f = K.actor_mean(cos_f, Cf)
        V_f = K.critic_value(cos_f, sin_f, Mre, Mim)
    else:
        P = S32 @ H + B
        cos_f, sin_f = np.cos(P), np.sin(P)
        mu_f, V_f = cos_f @ C, (cos_f @ Mre + sin_f @ Mim) / D
    if precision in ("float32", "both"):
        ker = {}
        if K is not None:
            P32 = K.project(S32, H, B).reshape(-1)
            ker["project"] = _best_ns(lambda: K.project(S32, H, B)) / N
            ker["sincos"] = _best_ns(lambda: K.sincos(P32)) / N
            ker["encode"] = _best_ns(lambda: K.encode(S32, H, B)) / N
            ker["actor_mean"] = _best_ns(lambda: K.actor_mean(cos_f, Cf)) / N
            ker["critic_value"] = _best_ns(lambda: K.critic_value(cos_f, sin_f, Mre, Mim)) / N
            o1 = np.ascontiguousarray(obs[:1])
            bufs = (np.empty((1, n), np.float32), np.empty((1, D), np.float32),
                    np.empty((1, D), np.float32), np.empty((1, m), np.float32),
                    np.empty(1, np.float32))
            act_ns = _best_ns(lambda: K.act(o1, mean32, inv32, 10.0, H, B, Cf, Mre, Mim, *bufs))
            impl = "C (hdpg.kernels)"
        else:
            ker["encode"] = _best_ns(lambda: (np.cos(S32 @ H + B), np.sin(S32 @ H + B))) / N
            o1 = obs[:1]

            def act_np():
                s = np.clip((o1.astype(np.float32) - mean32) * inv32, -10, 10)
                p = s @ H + B
                c, si = np.cos(p), np.sin(p)
                return c @ C, (c @ Mre + si @ Mim) / D
            act_ns = _best_ns(act_np)
            impl = "NumPy (hdpg.kernels not built)"
        res_f = {"impl": impl, "kernels_ns_per_sample": ker, "act_us": act_ns / 1e3}
        out["float32"] = res_f
    p = QuantizedPolicy.from_float(H, B, C, Mre, Mim, mdl["obs_mean"], mdl["obs_inv_std"],
                                   10.0)
    S_q = q.quantize_obs(obs, p.obs_mean, p.obs_inv_std, p.obs_clip, p.s_frac)
    try:
        from hdpg import _q15 as Q
    except ImportError:
        Q = None
    if Q is not None:
        c_q, s_q = Q.encode(S_q, p.H_q, p.B_q, p.phase_shift)
        mu_q = Q.actor_mean(c_q, p.Ct_q, p.c_frac)
        V_q = Q.critic_value(c_q, s_q, p.M_re_q, p.M_im_q, p.m_frac)
    else:
        c_q, s_q = q.encode(S_q, p.H_q, p.B_q, p.phase_shift)
        mu_q = q.actor_mean(c_q, p.Ct_q, p.c_frac)
        V_q = q.critic_value(c_q, s_q, p.M_re_q, p.M_im_q, p.m_frac)
    if precision in ("int16", "both"):
        ker = {}
        if Q is not None:
            th = Q.project(S_q, p.H_q, p.B_q, p.phase_shift)
            ker["project"] = _best_ns(lambda: Q.project(S_q, p.H_q, p.B_q, p.phase_shift)) / N
            ker["sincos"] = _best_ns(lambda: Q.sincos(th)) / N
            ker["encode"] = _best_ns(lambda: Q.encode(S_q, p.H_q, p.B_q, p.phase_shift)) / N
            ker["actor_mean"] = _best_ns(lambda: Q.actor_mean(c_q, p.Ct_q, p.c_frac)) / N
            ker["critic_value"] = _best_ns(
                lambda: Q.critic_value(c_q, s_q, p.M_re_q, p.M_im_q, p.m_frac)) / N
            model = Q.Q15Model(**p.fields())
            o1 = np.ascontiguousarray(obs[:1])
            bufs = (np.empty((1, m), np.int32), np.empty(1, np.int32), np.empty((1, n), np.int16))
            act_ns = _best_ns(lambda: model.act(o1, *bufs))
            impl = "C (hdpg._q15)"
        else:
            o1 = obs[:1]
            act_ns = _best_ns(lambda: q.golden_act(o1, **p.fields()))
            impl = "NumPy golden model (hdpg._q15 not built)"
        out["int16"] = {"impl": impl, "kernels_ns_per_sample": ker, "act_us": act_ns / 1e3,
                        "formats": {"s_frac": p.s_frac, "h_frac": p.h_frac,
                                    "phase_shift": p.phase_shift, "c_frac": p.c_frac.tolist(),
                                    "m_frac": p.m_frac, "lut_entries": formats.LUT_SIZE,
                                    "out_frac": formats.OUT_FRAC}}
    # accuracy: int16 (dequantised) against float32, and the table alone
    c16, s16 = c_q / 32768.0, s_q / 32768.0
    mu16, V16 = formats.dequantize_out(mu_q), formats.dequantize_out(V_q)

    def err(a, b):
        e = np.asarray(a, np.float64) - np.asarray(b, np.float64)
        return {"max": float(np.abs(e).max()), "rms": float(np.sqrt(np.mean(e ** 2)))}
    th = q.project(S_q, p.H_q, p.B_q, p.phase_shift)
    ct, st = q.sincos(th)
    ang = 2 * np.pi * th.astype(np.float64) / 2.0 ** 32
    lsb = max(np.abs(ct - 32768 * np.cos(ang)).max(), np.abs(st - 32768 * np.sin(ang)).max())
    out["accuracy"] = {"cos": err(c16, cos_f), "sin": err(s16, sin_f),
                       "action_mean": err(mu16, mu_f), "value": err(V16, V_f),
                       "action_mean_scale_rms": float(np.sqrt(np.mean(np.square(mu_f)))),
                       "value_scale_rms": float(np.sqrt(np.mean(np.square(V_f)))),
                       "table_max_error_lsb": float(lsb)}
    out["cost_model"] = cost_model(n, D, m)
    if "float32" in out and "int16" in out:
        out["speedup_int16_vs_float32"] = out["float32"]["act_us"] / out["int16"]["act_us"]
    return out


def _table(r):
    lines = [f"hdpg bench  D={r['config']['dim']} n={r['config']['obs_dim']} "
             f"m={r['config']['act_dim']} batch={r['config']['batch']} "
             f"threads={r['config']['threads']}"]
    precs = [p for p in ("float32", "int16") if p in r]
    names = sorted({k for p in precs for k in r[p]["kernels_ns_per_sample"]})
    lines.append("")
    lines.append(f"{'kernel (ns/sample)':<22}" + "".join(f"{p:>12}" for p in precs))
    for k in names:
        lines.append(f"{k:<22}" + "".join(
            f"{r[p]['kernels_ns_per_sample'].get(k, float('nan')):>12.1f}" for p in precs))
    lines.append(f"{'act, K=1 (us)':<22}" + "".join(f"{r[p]['act_us']:>12.2f}" for p in precs))
    if "speedup_int16_vs_float32" in r:
        lines.append(f"speedup int16 vs float32 (act): {r['speedup_int16_vs_float32']:.2f}x")
    a = r["accuracy"]
    lines.append("")
    lines.append("int16 vs float32        max err      rms err")
    for k in ("cos", "sin", "action_mean", "value"):
        lines.append(f"{k:<20}{a[k]['max']:>12.3g}{a[k]['rms']:>13.3g}")
    lines.append(f"(rms of float32 action mean {a['action_mean_scale_rms']:.3g}, "
                 f"value {a['value_scale_rms']:.3g}; table alone: "
                 f"{a['table_max_error_lsb']:.2f} LSB max)")
    lines.append("")
    cm = r["cost_model"]
    lines.append(f"{'cost per step':<22}{'float32':>12}{'int16':>12}")
    for k in ("macs", "table_reads", "transcendentals", "model_bytes", "work_bytes"):
        lines.append(f"{k:<22}{cm['float32'][k]:>12}{cm['int16'][k]:>12}")
    return "\n".join(lines)


@click.command("bench")
@click.option("--precision", type=click.Choice(["float32", "int16", "both"]), default="both",
              show_default=True, help="Which path to time.")
@click.option("--dim", "D", type=click.IntRange(1, 1 << 20), default=1500, show_default=True,
              help="Hypervector dimension D.")
@click.option("--obs-dim", "n", type=click.IntRange(1, 4096), default=17, show_default=True,
              help="Observation size n.")
@click.option("--act-dim", "m", type=click.IntRange(1, 256), default=6, show_default=True,
              help="Action size m.")
@click.option("--batch", "N", type=click.IntRange(1, 1 << 20), default=1000, show_default=True,
              help="Samples per batch-kernel call.")
@click.option("--threads", type=click.IntRange(1, 256), default=1, show_default=True,
              help="OpenMP threads for the batch kernels.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the random model.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def bench(precision, D, n, m, N, threads, seed, as_json):
    """Time each kernel (ns/sample) and the single-step act path in float32 and int16,
    measure int16 against float32 on a random model that resembles a trained one
    (H ~ N(0, 1/9), |mu| ~ 0.35, |V| ~ 100), and print a static cost model per step.

    \b
    Examples:
      hdpg bench
      hdpg bench --precision int16 --dim 1000 --json
      hdpg bench --batch 3000 --threads 2
    """
    if D * N > 50_000_000:
        raise click.BadParameter("dim x batch too large for a quick benchmark (> 5e7)",
                                 param_hint="--batch")
    r = run_bench(precision, D, n, m, N, threads, seed)
    click.echo(json.dumps(r) if as_json else _table(r))
