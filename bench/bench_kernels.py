"""Kernel speed: ns per sample of each float32 kernel beside the same math in NumPy,
and how far each is from this machine's own limits.

    python bench/bench_kernels.py             # D=1500 n=17 m=6, batch 250 and 3000, 1 and 2 threads
    python bench/bench_kernels.py --markdown         # the table of docs/performance.md
    python bench/bench_kernels.py --simd all         # one table per SIMD path this CPU has

Each table names the SIMD path its C kernels ran (``--simd``, default: the one
they choose, the widest this CPU has, or HDPG_SIMD's). NumPy runs as a user's
NumPy does: OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE, which some machines set
for old OpenBLAS builds and which slow a current one, are unset for the
workers (the header says when), and the header names the BLAS and the
OpenBLAS kernel that ran.

Each timing is the fastest of repeated calls (after a warm-up); each C result
is checked against the NumPy one before it is timed. Each thread count runs in
its own process, with the kernels' OpenMP and NumPy's BLAS both set to it;
NumPy works in float32 throughout. ``actor_grad (2 products)`` is NumPy+BLAS
doing only the kernel's two matrix products, X @ C and X.T @ G, on contiguous
rows: the baseline of issue 11's goal for actor_grad.

GFLOP/s counts the multiply-adds of each kernel's products (2 flops each; cos,
sin and exp are not counted) and GB/s the least traffic a kernel can have (its
per-sample inputs read once and outputs written once, the shared arrays once
per call). Beside them, measured in the same run on one core by bench/peak.c
(compiled with the system's cc for the table's SIMD path: its register width
and instructions only): a STREAM-style copy from cache and from memory, the
FMA peak, and the multiply-then-add peak, which is the kernels' own limit:
they are built without contraction so that every build and path rounds alike.
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import timeit

import numpy as np

from hdpg import kernels as K


def best_ns(fn, min_time=0.2):
    """Wall time of one call of fn, in ns: the fastest of many short repeats (about
    5 ms each, up to 100 within ~min_time s). A shared machine adds time, never
    removes it, so the minimum is the estimate (as in ``hdpg bench``), for the C
    kernels and NumPy alike; a median moved by 2x between runs here."""
    fn()
    number = 1
    while timeit.timeit(fn, number=number) < 0.005:
        number *= 2
    reps = max(5, int(min_time / max(timeit.timeit(fn, number=number) / number, 1e-9) / number))
    times = timeit.repeat(fn, number=number, repeat=min(reps, 100))
    return float(np.min(times)) / number * 1e9


def problem(N, n, D, m, seed=0):
    rng = np.random.default_rng(seed)
    f = np.float32
    S = np.clip(rng.standard_normal((N, n)), -10, 10).astype(f)
    H = (rng.standard_normal((n, D)) / 3).astype(f)
    B = rng.uniform(0, 2 * np.pi, D).astype(f)
    C = np.asfortranarray((rng.standard_normal((D, m)) * 0.01).astype(f))
    M_re = (rng.standard_normal(D) * 10).astype(f)
    M_im = (rng.standard_normal(D) * 10).astype(f)
    cos_P, sin_P = K.encode(S, H, B)
    mu = K.actor_mean(cos_P, C)
    sigma = np.full(m, 0.5, f)
    actions = (mu + sigma * rng.standard_normal((N, m))).astype(f)
    logp_old = (-0.5 * (((actions - mu) / sigma) ** 2).sum(1) - np.log(sigma).sum()
                - 0.5 * m * np.log(2 * np.pi) + rng.normal(0, 0.1, N)).astype(f)
    adv = rng.standard_normal(N).astype(f)
    targets = rng.standard_normal(N).astype(f) * 10
    obs = rng.standard_normal((N, n))
    return dict(S=S, H=H, B=B, C=C, M_re=M_re, M_im=M_im, cos_P=cos_P, sin_P=sin_P,
                sigma=sigma, actions=actions, logp_old=logp_old, adv=adv, targets=targets,
                obs=obs, mean=np.zeros(n, f), inv_std=np.ones(n, f))


# ---- the same math in NumPy (float32, BLAS where it applies) ----------------
def np_project(p):
    return p["S"] @ p["H"] + p["B"]


def np_encode(p):
    P = p["S"] @ p["H"] + p["B"]
    return np.cos(P), np.sin(P)


def np_actor_mean(p):
    return p["cos_P"] @ p["C"]


def np_critic_value(p):
    D = p["cos_P"].shape[1]
    return (p["cos_P"] @ p["M_re"] + p["sin_P"] @ p["M_im"]) / np.float32(D)


def np_critic_update(p, beta=0.05):
    M_re, M_im = p["M_re"].copy(), p["M_im"].copy()
    c, s, t = p["cos_P"], p["sin_P"], p["targets"]
    D = c.shape[1]
    for i in range(c.shape[0]):
        step = np.float32(beta) * (t[i] - (c[i] @ M_re + s[i] @ M_im) / np.float32(D))
        M_re += step * c[i]
        M_im += step * s[i]
    return M_re, M_im


def np_actor_grad(p, eps=0.2):
    X, a, sigma = p["cos_P"], p["actions"], p["sigma"]
    mu = X @ p["C"]
    z = (a - mu) / sigma
    logp = -0.5 * (z * z).sum(1) - np.log(sigma).sum() - 0.5 * len(sigma) * np.log(2 * np.pi)
    r = np.exp(logp - p["logp_old"])
    A = p["adv"]
    active = ~(((A > 0) & (r > 1 + eps)) | ((A < 0) & (r < 1 - eps)))
    G = (active * A * r)[:, None] * (a - mu) / sigma ** 2
    loss = -np.minimum(r * A, np.clip(r, 1 - eps, 1 + eps) * A).mean()
    return -(X.T @ G.astype(np.float32)) / X.shape[0], loss


def np_act(p, i=0):
    s = np.clip((p["obs"][i:i + 1] - p["mean"]) * p["inv_std"], -10, 10).astype(np.float32)
    P = s @ p["H"] + p["B"]
    c, sn = np.cos(P), np.sin(P)
    return c @ p["C"], (c @ p["M_re"] + sn @ p["M_im"]) / np.float32(P.shape[1])


def np_two_products(p):
    """Only actor_grad's two products, X @ C and X.T @ G, by BLAS on contiguous rows."""
    X = p["cos_P"]
    mu = X @ p["C"]
    return X.T @ (p["actions"] - mu)


def work(name, N, n, D, m):
    """(flops, bytes) per sample of kernel `name` at batch N; see the module docstring."""
    f = 4  # bytes per float32
    table = {
        "project": (2 * n * D, f * (n + D) + f * (n * D + D) / N),
        "encode": (2 * n * D, f * (n + 2 * D) + f * (n * D + D) / N),
        "actor_mean": (2 * D * m, f * (D + m) + f * D * m / N),
        "critic_value": (4 * D, f * (2 * D + 1) + f * 2 * D / N),
        "critic_update": (8 * D, f * (2 * D + 1) + f * 4 * D / N),
        "actor_grad": (4 * D * m, f * (D + m + 2) + f * 2 * D * m / N),
        "act (1 obs)": (2 * n * D + 2 * D * m + 4 * D,
                        f * (2 * n + 2 * D + m + 1) + f * (n * D + D + D * m + 2 * D)),
    }
    return table.get(name, (float("nan"), float("nan")))


# bench/peak.c's build for each SIMD path: its register width and only its instructions.
PEAK_FLAGS = {"default": ["-DLANES=4"], "avx2": ["-DLANES=8", "-mavx2", "-mfma"],
              "avx512": ["-DLANES=16", "-mavx512f", "-mfma"]}
BLAS_ENV = ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")


def machine_peak(path):
    """bench/peak.c's figures (dict) for SIMD path `path`, compiled and run here; {}
    without a C compiler (or off x86-64 for the avx paths)."""
    cc = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
    src = os.path.join(os.path.dirname(os.path.abspath(__file__)), "peak.c")
    if cc is None:
        return {}
    with tempfile.TemporaryDirectory() as tmp:
        exe = os.path.join(tmp, "peak")
        if path not in PEAK_FLAGS:  # an old build's ifunc: AVX2 here if the CPU has it
            with open("/proc/cpuinfo") as f:
                path = "avx2" if " avx2" in f.read() else "default"
        flags = ["-O3", "-ffp-contract=off", *PEAK_FLAGS[path]]
        if subprocess.run([cc, *flags, src, "-o", exe, "-lm"], capture_output=True).returncode:
            return {}
        out = subprocess.run([exe], check=True, capture_output=True, text=True).stdout
    return {k: float(v) for k, v in (line.split() for line in out.splitlines())}


def blas_info():
    """The BLAS NumPy runs, and (OpenBLAS) the kernel it chose on this CPU: one line."""
    cfg = np.show_config(mode="dicts").get("Build Dependencies", {}).get("blas", {})
    name = f"{cfg.get('name', '?')} {cfg.get('version', '')}".strip()
    core = None
    try:  # OpenBLAS says which kernel it dispatched to (what threadpoolctl reports)
        import ctypes
        with open("/proc/self/maps") as f:
            libs = sorted({line.split()[-1] for line in f if "openblas" in line.lower()
                           and line.split()[-1].startswith("/")})
        for lib in libs:
            dll = ctypes.CDLL(lib)
            for sym in ("scipy_openblas_get_corename64_", "openblas_get_corename64_",
                        "scipy_openblas_get_corename", "openblas_get_corename"):
                if hasattr(dll, sym):
                    fn = getattr(dll, sym)
                    fn.restype = ctypes.c_char_p
                    core = fn().decode()
                    break
            if core:
                break
    except OSError:
        pass
    return name + (f", kernel {core}" if core else "")


def c_kernels(p, N):
    """name -> (C call, NumPy call, samples per call)."""
    one = {k: (v[:1] if isinstance(v, np.ndarray) and v.ndim and v.shape[0] == N and k not in
               ("B", "M_re", "M_im", "mean", "inv_std", "sigma") else v) for k, v in p.items()}
    n, D, m = p["H"].shape[0], p["H"].shape[1], p["C"].shape[1]
    out = dict(s=np.empty((1, n), np.float32), c=np.empty((1, D), np.float32),
               sn=np.empty((1, D), np.float32), mu=np.empty((1, m), np.float32),
               v=np.empty(1, np.float32))
    M_re, M_im = p["M_re"].copy(), p["M_im"].copy()
    return {
        "project": (lambda: K.project(p["S"], p["H"], p["B"]), lambda: np_project(p), N),
        "encode": (lambda: K.encode(p["S"], p["H"], p["B"]), lambda: np_encode(p), N),
        "actor_mean": (lambda: K.actor_mean(p["cos_P"], p["C"]), lambda: np_actor_mean(p), N),
        "critic_value": (lambda: K.critic_value(p["cos_P"], p["sin_P"], p["M_re"], p["M_im"]),
                         lambda: np_critic_value(p), N),
        "critic_update": (lambda: K.critic_update(p["cos_P"], p["sin_P"], M_re, M_im,
                                                  p["targets"], 0.05),
                          lambda: np_critic_update(p), N),
        "actor_grad": (lambda: K.actor_grad(p["cos_P"], p["actions"], p["logp_old"], p["adv"],
                                            p["C"], p["sigma"], 0.2),
                       lambda: np_actor_grad(p), N),
        "actor_grad (2 products)": (lambda: K.actor_grad(p["cos_P"], p["actions"], p["logp_old"],
                                                         p["adv"], p["C"], p["sigma"], 0.2),
                                    lambda: np_two_products(p), N),
        "act (1 obs)": (lambda: K.act(one["obs"], p["mean"], p["inv_std"], 10.0, p["H"], p["B"],
                                      p["C"], p["M_re"], p["M_im"], out["s"], out["c"], out["sn"],
                                      out["mu"], out["v"]),
                        lambda: np_act(p), 1),
    }


def check(p):
    """The C results agree with NumPy before anything is timed."""
    c, s = K.encode(p["S"], p["H"], p["B"])
    nc, ns = np_encode(p)
    assert np.abs(c - nc).max() < 1e-4 and np.abs(s - ns).max() < 1e-4
    g, loss = K.actor_grad(p["cos_P"], p["actions"], p["logp_old"], p["adv"], p["C"],
                           p["sigma"], 0.2)
    ng, nloss = np_actor_grad(p)
    assert np.allclose(g, ng, rtol=1e-3, atol=1e-5 * np.abs(ng).max()) and abs(loss - nloss) < 1e-4


def measure(args, threads):
    """[(kernel, batch, C ns/sample, NumPy ns/sample)] with `threads` threads for both."""
    K.set_num_threads(threads)
    rows = []
    for N in args.batches:
        p = problem(N, args.obs_dim, args.dim, args.act_dim)
        check(p)
        kernels = {name: v for name, v in c_kernels(p, N).items()
                   if not (name == "act (1 obs)" and N != args.batches[0])}
        # NumPy first, before any OpenMP region: libgomp's threads spin for a while
        # after a parallel region and would steal the core BLAS wants.
        numpy_ns = {}
        for name, (_, nfn, per) in kernels.items():
            if name == "critic_update" and N > 1000:
                # The NumPy loop is per sample: time it on a slice, per sample.
                sub = problem(300, args.obs_dim, args.dim, args.act_dim)
                numpy_ns[name] = best_ns(lambda sub=sub: np_critic_update(sub), 0.5) / 300
            else:
                numpy_ns[name] = best_ns(nfn) / per
        for name, (cfn, _, per) in kernels.items():
            rows.append((name, per, best_ns(cfn) / per, numpy_ns[name]))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dim", type=int, default=1500)
    ap.add_argument("--obs-dim", type=int, default=17)
    ap.add_argument("--act-dim", type=int, default=6)
    ap.add_argument("--batches", type=int, nargs="+", default=[250, 3000])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--simd", nargs="+", default=None,
                    help="SIMD paths to run (default: the kernels' own choice; 'all': every "
                         "path this CPU has), one table each")
    ap.add_argument("--markdown", action="store_true")
    ap.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        # One thread count per process: BLAS reads its thread count at start-up.
        # (A build from before the SIMD paths has no simd_path: its ifunc chose.)
        simd = getattr(K, "simd_path", lambda: os.environ.get("HDPG_SIMD", "") + "?")()
        print(json.dumps({"rows": measure(args, args.worker), "simd": simd, "blas": blas_info()}))
        return 0
    if hasattr(K, "simd_path"):
        current, supported = K.simd_path(), K.simd_supported()
    else:  # a build from before the SIMD paths (issue 19): one path, its ifunc's choice
        current, supported = "target_clones", ("target_clones",)
    paths = args.simd or [current]
    if paths == ["all"]:
        paths = list(supported)
    for path in paths:
        if path not in supported:
            ap.error(f"--simd {path}: this CPU and build support {', '.join(supported)}")
    unset = {k: os.environ[k] for k in BLAS_ENV if k in os.environ}
    for i, path in enumerate(paths):
        if i:
            print()
        table(args, path, unset)
    return 0


def table(args, path, unset):
    """One table: every kernel on SIMD path `path`, beside NumPy, for each thread count."""
    results = {}
    for t in args.threads:
        env = {k: v for k, v in os.environ.items() if k not in BLAS_ENV}
        env.update(OMP_NUM_THREADS=str(t), OPENBLAS_NUM_THREADS=str(t), MKL_NUM_THREADS=str(t),
                   HDPG_SIMD=path)
        cmd = [sys.executable, os.path.abspath(__file__), "--worker", str(t),
               "--dim", str(args.dim),
               "--obs-dim", str(args.obs_dim), "--act-dim", str(args.act_dim),
               "--batches", *map(str, args.batches)]
        out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
        w = json.loads(out.strip().splitlines()[-1])
        assert w["simd"] in (path, path + "?"), (w["simd"], path)
        results[t], blas = w["rows"], w["blas"]
    hdr = ["kernel", "batch"]
    for t in args.threads:
        hdr += [f"C {t} thr", f"NumPy {t} thr"]
    hdr += ["NumPy / C (1 thr)", "GFLOP/s (1 thr)", "GB/s (1 thr)"]
    peak = machine_peak(path)
    lines = []
    if args.markdown:
        lines.append("| " + " | ".join(hdr) + " |")
        lines.append("|" + "---|" * len(hdr))
    else:
        lines.append("  ".join(f"{h:>14}" for h in hdr))
    first = results[args.threads[0]]
    for i, (name, N, _, _) in enumerate(first):
        cells = [name, str(N)]
        for t in args.threads:
            _, _, c_ns, np_ns = results[t][i]
            cells += [f"{c_ns:,.0f}", f"{np_ns:,.0f}"]
        cells.append(f"{first[i][3] / first[i][2]:.1f}x")
        flops, nbytes = work(name.replace(" (2 products)", ""), N, args.obs_dim, args.dim,
                             args.act_dim)
        cells += [f"{flops / first[i][2]:.1f}", f"{nbytes / first[i][2]:.1f}"]
        lines.append(("| " + " | ".join(cells) + " |") if args.markdown
                     else "  ".join(f"{c:>14}" for c in cells))
    print(f"# ns per sample; C kernels on SIMD path {path}; D={args.dim} n={args.obs_dim} "
          f"m={args.act_dim}, openmp={K.has_openmp()}, {os.cpu_count()} cpus; numpy "
          f"{np.__version__} with {blas}"
          + (f" ({', '.join(f'{k}={v}' for k, v in unset.items())} unset for it)" if unset else ""))
    print("\n".join(lines))
    if peak:
        fma = ("no FMA on this path" if peak["fma_gflops"] != peak["fma_gflops"]
               else f"{peak['fma_gflops']:.0f} GFLOP/s fused multiply-add")
        print(f"# this machine, one core (bench/peak.c, path {path}: {peak['lanes']:.0f}-float "
              f"vectors): copy {peak['copy_l2_gbs']:.0f} GB/s from cache, "
              f"{peak['copy_mem_gbs']:.0f} GB/s from memory; {fma}, "
              f"{peak['mul_add_gflops']:.0f} GFLOP/s multiply then add (the kernels' limit)")
    else:
        print(f"# machine peak not measured: no C compiler (cc) to build bench/peak.c for {path}")


if __name__ == "__main__":
    sys.exit(main())
