"""The firmware loop's int16 learner (csrc/hdpg_loop.h, precision Q15) held to the
host trainer's int16 arithmetic and the golden model (hdpg/q15/): a short Pendulum
run of the loop, with the batch re-encoded row by row (what a board runs) and with
its encodings kept (learn.c's batch path, the one `--precision int16` trains
with), gives the same model, bit for bit; its int16 forward model is the golden
quantiser's (quantize.py) of its float C and int32 critic; and its act is golden_act
of that model."""
import os
import shutil
import subprocess

import numpy as np
import pytest

from hdpg.q15.golden import golden_act
from hdpg.q15.quantize import frac_bits_for, quantize_array, weights_to_q15

CSRC = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "csrc")
pytestmark = pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None,
                                reason="needs make and a C compiler")

PROGRAM = r'''
#include <stdio.h>
#include <stdlib.h>
#include "pendulum_learn.h"
#include "pendulum.h"

static void ints(const char *name, const long long *v, int len)
{
    printf("%s", name);
    for (int i = 0; i < len; i++) printf(" %lld", v[i]);
    printf("\n");
}
#define PRINT_INTS(name, arr, len) do { \
    long long *t_ = malloc(sizeof(long long) * (len)); \
    for (int i_ = 0; i_ < (len); i_++) t_[i_] = (arr)[i_]; \
    ints(name, t_, len); free(t_); } while (0)
static void floats(const char *name, const float *v, int len)
{
    printf("%s", name);
    for (int i = 0; i < len; i++) printf(" %a", (double)v[i]);
    printf("\n");
}

int main(int argc, char **argv)
{
    const int reencode = atoi(argv[1]);
    hdpg_loop_config cfg = hdpg_pendulum_learn_config(HDPG_LEARN_Q15);
    cfg.learn.reencode = reencode;
    const size_t bytes = hdpg_loop_bytes(&cfg);
    void *mem = malloc(bytes);
    hdpg_loop lp;
    const float low[1] = {-2.0f}, high[1] = {2.0f};
    if (hdpg_loop_init(&lp, &cfg, mem, bytes, 5, low, high, NULL, NULL) != HDPG_OK) return 1;
    hdpg_pendulum env;
    double obs[3], next[3];
    hdpg_pendulum_reset(&env, obs, 0.3, 0.7);
    for (int t = 0; t < 1500; t++) {
        float a[1];
        double r;
        int te, tr, up;
        if (hdpg_loop_act(&lp, a, obs) != HDPG_OK) return 2;
        hdpg_pendulum_step(&env, next, &r, &te, &tr, a[0]);
        if (hdpg_loop_observe(&lp, r, te, tr, next, &up) != HDPG_OK) return 3;
        if (te || tr) hdpg_pendulum_reset(&env, obs, 0.1 + 0.001 * t, 0.5);
        else for (int k = 0; k < 3; k++) obs[k] = next[k];
    }
    const int D = cfg.learn.D, n = cfg.learn.n;
    floats("Ct", lp.st.Ct, D);
    PRINT_INTS("W_re", lp.st.W_re, D);
    PRINT_INTS("W_im", lp.st.W_im, D);
    PRINT_INTS("Ct_q", lp.Ct_q, D);
    PRINT_INTS("M_re_q", lp.M_re_q, D);
    PRINT_INTS("M_im_q", lp.M_im_q, D);
    PRINT_INTS("H_q", lp.H_q, n * D);
    PRINT_INTS("B_q", lp.B_q, D);
    PRINT_INTS("fracs", ((int[]){lp.qm.s_frac, lp.qm.h_frac, lp.qm.m_frac, lp.c_frac[0]}), 4);
    floats("mean32", lp.st.obs_mean32, n);
    floats("inv_std32", lp.st.obs_inv_std32, n);
    float a[1];
    if (hdpg_loop_act(&lp, a, obs) != HDPG_OK) return 4;
    printf("obs %a %a %a\n", obs[0], obs[1], obs[2]);
    PRINT_INTS("act", lp.mu_q, 2);
    return 0;
}
'''


def parse(text):
    out = {}
    for line in text.splitlines():
        name, *vals = line.split()
        if name in ("Ct", "mean32", "inv_std32", "obs"):
            out[name] = np.array([float.fromhex(v) for v in vals])
        else:
            out[name] = np.array([int(v) for v in vals], np.int64)
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    build = tmp_path_factory.mktemp("loop-int16")
    subprocess.run(["make", "-s", "-C", CSRC, f"BUILD={build}", "CFLAGS=-O1"], check=True,
                   capture_output=True)
    src = build / "loop16.c"
    src.write_text(PROGRAM)
    exe = build / "loop16"
    subprocess.run(["cc", "-std=c99", "-O1", f"-I{CSRC}", f"-I{os.path.join(CSRC, 'envs')}",
                    str(src), os.path.join(CSRC, "envs", "pendulum_learn.c"),
                    os.path.join(CSRC, "envs", "pendulum.c"), str(build / "libhdpg.a"), "-lm",
                    "-o", str(exe)], check=True, capture_output=True)
    return [parse(subprocess.run([str(exe), r], check=True, capture_output=True,
                                 text=True).stdout) for r in ("1", "0")]


def test_reencoded_rows_give_the_batch_paths_model(runs):
    """Three updates re-encoding each row (the board) = keeping the encodings
    (learn.c's batch path, what `--precision int16` trains with)."""
    a, b = runs
    assert a.keys() == b.keys()
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    assert np.any(a["W_re"] != 0) and np.any(a["Ct"] != 0)     # it learned something


def test_the_forward_model_is_the_golden_quantisers(runs):
    r = runs[0]
    s_frac, h_frac, m_frac, c_frac = (int(v) for v in r["fracs"])
    assert s_frac == frac_bits_for(10.0, 0, 15)                  # obs_clip 10
    C = r["Ct"]
    assert c_frac == frac_bits_for(np.abs(C).max(), 1, 40)
    assert np.array_equal(r["Ct_q"], quantize_array(C, c_frac))
    M_re_q, M_im_q, f = weights_to_q15(r["W_re"].astype(np.int32), r["W_im"].astype(np.int32))
    assert f == m_frac
    assert np.array_equal(r["M_re_q"], M_re_q) and np.array_equal(r["M_im_q"], M_im_q)


def test_the_act_is_golden_act(runs):
    r = runs[0]
    s_frac, h_frac, m_frac, c_frac = (int(v) for v in r["fracs"])
    D = r["Ct"].size
    mu, V = golden_act(r["obs"][None, :], obs_mean=r["mean32"], obs_inv_std=r["inv_std32"],
                       obs_clip=10.0, s_frac=s_frac, H_q=r["H_q"].reshape(3, D).astype(np.int16),
                       B_q=r["B_q"].astype(np.uint16), h_frac=h_frac,
                       Ct_q=r["Ct_q"].reshape(1, D).astype(np.int16),
                       c_frac=np.array([c_frac], np.int8), M_re_q=r["M_re_q"].astype(np.int16),
                       M_im_q=r["M_im_q"].astype(np.int16), m_frac=m_frac)
    assert [int(mu[0, 0]), int(V[0])] == list(r["act"])
