"""csrc/ builds alone with make (no Python) and its C tests pass, also under
AddressSanitizer + UndefinedBehaviorSanitizer and with OpenMP."""
import os
import shutil
import subprocess

import pytest

CSRC = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "csrc")
pytestmark = pytest.mark.skipif(
    not os.path.isfile(os.path.join(CSRC, "Makefile")) or shutil.which("make") is None
    or shutil.which("cc") is None,
    reason="needs the source tree's csrc/, make and a C compiler")


def make(tmp_path, *args):
    return subprocess.run(["make", "-C", CSRC, f"BUILD={tmp_path}", *args],
                          capture_output=True, text=True, timeout=600)


def sanitizers_work(tmp_path):
    src = tmp_path / "probe.c"
    src.write_text("int main(void){return 0;}\n")
    r = subprocess.run(["cc", "-fsanitize=address,undefined", str(src),
                        "-o", str(tmp_path / "probe")], capture_output=True)
    return r.returncode == 0 and subprocess.run([str(tmp_path / "probe")]).returncode == 0


def test_c_library_builds_warning_free_and_tests_pass(tmp_path):
    r = make(tmp_path, "test", "CFLAGS=-O2 -Werror")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "test_kernels: all passed" in r.stdout


def test_c_tests_with_openmp(tmp_path):
    r = make(tmp_path, "test", "OPENMP=1")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "all passed (openmp=1," in r.stdout


def test_c_tests_under_asan_and_ubsan(tmp_path):
    if not sanitizers_work(tmp_path):
        pytest.skip("the C compiler has no working -fsanitize=address,undefined")
    r = make(tmp_path / "san", "test", "SANITIZE=1", "CFLAGS=-O1")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "test_kernels: all passed" in r.stdout


def test_the_avx512_path_source_on_avx2_gives_the_same_bits(tmp_path):
    """HDPG_AVX512_ON_AVX2 builds the avx512 path's source (16-float vectors, its block
    widths) for AVX2 and offers it wherever AVX2 runs, so that a machine without
    AVX-512 runs that path's sums and blocking: test_kernels then checks it against
    the default path bit for bit, and test_learn's updates run on it by default."""
    import platform
    if platform.machine() not in ("x86_64", "AMD64"):
        pytest.skip("x86-64 only")
    from hdpg import kernels
    if "avx2" not in kernels.simd_supported():
        pytest.skip("this CPU has no AVX2")
    r = make(tmp_path, "test", "CFLAGS=-O2 -Werror -DHDPG_AVX512_ON_AVX2")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "test_kernels: all passed (openmp=0, simd path avx512," in r.stdout
    assert "test_learn: all passed" in r.stdout


FAKE_CC = """#!/bin/sh
# A stand-in for arm-none-eabi-gcc: the output (-o) is the inputs' text, so the
# image shows which model and linker script went into it.
out=; prev=
for a in "$@"; do [ "$prev" = -o ] && out=$a; prev=$a; done
prev=
for a in "$@"; do
  [ "$prev" != -o ] && case $a in *.c|*.o|*.a|*.ld) cat "$a";; esac; prev=$a
done > "$out.tmp" && mv "$out.tmp" "$out"
"""


def test_the_board_image_follows_the_model_named_and_its_content_not_dates(tmp_path):
    """`make m4 MODEL_C=b.c` after an image of a.c rebuilds, also when b.c is
    older than the image, and so does a.c rewritten under its old date, or
    another memory map; the same command twice builds nothing."""
    cc = tmp_path / "fake-cc"
    cc.write_text(FAKE_CC)
    cc.chmod(0o755)
    build = tmp_path / "build"
    elf = build / "m4" / "hdpg_m4.elf"

    def m4(model, *args):
        r = make(build, "m4", f"MODEL_C={model}", f"M4_CC={cc}", "M4_SIZE=true", *args)
        assert r.returncode == 0, r.stdout + r.stderr
        return r.stdout

    old = 1_000_000_000  # 2001: older than any image built today
    a, b = tmp_path / "a.c", tmp_path / "b.c"
    b.write_text("/* model b */\n")
    os.utime(b, (old, old))
    a.write_text("/* model a */\n")
    m4(a)
    assert "model a" in elf.read_text()
    m4(b)
    assert "model b" in elf.read_text() and "model a" not in elf.read_text()
    a.write_text("/* model a, trained again */\n")
    os.utime(a, (old, old))
    m4(a)
    assert "trained again" in elf.read_text()
    assert "LENGTH = 64K" in elf.read_text()
    m4(a, "M4_FLASH=32K")
    assert "LENGTH = 32K" in elf.read_text()
    stamp = elf.stat().st_mtime_ns
    out = m4(a, "M4_FLASH=32K")
    assert str(cc) not in out and elf.stat().st_mtime_ns == stamp


def test_the_library_follows_the_flags_given(tmp_path):
    """`make CFLAGS=...` after a build with other flags compiles again: make's
    dates alone would keep the objects of the first flags."""
    r = make(tmp_path, "CFLAGS=-O0")
    assert r.returncode == 0, r.stdout + r.stderr
    r = make(tmp_path, "CFLAGS=-O0")
    assert " -c " not in r.stdout, r.stdout
    r = make(tmp_path, "CFLAGS=-O0 -DHDPG_PROBE_FLAG")
    assert r.returncode == 0, r.stdout + r.stderr
    sources = [f for f in os.listdir(CSRC)
               if f.endswith(".c") and not f.startswith(("test_", "run_", "main_"))]
    assert r.stdout.count("-DHDPG_PROBE_FLAG -c ") == len(sources)
