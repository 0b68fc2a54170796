"""The C runtime of an exported model against `hdpg predict`: the host runner
hdpg_run (int16 and float32 bit-identical), the linked-in C array, the
runner's errors; cross builds for aarch64 and armhf run under qemu-user
(bit-identical int16), the bare-metal Cortex-M4 images of a D = 1000 int16
HalfCheetah-sized policy and of a D = 1500 Walker2d-sized one with its
projection generated on the board (critic included) link into 64 KB of flash
and 4 KB of RAM, and the Cortex-M4 image of `make m4-run` runs trained
HalfCheetah and Walker2d policies (stored and generated projection) under
qemu-system-arm with the host's actions, line for line. The cross / bare-metal
tests are skipped when their tools are not installed."""
import os
import re
import shutil
import subprocess

import numpy as np
import pytest
from click.testing import CliRunner

from embedded_models import (deepest_stack, env_observations, obs_text, observations,
                             synthetic_model, trained_model)
from hdpg.cli.main import main

CSRC = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "csrc")
pytestmark = pytest.mark.skipif(
    not os.path.isfile(os.path.join(CSRC, "Makefile")) or shutil.which("make") is None
    or shutil.which("cc") is None, reason="needs the source tree's csrc/, make and a C compiler")

CROSS = {  # name: (compiler, archiver, qemu-user)
    "aarch64": ("aarch64-linux-gnu-gcc", "aarch64-linux-gnu-ar", "qemu-aarch64"),
    "armhf": ("arm-linux-gnueabihf-gcc", "arm-linux-gnueabihf-ar", "qemu-arm"),
}


def cli(*args, input=None):
    r = CliRunner().invoke(main, [str(a) for a in args], input=input)
    assert r.exit_code == 0, r.output
    return r.output


def make(build, *args):
    r = subprocess.run(["make", "-C", CSRC, f"BUILD={build}", *args], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    return r.stdout


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """Models (trained pendulum, synthetic HalfCheetah-sized), their exports,
    observations, the `hdpg predict` lines, and the host runner."""
    d = tmp_path_factory.mktemp("embedded")
    models = {
        "pendulum": (trained_model(d / "pendulum.npz"), 4, 0.5),
        # C scaled so that about a third of the action means leave [-1, 1]
        "cheetah": (synthetic_model(d / "cheetah.npz", n=17, D=1000, m=6, mu_scale=3.0), 17, 3.0),
        # Walker2d-sized, H and B from the hash generator (exported both ways)
        "walker_hash": (synthetic_model(d / "walker_hash.npz", n=17, D=1500, m=6, mu_scale=3.0,
                                        projection="hash"), 17, 3.0),
    }
    out = {"dir": d, "models": {}}
    for name, (path, n, scale) in models.items():
        obs = observations(n, 300, seed=len(name), scale=scale)
        text = obs_text(obs)
        entry = {"npz": path, "obs": text}
        for precision in ("int16", "float32"):
            blob = d / f"{name}_{precision}.bin"
            cli("export", path, "--precision", precision, "-o", blob)
            entry[precision] = blob
            entry["predict_" + precision] = cli("predict", path, "--precision", precision,
                                                input=text)
        if name.endswith("_hash"):
            entry["int16_generated"] = d / f"{name}_int16_generated.bin"
            cli("export", path, "--projection", "generated", "-o", entry["int16_generated"])
        out["models"][name] = entry
    make(d / "host", "run", "CFLAGS=-O2 -Werror")
    out["runner"] = [str(d / "host" / "hdpg_run")]
    return out


def run_c(cmd, blob, text, check=True):
    r = subprocess.run(cmd + [str(blob)], input=text, capture_output=True, text=True, timeout=120)
    if check:
        assert r.returncode == 0, r.stderr
    return r


def assert_float32_close(c_out, py_out):
    c = np.array([[float(v) for v in l.split()] for l in c_out.splitlines()])
    p = np.array([[float(v) for v in l.split()] for l in py_out.splitlines()])
    assert c.shape == p.shape and c.shape[0] == 300
    np.testing.assert_allclose(c, p, rtol=0, atol=1e-5)


MODELS = ["pendulum", "cheetah", "walker_hash"]


@pytest.mark.parametrize("name", MODELS)
def test_host_runner_matches_predict(work, name):
    e = work["models"][name]
    out = run_c(work["runner"], e["int16"], e["obs"]).stdout
    assert out.count("\n") == 300
    assert out == e["predict_int16"]                      # bit for bit, line for line
    assert_float32_close(run_c(work["runner"], e["float32"], e["obs"]).stdout,
                         e["predict_float32"])


def test_host_runner_with_a_generated_projection_matches_predict(work):
    """A blob without H and B: the runtime regenerates them and acts as `hdpg predict`."""
    e = work["models"]["walker_hash"]
    assert e["int16_generated"].stat().st_size < e["int16"].stat().st_size - 2 * 17 * 1500
    out = run_c(work["runner"], e["int16_generated"], e["obs"]).stdout
    assert out.count("\n") == 300
    assert out == e["predict_int16"]


@pytest.mark.parametrize("name", MODELS)
def test_host_runner_float32_is_bit_identical(work, name):
    """The float32 runtime streams the act kernel's own helpers over D (csrc/model.c),
    so its actions are `hdpg predict --precision float32`'s, line for line."""
    e = work["models"][name]
    out = run_c(work["runner"], e["float32"], e["obs"]).stdout
    assert out.count("\n") == 300
    assert out == e["predict_float32"]


def test_clipping_is_exercised(work):
    vals = np.array([[float(v) for v in l.split()]
                     for l in work["models"]["cheetah"]["predict_int16"].splitlines()])
    at_bound = np.mean(np.abs(vals) == 1.0)
    assert 0.1 < at_bound < 0.9, at_bound


def test_runner_errors_like_predict(work):
    e = work["models"]["pendulum"]
    cases = [("0 1 2\n", "3 values; the model expects observations of 4"),
             ("0 1 x 2\n", "'x' is not a number"),
             ("0 nan 0 0\n", "observation holds NaN or inf"),
             ("0 1e999 0 0\n", "observation holds NaN or inf"),
             ("0 0x10 0 0\n", "'0x10' is not a number"),   # strtod's hex: refused by both
             ("0 1_000 0 0\n", "'1_000' is not a number")]  # Python's float(): refused by both
    for text, msg in cases:
        r = run_c(work["runner"], e["int16"], "0 0 0 0\n\n" + text, check=False)
        assert r.returncode == 1 and f"line 3: {msg}" in r.stderr, (text, r.stderr)
        assert r.stdout.count("\n") == 1                 # the good line came out first
        p = CliRunner().invoke(main, ["predict", str(e["npz"]), "--precision", "int16"],
                               input="0 0 0 0\n\n" + text)
        assert p.exit_code == 1 and f"line 3: {msg}" in p.output, (text, p.output)
    blob = bytearray(e["int16"].read_bytes())
    blob[-5] ^= 0x10
    bad = work["dir"] / "corrupt.bin"
    bad.write_bytes(bytes(blob))
    r = run_c(work["runner"], bad, "0 0 0 0\n", check=False)
    assert r.returncode == 1 and "checksum" in r.stderr and r.stdout == ""
    r = run_c(work["runner"], work["dir"] / "absent.bin", "", check=False)
    assert r.returncode == 1 and "cannot read" in r.stderr
    assert subprocess.run(work["runner"], capture_output=True).returncode == 2


def test_linked_in_c_array(work, tmp_path):
    """`--format c` compiled into a program: the same action as hdpg_run."""
    e = work["models"]["cheetah"]
    src = tmp_path / "policy.c"
    cli("export", e["npz"], "--precision", "int16", "--format", "c", "--name", "policy", "-o", src)
    main_c = tmp_path / "main.c"
    main_c.write_text(r'''
#include <stdio.h>
#include "hdpg_model.h"
extern const uint64_t policy[];
extern const size_t policy_size;
int main(void) {
    hdpg_model model;
    static uint64_t work[HDPG_MODEL_WORK_WORDS_Q15(17, 6)];
    double obs[17], a[6];
    hdpg_status st = hdpg_model_load(&model, policy, policy_size);
    if (st != HDPG_OK) { printf("%s\n", hdpg_status_str(st)); return 1; }
    for (int k = 0; k < 17; k++) obs[k] = 0.25 * k - 2.0;
    if (hdpg_model_act(a, NULL, work, sizeof work, &model, obs) != HDPG_OK) return 1;
    for (int j = 0; j < 6; j++) printf(j ? " %.9g" : "%.9g", a[j]);
    printf("\n");
    return 0;
}
''')
    exe = tmp_path / "linked"
    lib = work["dir"] / "host" / "libhdpg.a"
    subprocess.run(["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", f"-I{CSRC}",
                    str(main_c), str(src), str(lib), "-lm", "-o", str(exe)], check=True)
    got = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    obs = " ".join(repr(0.25 * k - 2.0) for k in range(17)) + "\n"
    assert got == run_c(work["runner"], e["int16"], obs).stdout
    assert got == cli("predict", e["npz"], "--precision", "int16", input=obs)


@pytest.mark.parametrize("arch", sorted(CROSS))
def test_cross_build_under_qemu_is_bit_identical(work, arch):
    cc, ar, qemu = CROSS[arch]
    if shutil.which(cc) is None or shutil.which(qemu) is None:
        pytest.skip(f"needs {cc} and {qemu} (apt-get install gcc-{cc[:-4]} qemu-user)")
    build = work["dir"] / arch
    make(build, "run", f"CC={cc}", f"AR={ar}", "STATIC=1", "CFLAGS=-O2 -Werror")
    runner = [qemu, str(build / "hdpg_run")]
    for e in work["models"].values():
        assert run_c(runner, e["int16"], e["obs"]).stdout == e["predict_int16"]
        if "int16_generated" in e:   # the generator on this ISA (armhf: USADA8)
            assert run_c(runner, e["int16_generated"], e["obs"]).stdout == e["predict_int16"]
        assert_float32_close(run_c(runner, e["float32"], e["obs"]).stdout, e["predict_float32"])


@pytest.mark.parametrize("arch", sorted(CROSS))
def test_the_learner_gives_the_same_state_on_every_isa(tmp_path, arch):
    """csrc/test_learn.c's three updates in float32 and in int16 leave the same bytes of
    learner state on aarch64 and armhf (under qemu-user) as on this machine."""
    cc, ar, qemu = CROSS[arch]
    if shutil.which(cc) is None or shutil.which(qemu) is None:
        pytest.skip(f"needs {cc} and {qemu} (apt-get install gcc-{cc[:-4]} qemu-user)")
    lines = []
    for build, extra, prefix in ((tmp_path / "host", [], []),
                                 (tmp_path / arch, [f"CC={cc}", f"AR={ar}", "STATIC=1"], [qemu])):
        make(build, str(build / "test_learn"), "CFLAGS=-O2 -Werror", *extra)
        r = subprocess.run(prefix + [str(build / "test_learn")], capture_output=True, text=True,
                           timeout=300)
        assert r.returncode == 0, r.stdout + r.stderr
        lines.append([ln for ln in r.stdout.splitlines() if "digest" in ln])
    assert len(lines[0]) == 2 and lines[0] == lines[1]


@pytest.mark.parametrize("name, projection", [("cheetah", "stored"),
                                              ("walker_hash", "generated")])
def test_cortex_m4_image_fits_64k_flash_4k_ram(work, tmp_path, name, projection):
    """HalfCheetah-sized at D = 1000 with H and B stored; Walker2d-sized at D = 1500
    (issue 13) with them generated; both with the critic."""
    if shutil.which("arm-none-eabi-gcc") is None or shutil.which("arm-none-eabi-size") is None:
        pytest.skip("needs gcc-arm-none-eabi")
    e = work["models"][name]
    src = tmp_path / "policy.c"
    cli("export", e["npz"], "--precision", "int16", "--format", "c", "--projection", projection,
        "-o", src)
    # The memory map is 64K / 4K: the link itself fails when the image does not fit.
    out = make(tmp_path / "m4", "m4", f"MODEL_C={src}", "M4_FLASH=64K", "M4_RAM=4K")
    sizes = {m.group(1): int(m.group(2))
             for m in re.finditer(r"^(\.\w+)\s+(\d+)\s+\d+", out, re.M)}
    flash = sizes[".text"] + sizes.get(".data", 0)
    ram = sizes.get(".data", 0) + sizes.get(".bss", 0) + sizes[".stack"]
    blob = e["int16" if projection == "stored" else "int16_generated"].stat().st_size
    assert blob < flash <= 64 * 1024, sizes
    assert ram <= 4 * 1024, sizes
    # the stack reserve covers the deepest call chain GCC's call graph shows,
    # plus 128 bytes for the frameless leaves it cannot see (libgcc soft-float)
    chain, path = deepest_stack(tmp_path / "m4" / "m4")
    assert "hdpg_model_act" in path and chain + 128 <= sizes[".stack"], (chain, path, sizes)


@pytest.mark.parametrize("env_id, dim, projection", [("HalfCheetah-v4", 1000, "stored"),
                                                    ("Walker2d-v4", 1500, "stored"),
                                                    ("Walker2d-v4", 1500, "generated")])
def test_cortex_m4_under_qemu_prints_the_host_actions(tmp_path, monkeypatch, env_id, dim,
                                                      projection):
    """`make -s -C csrc m4-run MODEL_C=... OBS=...`, run from the repository root with
    paths relative to it, prints one action line per observation line and nothing
    else, equal to `hdpg predict --precision int16` (the int16 model is bit-exact);
    also with H and B generated on the board from a model trained with
    projection='hash'."""
    missing = [t for t in ("arm-none-eabi-gcc", "qemu-system-arm") if shutil.which(t) is None]
    if missing:
        pytest.skip(f"needs {' and '.join(missing)} (apt-get install gcc-arm-none-eabi "
                    f"libnewlib-arm-none-eabi qemu-system-arm)")
    npz = trained_model(tmp_path / "model.npz", steps=3000, dim=dim, env_id=env_id,
                        projection="hash" if projection == "generated" else "gaussian")
    src = tmp_path / "policy.c"
    cli("export", npz, "--precision", "int16", "--format", "c", "--projection", projection,
        "-o", src)
    obs = env_observations(env_id, 200, seed=1)
    obs[:5] *= 50.0  # beyond the normaliser's clip
    text = obs_text(obs)
    (tmp_path / "obs.txt").write_text(text.replace("\n", "\n\n", 1))  # a blank line is skipped
    want = cli("predict", npz, "--precision", "int16", input=text)
    root = os.path.dirname(CSRC)
    monkeypatch.chdir(root)
    rel = os.path.relpath(tmp_path, root)
    r = subprocess.run(["make", "-s", "-C", "csrc", "m4-run", f"BUILD={tmp_path / 'build'}",
                        f"MODEL_C={rel}/policy.c", f"OBS={rel}/obs.txt"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout == want
    assert len(r.stdout.splitlines()) == 200


FIRMWARE_FILES = {  # docs/embedding.md, "Which files to compile"; csrc/hdpg_model.h
    "int16": (["model.c", "q15.c", "q15_table.c", "q15_avx2.c", "util.c"],
              ["-DHDPG_MODEL_NO_F32", "-DHDPG_Q15_COMPACT"]),
    "float32": (["model.c", "q15.c", "q15_table.c", "q15_avx2.c", "util.c", "encode.c"], []),
}


@pytest.mark.parametrize("precision", ["int16", "float32"])
def test_the_documented_file_lists_build_a_runner(work, tmp_path, precision):
    """The files docs/embedding.md names, alone, link the runner, and it acts as
    `hdpg predict` (int16 bit for bit; float32 within rounding)."""
    files, defines = FIRMWARE_FILES[precision]
    exe = tmp_path / "runner"
    r = subprocess.run(["cc", "-std=c99", "-O2", "-fno-math-errno", "-fno-trapping-math",
                        *defines, os.path.join(CSRC, "run_hdpg.c"),
                        *(os.path.join(CSRC, f) for f in files), "-lm", "-o", str(exe)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    e = work["models"]["cheetah"]
    out = run_c([str(exe)], e[precision], e["obs"]).stdout
    if precision == "int16":
        assert out == e["predict_int16"]
    else:
        assert_float32_close(out, e["predict_float32"])


def test_the_documented_work_buffer_size():
    """docs/embedding.md's work-buffer figure is hdpg_model_work_bytes for n = 17, m = 6."""
    doc = open(os.path.join(os.path.dirname(CSRC), "docs", "embedding.md")).read()
    stated = {int(x) for x in re.findall(r"(\d+) bytes for n ?= ?17, m ?= ?6(?:\)| \(int16\))",
                                         doc)}
    src = """#include <stdio.h>
#include "hdpg_model.h"
int main(void) { printf("%zu", (size_t)HDPG_MODEL_WORK_BYTES_Q15(17, 6)); return 0; }
"""
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        c = os.path.join(d, "w.c")
        open(c, "w").write(src)
        subprocess.run(["cc", f"-I{CSRC}", c, "-o", os.path.join(d, "w")], check=True)
        size = int(subprocess.run([os.path.join(d, "w")], capture_output=True, text=True,
                                  check=True).stdout)
    assert stated == {size}, (stated, size)
