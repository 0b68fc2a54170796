"""Export a trained model to the embeddable binary format of ``csrc/hdpg_model.h``.

``build_blob`` turns a model.npz (its arrays and metadata, as
``hdpg.modelio.load_model`` returns them) into the bytes the C loader
``hdpg_model_load`` validates; ``c_source`` wraps those bytes as a ``const
uint64_t`` array for firmware without a file system; ``export_model`` writes
either, atomically. ``parse_blob`` reads a blob back (for tests and tools).

The int16 arrays are exactly those of ``hdpg.q15.policy.QuantizedPolicy.from_arrays``
with the model's ``obs_clip`` -- what ``hdpg predict --precision int16`` runs --
so the C runtime gives the same bits. The float32 arrays are those the act
kernel reads: ``float32(obs_mean)``, ``float32(1 / sqrt(obs_var + 1e-8))``,
``H``, ``B``, ``C`` transposed (m x D), ``M_re``, ``M_im``.

Layout (version 1, little-endian; csrc/hdpg_model.h is the reference): a
64-byte header (magic ``HDPGMODL``, version, precision, flags, n, D, m, int16
exponents, obs_clip, payload size and CRC-32, the generator's seed and
multiplier, header CRC-32), then the arrays, each at a multiple of 8 bytes,
zero-padded to a multiple of 8.

``projection="generated"`` (int16, a model trained with ``projection='hash'``)
leaves H and B out and sets flag bit 2: the board regenerates them from the seed
and multiplier in the header (hdpg/q15/generator.py), n·D + D values less in
flash for a slower act.
"""
import os
import re
import struct
import zlib

import numpy as np

from .fileio import write_bytes
from .q15.formats import LUT_BITS, OUT_FRAC     # hdpg_q15.h; checked by the C loader

MAGIC = b"HDPGMODL"
VERSION = 1
HEADER_SIZE = 64
PRECISION_CODES = {"int16": 1, "float32": 2}
FLAG_CRITIC, FLAG_BOUNDS, FLAG_GENERATED = 1, 2, 4
MAX_OBS, MAX_DIM, MAX_ACT = 4096, 1 << 20, 256
NORMALIZER_EPS = 1e-8               # hdpg.normalizer.RunningNormalizer's eps
PROJECTIONS = ("stored", "generated")
_HEADER = struct.Struct("<8sHHBBBBIIIbbbxdIIIB7x")   # 60 bytes, then the header CRC


class ExportError(ValueError):
    """The model cannot be exported (sizes beyond the format, no normaliser for int16, ...)."""


def _sections(precision, n, D, m, critic, bounds, generated=False):
    """[(name, dtype, count)] of the payload in file order."""
    if precision == "int16":
        norm, w = np.float64, (np.int16, np.uint16, np.int16)
    else:
        norm, w = np.float32, (np.float32, np.float32, np.float32)
    out = [("obs_mean", norm, n), ("obs_inv_std", norm, n)]
    if bounds:
        out += [("act_low", np.float64, m), ("act_high", np.float64, m)]
    if precision == "int16":
        out.append(("c_frac", np.int8, m))
    if not generated:
        out += [("H", w[0], n * D), ("B", w[1], D)]
    out.append(("Ct", w[2], m * D))
    if critic:
        out += [("M_re", w[0], D), ("M_im", w[0], D)]
    return out


def _pad8(buf):
    buf.extend(b"\0" * (-len(buf) % 8))


def pack(precision, arrays, *, obs_clip, s_frac=0, h_frac=0, m_frac=0, generator=None):
    """Bytes of a blob from the payload arrays (names as in ``_sections``).

    ``arrays`` must hold obs_mean, obs_inv_std, H (n x D), B, Ct (m x D), and
    optionally act_low/act_high and M_re/M_im (both or neither), c_frac for int16.
    With ``generator`` (an int16 ``hdpg.encoder.Generator``) H and B are not written:
    the header holds its seed and multiplier, and ``h_frac`` must be its F_h.
    """
    if precision not in PRECISION_CODES:
        raise ExportError(f"precision must be int16 or float32, not {precision!r}")
    if generator is not None and (precision != "int16" or h_frac != generator.h_frac):
        raise ExportError("a generated projection is int16, with the generator's F_h")
    n = np.shape(arrays["obs_mean"])[0]
    m, D = np.shape(arrays["Ct"])
    if not (1 <= n <= MAX_OBS and 1 <= D <= MAX_DIM and 1 <= m <= MAX_ACT):
        raise ExportError(f"sizes n={n}, D={D}, m={m} exceed the format's limits "
                          f"(n <= {MAX_OBS}, D <= {MAX_DIM}, m <= {MAX_ACT})")
    critic = arrays.get("M_re") is not None
    bounds = arrays.get("act_low") is not None
    payload = bytearray()
    for name, dtype, count in _sections(precision, n, D, m, critic, bounds,
                                        generator is not None):
        _pad8(payload)   # offsets are from the blob start; the header is 64 bytes
        a = np.ascontiguousarray(arrays[name], dtype=np.dtype(dtype).newbyteorder("<"))
        if a.size != count:
            raise ExportError(f"{name} has {a.size} values, expected {count}")
        payload += a.tobytes()
    _pad8(payload)
    flags = ((FLAG_CRITIC if critic else 0) | (FLAG_BOUNDS if bounds else 0)
             | (FLAG_GENERATED if generator is not None else 0))
    if precision == "int16":
        lut, out = LUT_BITS, OUT_FRAC
    else:
        lut = out = s_frac = h_frac = m_frac = 0
    seed, mult = (generator.seed, generator.mult) if generator is not None else (0, 0)
    head = _HEADER.pack(MAGIC, VERSION, HEADER_SIZE, PRECISION_CODES[precision], flags, lut, out,
                        n, D, m, s_frac, h_frac, m_frac, float(obs_clip), len(payload),
                        zlib.crc32(payload), seed, mult)
    head += struct.pack("<I", zlib.crc32(head))
    assert len(head) == HEADER_SIZE
    return bytes(head) + bytes(payload)


def parse_blob(blob):
    """Read a blob back: (header dict, {name: array}). Checks magic, version, CRCs, size."""
    blob = bytes(blob)
    if len(blob) < HEADER_SIZE or blob[:8] != MAGIC:
        raise ExportError("not an hdpg model blob (magic)")
    if zlib.crc32(blob[:60]) != struct.unpack_from("<I", blob, 60)[0]:
        raise ExportError("header checksum mismatch")
    (_, version, hsize, prec, flags, lut, out, n, D, m, s_frac, h_frac, m_frac, obs_clip,
     psize, pcrc, gen_seed, gen_mult) = _HEADER.unpack_from(blob)
    if version != VERSION or hsize != HEADER_SIZE:
        raise ExportError(f"unsupported version {version}")
    if len(blob) != HEADER_SIZE + psize:
        raise ExportError(f"size {len(blob)} != {HEADER_SIZE + psize} from the header")
    if zlib.crc32(blob[HEADER_SIZE:]) != pcrc:
        raise ExportError("payload checksum mismatch")
    precision = {v: k for k, v in PRECISION_CODES.items()}.get(prec)
    if precision is None:
        raise ExportError(f"unknown precision code {prec}")
    header = dict(version=version, precision=precision, critic=bool(flags & FLAG_CRITIC),
                  bounds=bool(flags & FLAG_BOUNDS), lut_bits=lut, out_frac=out, n=n, D=D, m=m,
                  s_frac=s_frac, h_frac=h_frac, m_frac=m_frac, obs_clip=obs_clip,
                  payload_size=psize, generated=bool(flags & FLAG_GENERATED),
                  gen_seed=gen_seed, gen_mult=gen_mult)
    arrays, at = {}, HEADER_SIZE
    for name, dtype, count in _sections(precision, n, D, m, header["critic"], header["bounds"],
                                        header["generated"]):
        at += -at % 8
        dt = np.dtype(dtype).newbyteorder("<")
        arrays[name] = np.frombuffer(blob, dt, count, at).astype(dtype)
        at += dt.itemsize * count
    if header["generated"]:   # the golden model's arrays, as the board computes them
        from hdpg.q15.generator import projection
        arrays["H"], arrays["B"] = projection(gen_seed, gen_mult, n, D)
    for name, shape in (("H", (n, D)), ("Ct", (m, D))):
        arrays[name] = arrays[name].reshape(shape)
    return header, arrays


def _config(meta):
    from hdpg.config import HDPGConfig
    try:
        return HDPGConfig.from_dict(meta.get("config") or {})
    except (TypeError, ValueError) as e:
        raise ExportError(f"bad hyperparameters in the model ({e})") from None


def build_blob(arrays, meta, precision="int16", critic=True, projection="stored"):
    """The blob of a model (arrays and meta as ``hdpg.modelio.load_model`` returns them).

    ``critic=False`` leaves out M_re/M_im (the action does not need them:
    2 D values less in flash; the C runtime then cannot compute V).
    ``projection="generated"`` leaves out H and B (see the module docstring).
    """
    cfg = _config(meta)
    if projection not in PROJECTIONS:
        raise ExportError(f"projection must be stored or generated, not {projection!r}")
    generator = _generator(arrays, cfg, precision) if projection == "generated" else None
    bounds = {"act_low": np.asarray(arrays["act_low"], np.float64),
              "act_high": np.asarray(arrays["act_high"], np.float64)} \
        if arrays.get("act_low") is not None else {}
    if precision == "int16":
        try:
            cfg.check_int16()
        except ValueError as e:
            raise ExportError(str(e)) from None
        from hdpg.q15.policy import QuantizedPolicy
        # Exactly what HDPG.policy("int16") builds, so the bits match `hdpg predict`.
        qp = QuantizedPolicy.from_arrays(arrays, cfg.obs_clip, backend="numpy")
        payload = dict(obs_mean=qp.obs_mean, obs_inv_std=qp.obs_inv_std, c_frac=qp.c_frac,
                       H=qp.H_q, B=qp.B_q, Ct=qp.Ct_q, **bounds)
        if critic:
            payload.update(M_re=qp.M_re_q, M_im=qp.M_im_q)
        h_frac = qp.h_frac
        if generator is not None:
            h_frac = _generated_h_frac(qp, generator)
        return pack("int16", payload, obs_clip=qp.obs_clip, s_frac=qp.s_frac,
                    h_frac=h_frac, m_frac=qp.m_frac if critic else 0, generator=generator)
    if precision == "float32":
        var = np.asarray(arrays["obs_var"], np.float64)
        payload = dict(obs_mean=np.asarray(arrays["obs_mean"], np.float64).astype(np.float32),
                       obs_inv_std=(1.0 / np.sqrt(var + NORMALIZER_EPS)).astype(np.float32),
                       H=np.asarray(arrays["H"], np.float32), B=np.asarray(arrays["B"], np.float32),
                       Ct=np.asarray(arrays["C"], np.float32).T, **bounds)
        if critic:
            payload.update(M_re=np.asarray(arrays["M_re"], np.float32),
                           M_im=np.asarray(arrays["M_im"], np.float32))
        return pack("float32", payload, obs_clip=float(np.float32(cfg.obs_clip)))
    raise ExportError(f"precision must be int16 or float32, not {precision!r}")


def _generator(arrays, cfg, precision):
    """The Generator of a projection='hash' model, for an int16 export without H and B."""
    if precision != "int16":
        raise ExportError("--projection generated is for int16 exports (the board "
                          "regenerates the int16 H and B)")
    if cfg.projection != "hash" or arrays.get("projection_seed") is None:
        raise ExportError("this model's H and B were drawn by NumPy (projection='gaussian'); "
                          "train with --projection hash to export them as generated")
    from hdpg.encoder import Encoder
    encoder = Encoder(arrays["H"], arrays["B"])
    try:
        encoder.check_generated(cfg.bandwidth, cfg.obs_clip, int(arrays["projection_seed"]))
    except ValueError as e:
        raise ExportError(str(e)) from None
    return encoder.generator


def _generated_h_frac(qp, gen):
    """The generator's F_h, after checking that the quantised H, B are its arrays. The
    quantiser may choose F_h + k (when max |H_q| < 2^(15-k)): then its H_q is the
    generator's times 2^k, and the phase, shifted k bits less, has the same bits."""
    from hdpg import _q15
    H_q, B_q = _q15.gen_projection(gen.seed, gen.mult, qp.n, qp.D)
    k = qp.h_frac - gen.h_frac
    if k < 0 or not (np.array_equal(qp.H_q, H_q.astype(np.int64) << k)
                     and np.array_equal(qp.B_q, B_q)):
        raise ExportError("the quantised H and B are not the generator's")
    return gen.h_frac


_C_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def is_c_identifier(name):
    """True when ``name`` can name the blob's C array."""
    return bool(_C_NAME.match(name))


def c_source(blob, name="hdpg_model_data", header=False, comment=""):
    """C99 text defining the blob as ``const uint64_t name[]`` and ``name_size`` (bytes).

    The words are the blob's little-endian 8-byte groups, so on a little-endian
    CPU the array's bytes are the blob's, and a uint64_t array is 8-byte
    aligned as ``hdpg_model_load`` requires. ``header=True`` gives a
    header-only variant (``static const``, include guard) to #include once.
    """
    if not is_c_identifier(name):
        raise ExportError(f"{name!r} is not a C identifier")
    if len(blob) % 8:
        raise ExportError("blob size is not a multiple of 8")
    words = np.frombuffer(blob, np.dtype("<u8"))
    rows = [", ".join(f"0x{int(w):016x}u" for w in words[i:i + 4]) for i in range(0, len(words), 4)]
    storage = "static const" if header else "const"
    guard = name.upper() + "_H"
    lines = ["/* Generated by `hdpg export`: an HDPG model blob (csrc/hdpg_model.h)."]
    if comment:
        lines.append(" * " + comment)
    lines += [" * Load with hdpg_model_load(&model, " + name + ", " + name + "_size). */"]
    if header:
        lines += [f"#ifndef {guard}", f"#define {guard}"]
    lines += ["#include <stddef.h>", "#include <stdint.h>", "",
              f"{storage} size_t {name}_size = {len(blob)}u;",
              f"{storage} uint64_t {name}[{len(words)}] = {{"]
    lines += ["    " + r + "," for r in rows]
    lines += ["};"]
    if header:
        lines += [f"#endif /* {guard} */"]
    return "\n".join(lines) + "\n"


def export_model(model_path, out, precision=None, fmt="bin", force=False, critic=True,
                 name="hdpg_model_data", projection=None):
    """Read model.npz at ``model_path`` and write its blob (fmt "bin") or C text
    (fmt "c"; a header-only variant when ``out`` ends in .h) to ``out``.
    Returns the blob's size in bytes.

    ``model_path`` may be a blob already (what `make pendulum-learn OUT=F` and a
    board's `make m4-learn OUT=F` write): it is checked (magic, version, both
    checksums) and written as it is, so ``--format c`` turns a policy learned on
    the board into the act images' MODEL_C. Its precision, critic and projection
    are the blob's: asking for others is an ExportError. ``precision=None`` and
    ``projection=None``: the blob's, or int16 and stored for a model.npz."""
    blob = read_blob(model_path)
    if blob is not None:
        header, _ = parse_blob(blob)
        has = {"precision": header["precision"], "critic": header["critic"],
               "projection": "generated" if header["generated"] else "stored"}
        asked = {"precision": (precision, f"--precision {precision}"),
                 "critic": (None if critic else False, "--no-critic"),
                 "projection": (projection, f"--projection {projection}")}
        for what, (want, option) in asked.items():
            if want is not None and want != has[what]:
                raise ExportError(f"{model_path} is an exported blob ({has['precision']}, "
                                  f"critic {'in' if has['critic'] else 'left out'}, projection "
                                  f"{has['projection']}): it can only be written as it is; "
                                  f"{option} needs its model.npz")
        precision = header["precision"]
        desc = f"{header['n']}, D={header['D']}, m={header['m']}, precision {precision}, " \
               "written as exported (hdpg export of a blob)"
    else:
        from hdpg.modelio import load_model
        arrays, meta = load_model(model_path)
        precision = precision or "int16"
        blob = build_blob(arrays, meta, precision, critic=critic,
                          projection=projection or "stored")
        desc = (f"{meta.get('env_id')}: n={blob_dims(blob)}, precision {precision}, "
                f"{meta.get('num_timesteps')} steps")
    if fmt == "bin":
        data = blob
    elif fmt == "c":
        data = c_source(blob, name, header=os.fspath(out).endswith(".h"), comment=desc).encode()
    else:
        raise ExportError(f"format must be bin or c, not {fmt!r}")
    try:
        write_bytes(out, data, overwrite=force)
    except FileExistsError:
        raise FileExistsError(f"{out} exists (use --force to overwrite)") from None
    return len(blob)


def read_blob(path):
    """The bytes of ``path`` when it starts with the blob's magic, else None (a
    model.npz, or a path that load_model will say is wrong)."""
    try:
        with open(path, "rb") as f:
            if f.read(len(MAGIC)) != MAGIC:
                return None
            return MAGIC + f.read()
    except OSError:
        return None


def blob_dims(blob):
    """'n, D, m' of a blob's header (for messages)."""
    n, D, m = struct.unpack_from("<III", blob, 16)
    return f"{n}, D={D}, m={m}"
