"""`hdpg export` and hdpg.export: the blob holds exactly the arrays the int16 and
float32 policies run, the C array holds the blob's bytes, writes are atomic and
refuse to overwrite, bad inputs are one-line errors."""
import os
import re
import struct
import zlib

import numpy as np
import pytest
from click.testing import CliRunner

from embedded_models import synthetic_model
from hdpg.cli.main import main
from hdpg.export import (ExportError, build_blob, c_source, pack, parse_blob)
from hdpg.modelio import load_model
from hdpg.q15.policy import QuantizedPolicy


def run(*args, input=None):
    return CliRunner().invoke(main, [str(a) for a in args], input=input)


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    return synthetic_model(tmp_path_factory.mktemp("m") / "model.npz", n=5, D=70, m=3, seed=3)


def test_int16_blob_holds_the_quantised_policy(model):
    arrays, meta = load_model(model)
    blob = build_blob(arrays, meta, "int16")
    header, got = parse_blob(blob)
    qp = QuantizedPolicy.from_arrays(arrays, meta["config"]["obs_clip"], backend="numpy")
    assert header["precision"] == "int16" and (header["n"], header["D"], header["m"]) == (5, 70, 3)
    assert header["critic"] and header["bounds"]
    assert (header["s_frac"], header["h_frac"], header["m_frac"]) == (qp.s_frac, qp.h_frac,
                                                                      qp.m_frac)
    assert header["lut_bits"] == 9 and header["out_frac"] == 16
    assert header["obs_clip"] == qp.obs_clip
    for name, want in (("H", qp.H_q), ("B", qp.B_q), ("Ct", qp.Ct_q), ("M_re", qp.M_re_q),
                       ("M_im", qp.M_im_q), ("c_frac", qp.c_frac), ("obs_mean", qp.obs_mean),
                       ("obs_inv_std", qp.obs_inv_std), ("act_low", arrays["act_low"]),
                       ("act_high", arrays["act_high"])):
        assert got[name].dtype == want.dtype, name
        np.testing.assert_array_equal(got[name], want, err_msg=name)
    assert len(blob) % 8 == 0


def test_int16_policy_round_trips_through_the_blob(model):
    """The persistence of an int16 policy is its model.npz (quantised on load, as
    `hdpg predict` does) and the exported blob: the policy rebuilt from the blob's
    arrays and header gives the same exponents and the same bits."""
    arrays, meta = load_model(model)
    qp = QuantizedPolicy.from_arrays(arrays, meta["config"]["obs_clip"], backend="numpy")
    header, got = parse_blob(build_blob(arrays, meta, "int16"))
    back = QuantizedPolicy(H_q=got["H"], B_q=got["B"], Ct_q=got["Ct"], M_re_q=got["M_re"],
                           M_im_q=got["M_im"], c_frac=got["c_frac"], s_frac=header["s_frac"],
                           h_frac=header["h_frac"], m_frac=header["m_frac"],
                           obs_mean=got["obs_mean"], obs_inv_std=got["obs_inv_std"],
                           obs_clip=header["obs_clip"], act_low=got["act_low"],
                           act_high=got["act_high"], backend="numpy")
    obs = np.random.default_rng(0).standard_normal((4, 5)) * 3
    for a, b in zip(qp.forward_q(obs), back.forward_q(obs)):
        np.testing.assert_array_equal(a, b)
    for k in ("s_frac", "h_frac", "m_frac", "obs_clip"):
        assert getattr(qp, k) == getattr(back, k)
    np.testing.assert_array_equal(qp.predict(obs, clip=True), back.predict(obs, clip=True))


def test_float32_blob_holds_the_act_kernel_arrays(model):
    arrays, meta = load_model(model)
    header, got = parse_blob(build_blob(arrays, meta, "float32"))
    assert header["precision"] == "float32" and header["lut_bits"] == 0
    assert header["s_frac"] == header["h_frac"] == header["m_frac"] == 0
    assert header["obs_clip"] == 10.0
    np.testing.assert_array_equal(got["H"], arrays["H"])
    np.testing.assert_array_equal(got["Ct"], arrays["C"].T)
    np.testing.assert_array_equal(got["B"], arrays["B"])
    np.testing.assert_array_equal(got["M_im"], arrays["M_im"])
    np.testing.assert_array_equal(got["obs_mean"], arrays["obs_mean"].astype(np.float32))
    # the normaliser's float32 copy: 1 / sqrt(var + 1e-8) in float64, then float32
    np.testing.assert_array_equal(got["obs_inv_std"],
                                  (1.0 / np.sqrt(arrays["obs_var"] + 1e-8)).astype(np.float32))


def test_no_critic_blob_is_smaller_and_has_no_m_frac(model):
    arrays, meta = load_model(model)
    full = build_blob(arrays, meta, "int16")
    lean = build_blob(arrays, meta, "int16", critic=False)
    header, got = parse_blob(lean)
    assert not header["critic"] and header["m_frac"] == 0 and "M_re" not in got
    assert len(full) - len(lean) == 2 * 144   # two int16 D-arrays, 140 bytes padded to 144


def test_header_layout_is_the_documented_one(model):
    arrays, meta = load_model(model)
    blob = build_blob(arrays, meta, "int16")
    assert blob[:8] == b"HDPGMODL"
    assert struct.unpack_from("<HH", blob, 8) == (1, 64)
    assert blob[12] == 1 and blob[13] == 3
    assert struct.unpack_from("<III", blob, 16) == (5, 70, 3)
    assert struct.unpack_from("<d", blob, 32)[0] == 10.0
    size, crc = struct.unpack_from("<II", blob, 40)
    assert size == len(blob) - 64 and crc == zlib.crc32(blob[64:])
    assert blob[48:60] == bytes(12)
    assert struct.unpack_from("<I", blob, 60)[0] == zlib.crc32(blob[:60])


def test_parse_rejects_corruption(model):
    arrays, meta = load_model(model)
    blob = bytearray(build_blob(arrays, meta, "int16"))
    for mutate, match in ((lambda b: b.__setitem__(0, 0), "magic"),
                          (lambda b: b.__setitem__(20, b[20] ^ 1), "header checksum"),
                          (lambda b: b.__setitem__(len(b) - 3, b[-3] ^ 1), "payload checksum")):
        b = bytearray(blob)
        mutate(b)
        with pytest.raises(ExportError, match=match):
            parse_blob(b)
    with pytest.raises(ExportError, match="size"):
        parse_blob(blob[:-8])


def test_pack_refuses_sizes_beyond_the_format():
    big = dict(obs_mean=np.zeros(5000), obs_inv_std=np.ones(5000), H=np.zeros((5000, 1), np.int16),
               B=np.zeros(1, np.uint16), Ct=np.zeros((1, 1), np.int16), c_frac=np.ones(1, np.int8))
    with pytest.raises(ExportError, match="limits"):
        pack("int16", big, obs_clip=10.0)


def test_int16_needs_normalisation(tmp_path):
    path = synthetic_model(tmp_path / "raw.npz", n=3, D=16, m=1, normalize_obs=False)
    arrays, meta = load_model(path)
    with pytest.raises(ExportError, match="normalisation"):
        build_blob(arrays, meta, "int16")
    assert parse_blob(build_blob(arrays, meta, "float32"))[0]["precision"] == "float32"


def test_c_source_words_are_the_blob(model):
    arrays, meta = load_model(model)
    blob = build_blob(arrays, meta, "int16")
    src = c_source(blob, "pend")
    assert f"const size_t pend_size = {len(blob)}u;" in src
    words = [int(w, 16) for w in re.findall(r"0x([0-9a-f]{16})u", src)]
    assert struct.pack(f"<{len(words)}Q", *words) == blob
    hdr = c_source(blob, "pend", header=True)
    assert "#ifndef PEND_H" in hdr and "static const uint64_t pend[" in hdr
    with pytest.raises(ExportError):
        c_source(blob, "9lives")


def test_cli_export_bin_and_c(model, tmp_path):
    out = tmp_path / "policy.bin"
    r = run("export", model, "--precision", "int16", "-o", out)
    assert r.exit_code == 0, r.output
    arrays, meta = load_model(model)
    assert out.read_bytes() == build_blob(arrays, meta, "int16")
    assert oct(out.stat().st_mode & 0o777) == "0o644"
    r = run("export", model, "--precision", "float32", "--format", "c", "--name", "cheetah",
            "-o", tmp_path / "cheetah.c")
    assert r.exit_code == 0, r.output
    assert "const uint64_t cheetah[" in (tmp_path / "cheetah.c").read_text()
    assert sorted(os.listdir(tmp_path)) == ["cheetah.c", "policy.bin"]   # no temp files left


def test_cli_refuses_to_overwrite_without_force(model, tmp_path):
    out = tmp_path / "policy.bin"
    out.write_bytes(b"keep me")
    r = run("export", model, "-o", out)
    assert r.exit_code == 1 and "exists" in r.output and "--force" in r.output
    assert out.read_bytes() == b"keep me"
    r = run("export", model, "-o", out, "--force")
    assert r.exit_code == 0, r.output
    assert out.read_bytes()[:8] == b"HDPGMODL"
    assert sorted(os.listdir(tmp_path)) == ["policy.bin"]


def test_cli_bad_inputs_are_one_line_errors(model, tmp_path):
    r = run("export", model, "--format", "c", "--name", "not-c", "-o", tmp_path / "x.c")
    assert r.exit_code == 2 and "C identifier" in r.output
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    r = run("export", junk, "-o", tmp_path / "y.bin")
    assert r.exit_code == 1 and "not a readable model file" in r.output
    assert "Traceback" not in r.output
    r = run("export", tmp_path / "missing.npz", "-o", tmp_path / "z.bin")
    assert r.exit_code == 2
    r = run("export", model, "--precision", "int8", "-o", tmp_path / "w.bin")
    assert r.exit_code == 2
    assert not any(p.name.endswith(".bin") for p in tmp_path.iterdir())
    r = run("export", "--help")
    assert r.exit_code == 0 and "Examples" in r.output


def test_a_blob_is_exported_as_it_is(model, tmp_path):
    """MODEL may be a blob already (what a board's `make m4-learn OUT=F` writes):
    --format bin copies its bytes, --format c holds them; asking for another
    precision, critic or projection is a one-line error, and so is a corrupt blob."""
    arrays, meta = load_model(model)
    for precision in ("int16", "float32"):
        blob = build_blob(arrays, meta, precision, critic=False)
        src = tmp_path / f"learned-{precision}.bin"
        src.write_bytes(blob)
        out = tmp_path / f"copy-{precision}.bin"
        r = run("export", src, "-o", out)
        assert r.exit_code == 0, r.output
        assert out.read_bytes() == blob and f"({precision}, bin," in r.output
        r = run("export", src, "--format", "c", "-o", tmp_path / f"copy-{precision}.c")
        assert r.exit_code == 0, r.output
        text = (tmp_path / f"copy-{precision}.c").read_text()
        words = [int(w, 16) for w in re.findall(r"0x([0-9a-f]{16})u", text)]
        assert np.array_equal(np.array(words, np.uint64), np.frombuffer(blob, "<u8"))
    src = tmp_path / "learned-int16.bin"
    for option in (["--precision", "float32"], ["--projection", "generated"]):
        r = run("export", src, *option, "-o", tmp_path / "no.bin")
        assert r.exit_code == 1 and " ".join(option) + " needs its model.npz" in r.output
        assert len(r.output.strip().splitlines()) == 1
    # a blob without its critic exports with or without --no-critic; one with it
    # cannot lose it
    assert run("export", src, "--no-critic", "-o", tmp_path / "nc.bin").exit_code == 0
    full = tmp_path / "full.bin"
    full.write_bytes(build_blob(arrays, meta, "int16"))
    r = run("export", full, "--no-critic", "-o", tmp_path / "no.bin")
    assert r.exit_code == 1 and "--no-critic needs its model.npz" in r.output
    bad = bytearray(full.read_bytes())
    bad[-1] ^= 1
    (tmp_path / "bad.bin").write_bytes(bytes(bad))
    r = run("export", tmp_path / "bad.bin", "-o", tmp_path / "no.bin")
    assert r.exit_code == 1 and "checksum" in r.output and "Traceback" not in r.output
    assert not (tmp_path / "no.bin").exists()
