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
    from hdpg import _q15
    from hdpg.q15.formats import LUT_SIZE
    work = _q15.act_work_bytes(n, m)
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


def _time_float32(model, S32, obs, out_ref):
    """ns per sample of each float32 kernel, and µs of one act call (K = 1)."""
    import numpy as np
    from hdpg import kernels as K
    H, B, Cf, Mre, Mim, mean32, inv32 = model
    cos_f, sin_f = out_ref[:2]
    N, n, D, m = S32.shape[0], S32.shape[1], H.shape[1], Cf.shape[1]
    P32 = K.project(S32, H, B).reshape(-1)
    ker = {"project": _best_ns(lambda: K.project(S32, H, B)) / N,
           "sincos": _best_ns(lambda: K.sincos(P32)) / N,
           "encode": _best_ns(lambda: K.encode(S32, H, B)) / N,
           "actor_mean": _best_ns(lambda: K.actor_mean(cos_f, Cf)) / N,
           "critic_value": _best_ns(lambda: K.critic_value(cos_f, sin_f, Mre, Mim)) / N}
    o1 = np.ascontiguousarray(obs[:1])
    bufs = (np.empty((1, n), np.float32), np.empty((1, D), np.float32),
            np.empty((1, D), np.float32), np.empty((1, m), np.float32), np.empty(1, np.float32))
    act_ns = _best_ns(lambda: K.act(o1, mean32, inv32, 10.0, H, B, Cf, Mre, Mim, *bufs))
    return {"impl": "C (hdpg.kernels)", "kernels_ns_per_sample": ker, "act_us": act_ns / 1e3}


def _time_int16(p, S_q, obs, c_q, s_q):
    """ns per sample of each int16 kernel, µs of one act call, and the formats."""
    import numpy as np
    from hdpg import _q15 as Q
    from hdpg.q15 import formats
    N, n, m = S_q.shape[0], S_q.shape[1], p.Ct_q.shape[0]
    th = Q.project(S_q, p.H_q, p.B_q, p.phase_shift)
    ker = {"project": _best_ns(lambda: Q.project(S_q, p.H_q, p.B_q, p.phase_shift)) / N,
           "sincos": _best_ns(lambda: Q.sincos(th)) / N,
           "encode": _best_ns(lambda: Q.encode(S_q, p.H_q, p.B_q, p.phase_shift)) / N,
           "actor_mean": _best_ns(lambda: Q.actor_mean(c_q, p.Ct_q, p.c_frac)) / N,
           "critic_value": _best_ns(
               lambda: Q.critic_value(c_q, s_q, p.M_re_q, p.M_im_q, p.m_frac)) / N}
    model = Q.Q15Model(**p.fields())
    o1 = np.ascontiguousarray(obs[:1])
    bufs = (np.empty((1, m), np.int32), np.empty(1, np.int32), np.empty((1, n), np.int16))
    act_ns = _best_ns(lambda: model.act(o1, *bufs))
    return {"impl": "C (hdpg._q15)", "kernels_ns_per_sample": ker, "act_us": act_ns / 1e3,
            "formats": {"s_frac": p.s_frac, "h_frac": p.h_frac, "phase_shift": p.phase_shift,
                        "c_frac": p.c_frac.tolist(), "m_frac": p.m_frac,
                        "lut_entries": formats.LUT_SIZE, "out_frac": formats.OUT_FRAC}}


def _accuracy(p, S_q, out_q, out_f):
    """int16 (dequantised) against float32 on the same batch, and the table alone."""
    import numpy as np
    from hdpg.q15 import formats, golden as q
    c_q, s_q, mu_q, V_q = out_q
    cos_f, sin_f, mu_f, V_f = out_f

    def err(a, b):
        e = np.asarray(a, np.float64) - np.asarray(b, np.float64)
        return {"max": float(np.abs(e).max()), "rms": float(np.sqrt(np.mean(e ** 2)))}
    th = q.project(S_q, p.H_q, p.B_q, p.phase_shift)
    ct, st = q.sincos(th)
    ang = 2 * np.pi * th.astype(np.float64) / 2.0 ** 32
    lsb = max(np.abs(ct - 32768 * np.cos(ang)).max(), np.abs(st - 32768 * np.sin(ang)).max())
    return {"cos": err(c_q / 32768.0, cos_f), "sin": err(s_q / 32768.0, sin_f),
            "action_mean": err(formats.dequantize_out(mu_q), mu_f),
            "value": err(formats.dequantize_out(V_q), V_f),
            "action_mean_scale_rms": float(np.sqrt(np.mean(np.square(mu_f)))),
            "value_scale_rms": float(np.sqrt(np.mean(np.square(V_f)))),
            "table_max_error_lsb": float(lsb)}


def run_bench(precision, D, n, m, N, threads, seed=0):
    """Kernel timings, act latency, int16 accuracy and the cost model, as one dict."""
    import numpy as np
    from hdpg import _q15 as Q, kernels as K
    from hdpg.q15 import golden as q
    from hdpg.q15.policy import QuantizedPolicy
    from hdpg.q15.synthetic import random_model

    K.set_num_threads(threads)
    mdl = random_model(n=n, D=D, m=m, seed=seed)
    rng = np.random.default_rng(seed + 1)
    obs = mdl["obs_mean"] + rng.standard_normal((N, n)) * np.sqrt(mdl["obs_var"]) * 2
    out = {"config": {"dim": D, "obs_dim": n, "act_dim": m, "batch": N, "threads": threads,
                      "seed": seed, "openmp": bool(K.has_openmp()), "simd_path": K.simd_path(),
                      "int16_simd": "avx2" if Q.simd_level() == Q.SIMD_AVX2 else "portable"}}
    H, B, Cf, Mre, Mim = mdl["H"], mdl["B"], np.asfortranarray(mdl["C"]), mdl["M_re"], mdl["M_im"]
    mean32 = mdl["obs_mean"].astype(np.float32)
    inv32 = mdl["obs_inv_std"].astype(np.float32)
    S32 = np.clip((obs.astype(np.float32) - mean32) * inv32, -10, 10).astype(np.float32)
    cos_f, sin_f = K.encode(S32, H, B)
    out_f = (cos_f, sin_f, K.actor_mean(cos_f, Cf), K.critic_value(cos_f, sin_f, Mre, Mim))
    if precision in ("float32", "both"):
        out["float32"] = _time_float32((H, B, Cf, Mre, Mim, mean32, inv32), S32, obs, out_f)
    p = QuantizedPolicy.from_float(H, B, mdl["C"], Mre, Mim, mdl["obs_mean"],
                                   mdl["obs_inv_std"], 10.0)
    S_q = q.quantize_obs(obs, p.obs_mean, p.obs_inv_std, p.obs_clip, p.s_frac)
    c_q, s_q = Q.encode(S_q, p.H_q, p.B_q, p.phase_shift)
    out_q = (c_q, s_q, Q.actor_mean(c_q, p.Ct_q, p.c_frac),
             Q.critic_value(c_q, s_q, p.M_re_q, p.M_im_q, p.m_frac))
    if precision in ("int16", "both"):
        out["int16"] = _time_int16(p, S_q, obs, c_q, s_q)
    out["accuracy"] = _accuracy(p, S_q, out_q, out_f)
    out["cost_model"] = cost_model(n, D, m)
    if "float32" in out and "int16" in out:
        out["speedup_int16_vs_float32"] = out["float32"]["act_us"] / out["int16"]["act_us"]
    return out


def _table(r):
    lines = [f"hdpg bench  D={r['config']['dim']} n={r['config']['obs_dim']} "
             f"m={r['config']['act_dim']} batch={r['config']['batch']} "
             f"threads={r['config']['threads']} simd={r['config']['simd_path']} "
             f"(int16: {r['config']['int16_simd']})"]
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
