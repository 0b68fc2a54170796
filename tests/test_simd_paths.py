"""The SIMD paths of the float32 kernels (csrc/hdpg.h, "SIMD paths"): every path
this CPU supports gives the same bits as the default path, for every kernel, on
shapes that exercise each register block width, the partial lane block, the
chunking of D and of the samples, minibatch rows and an all-clipped batch; the
int16 kernels follow the path; a path the CPU cannot run is refused with a clear
error (HDPG_SIMD at import included), never an illegal instruction. The path
that ran is written into the test log."""
import os
import subprocess
import tempfile
import sys

import numpy as np
import pytest

import kernel_reference as ref
from hdpg import _q15 as q15
from hdpg import kernels as K

F32 = np.float32
SUPPORTED = K.simd_supported()
# (N, n, D, m): one sample; m = 1..17 (every block width of every path, and a
# remainder); D below one lane block, not a multiple of 16, over several
# chunks of C (512 columns); N over the mean's 16-sample and the gradient's
# 32-sample passes.
SHAPES = [(1, 3, 5, 1), (3, 5, 16, 2), (17, 7, 33, 3), (40, 17, 1500, 6), (33, 9, 531, 7),
          (65, 4, 1040, 8), (20, 6, 100, 9), (9, 11, 257, 13), (12, 3, 48, 17)]


@pytest.fixture(scope="module", autouse=True)
def log_path(request):
    """Names the path the rest of the suite runs, in the test log."""
    tr = request.config.pluginmanager.get_plugin("terminalreporter")
    cm = request.config.pluginmanager.get_plugin("capturemanager")
    line = (f"hdpg SIMD path: {K.simd_path()} (this CPU and build support "
            f"{', '.join(SUPPORTED)}; HDPG_SIMD={os.environ.get('HDPG_SIMD', '')!r})")
    if tr is not None and cm is not None:
        with cm.global_and_fixture_disabled():  # past pytest's capture, into the log
            tr.write_line(line)
    start = K.simd_path()
    yield
    K.set_simd_path(start)


def problem(N, n, D, m, seed):
    rng = np.random.default_rng(seed)
    S = np.clip(rng.standard_normal((N, n)) * 2, -10, 10).astype(F32)
    H = (rng.standard_normal((n, D)) / 3).astype(F32)
    B = rng.uniform(0, 2 * np.pi, D).astype(F32)
    C = np.asfortranarray((rng.standard_normal((D, m)) * 0.05).astype(F32))
    M_re, M_im = (rng.standard_normal((2, D)) * 3).astype(F32)
    sigma = rng.uniform(0.2, 0.8, m).astype(F32)
    obs = rng.standard_normal((min(N, 3), n)) * 2
    return rng, S, H, B, C, M_re, M_im, sigma, obs


def outputs(shape, seed=0, clip_all=False):
    """Every float32 kernel's outputs on one problem, as a list of arrays."""
    N, n, D, m = shape
    rng, S, H, B, C, M_re, M_im, sigma, obs = problem(N, n, D, m, seed)
    out = [K.project(S, H, B)]
    c, s = K.encode(S, H, B)
    out += [c, s, *K.sincos(S.ravel() * 5)]
    mu = K.actor_mean(c, C)
    out += [mu, K.critic_value(c, s, M_re, M_im)]
    mr, mi = M_re.copy(), M_im.copy()
    rows = rng.integers(0, N, size=max(1, 2 * N // 3)).astype(np.int64)
    K.critic_update(c, s, mr, mi, out[-1] * 1.5, 0.1)
    K.critic_update(c, s, mr, mi, out[-1], 0.3, rows=rows)
    out += [mr, mi]
    a = (mu + sigma * rng.standard_normal((N, m))).astype(F32)
    lp = (-0.5 * (((a - mu) / sigma) ** 2).sum(1) - np.log(sigma).sum()
          - 0.5 * m * np.log(2 * np.pi) + rng.normal(0, 0.3, N)).astype(F32)
    adv = rng.standard_normal(N).astype(F32)
    if clip_all:  # every ratio far outside the clip range, on the side that clips
        lp = (lp - 5 * np.sign(adv)).astype(F32)
    for r in (None, rows):
        T = N if r is None else len(r)
        lpo, gls = np.empty(T, F32), np.empty(m, F32)
        g, loss = K.actor_grad(c, a, lp, adv, C, sigma, 0.2, logp_out=lpo,
                               grad_log_sigma_out=gls, rows=r)
        out += [g, np.float64(loss), lpo, gls]
    bufs = [np.empty((len(obs), n), F32), np.empty((len(obs), D), F32),
            np.empty((len(obs), D), F32), np.empty((len(obs), m), F32), np.empty(len(obs), F32)]
    K.act(obs, np.zeros(n, F32), np.full(n, 0.8, F32), 10.0, H, B, C, M_re, M_im, *bufs)
    return out + bufs


def same_bits(a, b):
    return len(a) == len(b) and all(
        x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
        for x, y in zip(map(np.asarray, a), map(np.asarray, b)))


def on_path(name, fn, *args, **kw):
    K.set_simd_path(name)
    try:
        return fn(*args, **kw)
    finally:
        K.set_simd_path(SUPPORTED[-1])


def test_the_paths_this_cpu_has():
    assert SUPPORTED[0] == "default" and set(SUPPORTED) <= set(K.SIMD_PATHS)
    assert K.simd_path() in SUPPORTED
    if os.environ.get("HDPG_SIMD"):
        assert K.simd_path() == os.environ["HDPG_SIMD"].strip().lower()
    else:  # the widest by default
        assert K.simd_path() == SUPPORTED[-1]


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: "N%d-n%d-D%d-m%d" % s)
def test_every_path_same_bits(shape):
    base = on_path("default", outputs, shape)
    # Not vacuous: the default path's results are the kernels' math.
    N, n, D, m = shape
    _, S, H, B, C, *_ = problem(N, n, D, m, 0)
    c = base[1]
    assert np.abs(base[0] - ref.project(S, H, B)).max() < 1e-4 * max(1.0, np.abs(S).max() * n)
    assert np.abs(base[5] - ref.actor_mean(c, C)).max() < 1e-5
    for name in SUPPORTED[1:]:
        assert same_bits(on_path(name, outputs, shape), base), name


def test_all_clipped_same_bits():
    for shape in [(40, 17, 1500, 6), (70, 5, 200, 3)]:
        base = on_path("default", outputs, shape, clip_all=True)
        g = base[9]
        assert not np.any(g)  # no sample contributes: a zero gradient
        for name in SUPPORTED[1:]:
            assert same_bits(on_path(name, outputs, shape, clip_all=True), base), name


def test_threads_same_bits_on_every_path():
    if not K.has_openmp():
        pytest.skip("built without OpenMP")
    shape = (300, 17, 1000, 6)
    before = K.get_num_threads()
    try:
        for name in SUPPORTED:
            K.set_num_threads(1)
            one = on_path(name, outputs, shape, seed=3)
            K.set_num_threads(2)
            assert same_bits(on_path(name, outputs, shape, seed=3), one), name
    finally:
        K.set_num_threads(before)


def test_int16_kernels_follow_the_path():
    rng = np.random.default_rng(1)
    X = rng.integers(-32767, 32768, size=(50, 300), dtype=np.int16)
    Ct = rng.integers(-32768, 32768, size=(6, 300), dtype=np.int16)
    c_frac = np.full(6, 12, np.int8)
    results = {}
    for name in SUPPORTED:
        K.set_simd_path(name)
        level = q15.simd_level()
        assert level == (q15.SIMD_NONE if name == "default" else q15.SIMD_AVX2) or \
            (level == q15.SIMD_NONE and not sys.platform.startswith("linux"))
        results[name] = q15.actor_mean(X, Ct, c_frac)
    K.set_simd_path(SUPPORTED[-1])
    portable = q15.actor_mean(X, Ct, c_frac, portable=True)
    for name, r in results.items():
        assert np.array_equal(r, portable), name


def test_refused_paths():
    with pytest.raises(ValueError, match="unknown SIMD path 'sse9'"):
        K.set_simd_path("sse9")
    before = K.simd_path()
    for name in K.SIMD_PATHS:
        if name not in SUPPORTED:
            with pytest.raises(ValueError, match="not supported here"):
                K.set_simd_path(name)
            assert K.simd_path() == before


def run_import(simd):
    env = dict(os.environ, HDPG_SIMD=simd)
    # cwd outside the checkout: `python -c` puts cwd on sys.path, and a checkout's source
    # tree (no compiled kernels after a plain install) would shadow the installed hdpg.
    return subprocess.run([sys.executable, "-c", "import hdpg.kernels as K; print(K.simd_path())"],
                          env=env, capture_output=True, text=True, timeout=120,
                          cwd=tempfile.gettempdir())


def test_env_var_forces_and_refuses():
    for name in SUPPORTED:
        r = run_import(name)
        assert r.returncode == 0 and r.stdout.strip() == name, r.stderr
    for name in [p for p in K.SIMD_PATHS if p not in SUPPORTED] + ["sse9"]:
        r = run_import(name)
        # A clear Python error, not a signal (SIGILL would be a negative code).
        assert r.returncode == 1, (r.returncode, r.stderr)
        assert f"RuntimeError: HDPG_SIMD={name}:" in r.stderr
