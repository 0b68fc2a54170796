"""The counter-based projection generator (projection='hash', issue 13): the C kernel and
the act path's inline generator match the NumPy golden model bit for bit; its H is the
advertised distribution; training draws H and B from it, the float model quantises
back to its int16 arrays exactly, and a model file keeps the seed and is checked on
load; an export without H and B acts as the stored one, bit for bit."""
import math
import zlib

import numpy as np
import pytest

from hdpg.q15 import generator as g
from hdpg.q15.policy import QuantizedPolicy

q15 = pytest.importorskip("hdpg._q15")

PATHS = pytest.mark.parametrize("portable", [False, True], ids=["fast", "portable"])


@pytest.mark.parametrize("seed, mult, n, D", [(0, 47, 17, 1500), (2 ** 32 - 1, 1, 3, 7),
                                              (12345, 64, 1, 1), (99, 33, 5, 65)])
def test_c_generator_matches_golden(seed, mult, n, D):
    H, B = q15.gen_projection(seed, mult, n, D)
    H_ref, B_ref = g.projection(seed, mult, n, D)
    assert H.dtype == np.int16 and B.dtype == np.uint16
    np.testing.assert_array_equal(H, H_ref)
    np.testing.assert_array_equal(B, B_ref)


def test_golden_words_by_hand():
    """Word 0 and 1 of seed 1, computed here with Python integers from the definition."""
    def word(seed, i):
        x = (seed + i * 0x9E3779B9) & 0xFFFFFFFF
        x ^= x >> 16
        x = (x * 0x7FEB352D) & 0xFFFFFFFF
        x ^= x >> 15
        x = (x * 0x846CA68B) & 0xFFFFFFFF
        return x ^ (x >> 16)
    assert list(g.words(1, 0, 3)) == [word(1, i) for i in range(3)]
    x = word(1, 0)
    H, B = g.projection(1, 10, 1, 1)
    assert H[0, 0] == 10 * (sum((x >> (8 * b)) & 0xFF for b in range(4)) - 510)
    assert B[0] == word(1, 1) >> 16


def test_distribution_of_H_and_B():
    H, B = g.projection(7, 47, 17, 1500)
    z = H.astype(np.float64) / 47
    assert abs(z.mean()) < 2.0                        # 25,500 draws: mean 0 +- 0.9 (1 sd)
    assert abs(z.std() / g.BYTE_SUM_STD - 1) < 0.01
    assert np.abs(z).max() <= 510
    kurtosis = np.mean(z ** 4) / np.mean(z ** 2) ** 2
    assert abs(kurtosis - 2.7) < 0.05                  # Irwin-Hall(4): 3 - 6/(5*4) = 2.7
    counts = np.histogram(B, bins=16, range=(0, 65536))[0]
    assert counts.min() > 60 and counts.max() < 130    # 1500 / 16 = 94 per bin


def test_hash_format_keeps_the_bandwidth():
    for bw in (0.3, 1.0, 3.0, 10.0, 100.0):
        h_frac, mult = g.hash_format(bw, 11)
        assert 1 <= mult <= g.MULT_MAX and h_frac <= 32 - 11
        std = mult * g.BYTE_SUM_STD * 2.0 ** -h_frac * 2 * math.pi
        assert abs(std * bw - 1) <= 0.5 / (mult - 0.5), (bw, h_frac, mult)   # rounding
        if bw <= 10:                                   # F_h not capped: mult in (32, 64]
            assert mult > 32 and abs(std * bw - 1) < 0.016, (bw, h_frac, mult)
    assert g.hash_format(3.0, 11) == (17, 47)
    with pytest.raises(ValueError, match="too large"):
        g.hash_format(1e4, 11)
    with pytest.raises(ValueError, match="bandwidth"):
        g.hash_format(0.0, 11)


def test_generator_refuses_bad_arguments():
    for bad in (0, 65, -1):
        with pytest.raises(ValueError):
            q15.gen_projection(1, bad, 2, 3)
        with pytest.raises(ValueError):
            g.projection(1, bad, 2, 3)
    with pytest.raises(ValueError, match="seed"):
        q15.gen_projection(2 ** 32, 1, 2, 3)
    with pytest.raises(ValueError):
        q15.gen_projection(1, 1, 0, 3)
    with pytest.raises(ValueError, match="2\\^32"):
        g.check_sizes(4096, 1 << 20)


def _model_fields(n, D, m, seed):
    rng = np.random.default_rng(seed)
    return dict(obs_mean=rng.normal(size=n), obs_inv_std=rng.uniform(0.5, 2, n), obs_clip=10.0,
                s_frac=11, h_frac=17, Ct_q=rng.integers(-3000, 3000, (m, D)).astype(np.int16),
                c_frac=np.full(m, 20, np.int8), m_frac=20,
                M_re_q=rng.integers(-3000, 3000, D).astype(np.int16),
                M_im_q=rng.integers(-3000, 3000, D).astype(np.int16))


@PATHS
@pytest.mark.parametrize("n, D, m, mult", [(17, 1500, 6, 47), (3, 65, 1, 64), (4, 1, 2, 1)])
def test_generated_act_path_equals_the_stored_one(n, D, m, mult, portable):
    """The act path regenerates H and B inline (q15_phase_block_gen); its actions and
    values are those of the same model with the generator's arrays stored."""
    kw = _model_fields(n, D, m, seed=D)
    H, B = q15.gen_projection(77, mult, n, D)
    stored = q15.Q15Model(H_q=H, B_q=B, **kw)
    generated = q15.Q15Model(H_q=None, B_q=None, gen_seed=77, gen_mult=mult, **kw)
    obs = np.random.default_rng(1).normal(size=(50, n)) * 30    # many at the clip
    mu1, V1 = stored.act(obs, portable=portable)
    mu2, V2 = generated.act(obs, portable=portable)
    np.testing.assert_array_equal(mu1, mu2)
    np.testing.assert_array_equal(V1, V2)
    s_q = np.array([-32768, 32767] * n, np.int16)[:n]          # the extremes of s
    for a, b in zip(stored.forward(s_q, portable=portable),
                    generated.forward(s_q, portable=portable)):
        np.testing.assert_array_equal(a, b)


def test_generated_model_refuses_arrays_and_bad_generators():
    kw = _model_fields(3, 8, 1, seed=0)
    H, B = q15.gen_projection(1, 47, 3, 8)
    with pytest.raises(ValueError, match="None"):
        q15.Q15Model(H_q=H, B_q=B, gen_seed=1, gen_mult=47, **kw)
    with pytest.raises(ValueError, match="together"):
        q15.Q15Model(H_q=None, B_q=None, gen_seed=1, **kw)
    with pytest.raises(ValueError):
        q15.Q15Model(H_q=None, B_q=None, gen_seed=1, gen_mult=65, **kw)


def test_float_projection_quantises_back_exactly():
    """H = H_q 2 pi 2^-F_h in float32 quantises to H_q (or H_q 2^k when the quantiser picks
    F_h + k, which gives the same phase bits) and B to B_q."""
    for n, D in ((17, 1500), (2, 3)):
        h_frac, mult = g.hash_format(3.0, 11)
        H_q, B_q = g.projection(5, mult, n, D)
        H, B = g.float_projection(H_q, B_q, h_frac)
        qp = QuantizedPolicy.from_float(H, B, np.zeros((D, 1)), np.zeros(D), np.zeros(D),
                                        np.zeros(n), np.ones(n), 10.0, backend="numpy")
        k = qp.h_frac - h_frac
        assert k >= 0
        np.testing.assert_array_equal(qp.H_q, H_q.astype(np.int64) << k)
        np.testing.assert_array_equal(qp.B_q, B_q)


# ---- training, the model file, export ------------------------------------------------
@pytest.fixture(scope="module")
def hashed_model(tmp_path_factory):
    from hdpg import HDPG
    d = tmp_path_factory.mktemp("hash")
    # bandwidth 3, the global default (Pendulum's own is 1: hdpg/config.py ENV_DEFAULTS)
    model = HDPG("Pendulum-v1", 128, seed=3, projection="hash", update_every=1000, epochs=2,
                 critic_epochs=2, bandwidth=3.0)
    try:
        model.learn(2000)
        model.save(d / "model.npz")
    finally:
        model.close()
    return d / "model.npz"


def test_training_draws_the_generators_projection(hashed_model):
    from hdpg import HDPG
    from hdpg.encoder import generated_arrays
    model = HDPG.load(hashed_model)
    gen = model.encoder.generator
    assert gen is not None and (gen.h_frac, gen.mult) == g.hash_format(3.0, 11)
    H, B = generated_arrays(gen, model.n, model.dim)
    np.testing.assert_array_equal(model.encoder.H, H)
    np.testing.assert_array_equal(model.encoder.B, B)
    again = HDPG("Pendulum-v1", 128, seed=3, projection="hash", bandwidth=3.0)
    assert again.encoder.generator == gen                      # same seed, same projection
    other = HDPG("Pendulum-v1", 128, seed=4, projection="hash", bandwidth=3.0)
    assert other.encoder.generator.seed != gen.seed


def test_a_model_file_with_another_H_is_refused(hashed_model, tmp_path):
    from hdpg import HDPG
    from hdpg.modelio import ModelFormatError, load_model, save_model
    arrays, meta = load_model(hashed_model)
    arrays["H"] = arrays["H"].copy()
    arrays["H"][0, 0] += 0.5
    save_model(tmp_path / "bad.npz", arrays, meta)
    with pytest.raises(ModelFormatError, match="not those of the hash generator"):
        HDPG.load(tmp_path / "bad.npz")


def test_export_without_H_and_B(hashed_model):
    """The generated blob is the stored one without H and B (flag bit 2, seed and
    multiplier in the header), and parse_blob's golden arrays are the stored ones."""
    from hdpg.export import FLAG_GENERATED, build_blob, parse_blob
    from hdpg.modelio import load_model
    arrays, meta = load_model(hashed_model)
    stored = build_blob(arrays, meta, "int16")
    generated = build_blob(arrays, meta, "int16", projection="generated")
    n, D = arrays["H"].shape
    assert len(stored) - len(generated) == 2 * n * D + 2 * D
    hs, a_s = parse_blob(stored)
    hg, a_g = parse_blob(generated)
    assert generated[13] & FLAG_GENERATED and not stored[13] & FLAG_GENERATED
    assert hg["generated"] and hg["gen_seed"] == int(arrays["projection_seed"])
    assert (hg["h_frac"], hg["gen_mult"]) == g.hash_format(3.0, 11)
    k = hs["h_frac"] - hg["h_frac"]
    np.testing.assert_array_equal(a_s["H"], a_g["H"].astype(np.int64) << k)
    np.testing.assert_array_equal(a_s["B"], a_g["B"])
    for name in ("Ct", "M_re", "M_im", "obs_mean", "c_frac"):
        np.testing.assert_array_equal(a_s[name], a_g[name])
    assert zlib.crc32(generated) != zlib.crc32(stored)


def test_export_generated_errors(hashed_model, tmp_path):
    from click.testing import CliRunner

    from embedded_models import synthetic_model
    from hdpg.cli.main import main
    gaussian = synthetic_model(tmp_path / "g.npz", n=3, D=16, m=1)
    for model, extra, message in (
            (gaussian, [], "train with --projection hash"),
            (hashed_model, ["--precision", "float32"], "for int16 exports")):
        r = CliRunner().invoke(main, ["export", str(model), "--projection", "generated",
                                      "-o", str(tmp_path / "x.bin"), *extra])
        assert r.exit_code == 1 and message in r.output, r.output
        assert "Traceback" not in r.output and len(r.output.strip().splitlines()) == 1
        assert not (tmp_path / "x.bin").exists()


def test_info_describes_a_generated_blob(hashed_model, tmp_path):
    import json

    from click.testing import CliRunner

    from hdpg.cli.main import main
    out = tmp_path / "p.bin"
    r = CliRunner().invoke(main, ["export", str(hashed_model), "--projection", "generated",
                                  "-o", str(out)])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(main, ["info", str(out), "--json"])
    d = json.loads(r.output)
    assert d["projection"] == "generated" and 1 <= d["projection_mult"] <= 64
    r = CliRunner().invoke(main, ["info", str(out)])
    assert "generated on the board" in r.output
