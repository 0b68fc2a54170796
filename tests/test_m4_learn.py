"""A Cortex-M4 learns, bit for bit with the host: `make -s -C csrc m4-learn SEED=S
STEPS=N` (csrc/embed/main_m4_learn.c under qemu-system-arm's netduinoplus2) prints
the lines of `make -s -C csrc pendulum-learn SEED=S STEPS=N` (the same run,
csrc/envs/pendulum_learn.c, on the host), from an image within the issue's budget:
data + bss + stack <= 128 KB, flash <= 256 KB, no heap, a stack reserve above the
deepest call chain. A short run here (three updates); the full 150k-step run is a
benchmark (bench/bench_embedded.py --learn, README "Learning on a Cortex-M4").
Also: the line formatter, which writes without stdio, is printf's "%lld %.3f"; and
the learned policy leaves the board: `OUT=FILE` writes the model blob
(csrc/hdpg_model.h), the same bytes on the host and on the board, which `hdpg info`
and csrc/build/hdpg_run read, and the M4 act image (`make m4-run`) runs with the
host's actions once `hdpg export` has made it C. A Cortex-M3 with no FPU learns too:
`make m3-learn PRECISION=int16` (qemu's mps2-an385, -mfloat-abi=soft) prints the same
lines and writes the same blob."""
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from embedded_models import deepest_stack

CSRC = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "csrc")
needs_cc = pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None,
                              reason="needs make and a C compiler")
MISSING = [t for t in ("arm-none-eabi-gcc", "arm-none-eabi-nm", "qemu-system-arm")
           if shutil.which(t) is None]
needs_arm = pytest.mark.skipif(bool(MISSING), reason=f"needs {', '.join(MISSING)} (apt-get "
                               "install gcc-arm-none-eabi libnewlib-arm-none-eabi "
                               "qemu-system-arm)")
SEED, STEPS = 3, 1500


def make(build, *args, timeout=300):
    r = subprocess.run(["make", "-s", "-C", CSRC, f"BUILD={build}", *args],
                       capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stdout + r.stderr
    return r


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    """The host's run (and libhdpg.a, in the build folder)."""
    build = tmp_path_factory.mktemp("pendulum-learn")
    return build, make(build, "pendulum-learn", f"SEED={SEED}", f"STEPS={STEPS}", "CFLAGS=-O1")


@pytest.fixture(scope="module")
def board(tmp_path_factory):
    build = tmp_path_factory.mktemp("m4-learn")
    r = make(build, "m4-learn", f"SEED={SEED}", f"STEPS={STEPS}")
    return build, r


@pytest.fixture(scope="module")
def host16(host):
    """The host's int16 run (the library of the float32 run's build)."""
    return make(host[0], "pendulum-learn", f"SEED={SEED}", f"STEPS={STEPS}", "CFLAGS=-O1",
                "PRECISION=int16", f"OUT={host[0] / 'host16.bin'}")


@pytest.fixture(scope="module")
def board16(tmp_path_factory):
    build = tmp_path_factory.mktemp("m4-learn-int16")
    return build, make(build, "m4-learn", f"SEED={SEED}", f"STEPS={STEPS}", "PRECISION=int16",
                       f"OUT={build / 'board16.bin'}")


@pytest.fixture(scope="module")
def board3(tmp_path_factory):
    """The int16 run on the Cortex-M3 (no FPU)."""
    build = tmp_path_factory.mktemp("m3-learn-int16")
    return build, make(build, "m3-learn", f"SEED={SEED}", f"STEPS={STEPS}", "PRECISION=int16",
                       f"OUT={build / 'board3.bin'}")


def image_sizes(folder):
    """{section: bytes} of arm-none-eabi-size -A, RAM and flash as the budget counts them."""
    sizes = {m.group(1): int(m.group(2)) for m in
             re.finditer(r"^(\.[\w.]+)\s+(\d+)\s+\d+", (folder / "size.txt").read_text(), re.M)}
    ram = sizes.get(".data", 0) + sizes.get(".bss", 0) + sizes[".stack"]
    flash = sizes[".text"] + sizes.get(".ARM.exidx", 0) + sizes.get(".data", 0)
    return sizes, ram, flash


@needs_arm
def test_the_int16_board_prints_the_hosts_lines(board16, host16, host):
    build, r = board16
    assert r.stderr == ""
    assert r.stdout == host16.stdout                    # bit for bit, line for line
    assert r.stdout != host[1].stdout                   # another learner than float32's
    steps = [int(line.split()[0]) for line in r.stdout.splitlines()]
    assert steps == [500, 1000, 1500]


@needs_arm
def test_the_int16_image_fits_its_budget(board16):
    """RAM <= 64 KB (data + bss + stack, no heap), flash <= 128 KB."""
    build, _ = board16
    sizes, ram, flash = image_sizes(build / "m4-learn-int16")
    assert ram <= 64 * 1024 and flash <= 128 * 1024, sizes
    elf = next((build / "m4-learn-int16").glob("hdpg_m4_learn_*.elf"))
    symbols = set(subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True,
                                 text=True, check=True).stdout.split())
    assert not symbols & {"malloc", "_malloc_r", "_sbrk", "_sbrk_r", "free"}
    chain, path = deepest_stack(build / "m4-learn-int16")
    assert "hdpg_learn_update" in path and chain + 1024 <= sizes[".stack"], (chain, path)


@needs_arm
def test_the_board_prints_the_hosts_lines(board, host):
    build, r = board
    assert r.stderr == ""
    assert r.stdout == host[1].stdout                   # bit for bit, line for line
    steps = [int(line.split()[0]) for line in r.stdout.splitlines()]
    assert steps == [500, 1000, 1500]


@needs_arm
def test_the_image_fits_the_board(board):
    build, _ = board
    sizes = {m.group(1): int(m.group(2)) for m in
             re.finditer(r"^(\.[\w.]+)\s+(\d+)\s+\d+", (build / "m4-learn" / "size.txt")
                         .read_text(), re.M)}
    ram = sizes.get(".data", 0) + sizes.get(".bss", 0) + sizes[".stack"]
    flash = sizes[".text"] + sizes.get(".ARM.exidx", 0) + sizes.get(".data", 0)
    assert ram <= 128 * 1024 and flash <= 256 * 1024, sizes
    elf = next((build / "m4-learn").glob("hdpg_m4_learn_*.elf"))
    symbols = set(subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True,
                                 text=True, check=True).stdout.split())
    assert not symbols & {"malloc", "_malloc_r", "_sbrk", "_sbrk_r", "free"}   # no heap
    # the reserve covers the deepest chain of GCC's call graph with 1 KB to spare for
    # the frames it cannot see (libgcc's soft-float helpers, libm, calls by pointer)
    chain, path = deepest_stack(build / "m4-learn")
    assert "hdpg_learn_update" in path and chain + 1024 <= sizes[".stack"], (chain, path)


@needs_cc
def test_the_line_is_printfs(host, tmp_path):
    """hdpg_pendulum_learn_line against glibc's printf("%lld %.3f\\n") on ties,
    near-ties, the means' range and beyond, zeros and the special values."""
    rng = np.random.default_rng(0)
    values = [0.0, -0.0, 0.0005, -0.0005, 0.0015, 0.0025, 1.0005, -147.3835, -1e-300, 5e-324,
              2.0 ** 52 + 1, -(2.0 ** 60), 123456789.0125, float("nan"), 2.0 ** 53 - 0.5]
    values += list(rng.uniform(-3300, 0, 2000)) + list(np.round(rng.uniform(-3300, 0, 500), 4))
    values += list(rng.uniform(-3300, 0, 500) * 10.0 ** rng.integers(-8, 12, 500))
    src = tmp_path / "line.c"
    src.write_text(r'''
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "pendulum_learn.h"
int main(int argc, char **argv) {
    int bad = 0;
    for (int i = 1; i < argc; i++) {
        const double v = strtod(argv[i], NULL);
        char want[64], got[HDPG_PENDULUM_LEARN_LINE];
        snprintf(want, sizeof want, "%lld %.3f\n", (long long)(i * 500), v);
        hdpg_pendulum_learn_line(got, i * 500, v);
        if (strcmp(want, got) != 0) {
            printf("%s -> %s", want, got);
            bad++;
        }
    }
    printf("%d bad\n", bad);
    return bad != 0;
}
''')
    exe = tmp_path / "line"
    subprocess.run(["cc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror",
                    f"-I{os.path.join(CSRC, 'envs')}", str(src),
                    os.path.join(CSRC, "envs", "pendulum_learn.c"),
                    os.path.join(CSRC, "envs", "pendulum.c"), str(host[0] / "libhdpg.a"),
                    "-lm", "-o", str(exe)], check=True, capture_output=True)
    r = subprocess.run([str(exe), *(repr(float(v)) for v in values)], capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stdout
    nan = subprocess.run([str(exe), "nan"], capture_output=True, text=True).stdout
    assert nan == "0 bad\n"


def run_blob(build, blob, observations):
    """csrc/build/hdpg_run's actions for the observations (one line each)."""
    make(build, "run", "CFLAGS=-O1")
    text = "\n".join(" ".join(repr(float(v)) for v in o) for o in observations) + "\n"
    r = subprocess.run([str(build / "hdpg_run"), str(blob)], input=text, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return [float(line) for line in r.stdout.split()]


@needs_cc
def test_the_learned_policy_leaves_the_host(host, host16, tmp_path):
    """pendulum-learn OUT=FILE: a model blob the runtime and `hdpg info` read (the same lines
    printed); float32 too."""
    from click.testing import CliRunner

    from hdpg.cli.main import main
    from hdpg.export import parse_blob
    build = host[0]
    blob16 = build / "host16.bin"
    header, arrays = parse_blob(blob16.read_bytes())       # both CRCs checked
    assert (header["precision"], header["n"], header["m"], header["D"]) == ("int16", 3, 1, 300)
    assert header["critic"] and header["bounds"] and not header["generated"]
    assert list(arrays["act_low"]) == [-2.0] and list(arrays["act_high"]) == [2.0]
    r = CliRunner().invoke(main, ["info", str(blob16), "--json"])
    assert r.exit_code == 0, r.output
    assert '"precision": "int16"' in r.output and '"dim": 300' in r.output
    r32 = make(build, "pendulum-learn", f"SEED={SEED}", f"STEPS={STEPS}", "CFLAGS=-O1",
               f"OUT={tmp_path / 'host32.bin'}")
    assert r32.stdout == host[1].stdout                    # OUT changes no line
    h32, _ = parse_blob((tmp_path / "host32.bin").read_bytes())
    assert (h32["precision"], h32["D"]) == ("float32", 500)
    rng = np.random.default_rng(0)
    th = rng.uniform(-np.pi, np.pi, 16)
    obs = np.stack([np.cos(th), np.sin(th), rng.uniform(-8, 8, 16)], 1)
    for blob in (blob16, tmp_path / "host32.bin"):
        actions = run_blob(build, blob, obs)
        assert len(actions) == 16 and all(-2.0 <= a <= 2.0 for a in actions)
        assert len(set(actions)) > 1                       # a policy, not a constant


@needs_arm
def test_the_board_writes_the_hosts_blob(board16, host16, host):
    """m4-learn OUT=FILE writes through semihosting the bytes the host run wrote."""
    build, r = board16
    assert r.stdout == host16.stdout
    board_blob = (build / "board16.bin").read_bytes()
    assert board_blob == (host[0] / "host16.bin").read_bytes()


@needs_arm
def test_the_m3_learns_the_hosts_run_with_no_fpu(board3, host16, host):
    """m3-learn: the host's lines and blob from an image with no FPU instruction, the
    float left in the learner (Adam, the actor's float32 pass, the O(T) statistics, the
    env) done by libgcc's soft-float calls; within the int16 budget."""
    build, r = board3
    assert r.stderr == ""
    assert r.stdout == host16.stdout
    assert (build / "board3.bin").read_bytes() == (host[0] / "host16.bin").read_bytes()
    folder = build / "m3-learn-int16"
    sizes, ram, flash = image_sizes(folder)
    assert ram <= 64 * 1024 and flash <= 128 * 1024, sizes
    elf = next(folder.glob("hdpg_m3_learn_*.elf"))
    # every object linked (libc, libm and libgcc's soft-float routines too) is built for
    # v7-M with no FP unit: no Tag_FP_arch, no VFP register arguments; qemu's M3 has no
    # FPU either, so a VFP instruction run would have faulted (NOCP), not printed lines
    attrs = subprocess.run(["arm-none-eabi-readelf", "-A", str(elf)], capture_output=True,
                           text=True, check=True).stdout
    assert "Tag_CPU_arch: v7\n" in attrs and "Microcontroller" in attrs
    assert "Tag_FP_arch" not in attrs and "Tag_ABI_VFP_args" not in attrs
    text = subprocess.run(["arm-none-eabi-objdump", "-d", str(elf)], capture_output=True,
                          text=True, check=True).stdout
    assert "<__aeabi_fmul>:" in text and "<__aeabi_dmul>:" in text   # soft float instead
    symbols = set(subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True,
                                 text=True, check=True).stdout.split())
    assert not symbols & {"malloc", "_malloc_r", "_sbrk", "_sbrk_r", "free"}


@needs_arm
def test_the_learned_blob_acts_on_the_m4_as_on_the_host(board16, host, tmp_path):
    """The board's blob, made C by `hdpg export` (a blob is written as it is), linked
    into the M4 act image (`make m4-run`): the actions of csrc/build/hdpg_run on the
    same blob, line for line."""
    from click.testing import CliRunner

    from hdpg.cli.main import main
    build, _ = board16
    blob = build / "board16.bin"
    src = tmp_path / "board16_model.c"
    r = CliRunner().invoke(main, ["export", str(blob), "--format", "c", "-o", str(src)])
    assert r.exit_code == 0, r.output
    rng = np.random.default_rng(1)
    th = rng.uniform(-np.pi, np.pi, 12)
    obs = np.stack([np.cos(th), np.sin(th), rng.uniform(-8, 8, 12)], 1)
    want = run_blob(host[0], blob, obs)
    (tmp_path / "obs.txt").write_text(
        "\n".join(" ".join(repr(float(v)) for v in o) for o in obs) + "\n")
    r = make(tmp_path / "act", "m4-run", f"MODEL_C={src}", f"OBS={tmp_path / 'obs.txt'}",
             "M4_DIMS=-DOBS_DIM=3 -DACT_DIM=1")
    assert r.stderr == ""
    assert [float(line) for line in r.stdout.split()] == want
    assert len(set(want)) > 1
