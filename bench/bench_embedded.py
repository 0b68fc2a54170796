"""The embedded runtime's figures: host C act latency of an exported model
(hdpg_model_act, one observation, one thread) at D = 1500, int16 and float32,
and the bare-metal Cortex-M4 footprint of int16 policies (arm-none-eabi-size
of `make -C csrc m4`: flash = .text + .data, RAM = .data + .bss + the stack
reserve; the stack reserve is checked against the deepest call chain of
GCC's -fcallgraph-info=su).

    python bench/bench_embedded.py [--dims 1000 1500] [--latency-dim 1500] [--json]

Models are synthetic (hdpg.q15.synthetic.random_model magnitudes), n = 17, m = 6
(HalfCheetah / Walker2d sizes): the footprint and the latency depend on the
sizes only. Goals (issue 5): int16 act <= 5 us at D = 1500; D = 1000 int16
<= 64 KB flash and <= 4 KB RAM on Cortex-M4.
"""
import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
CSRC = os.path.join(ROOT, "csrc")
sys.path.insert(0, os.path.join(ROOT, "tests"))


def sh(cmd, **kw):
    r = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(map(str, cmd))} failed:\n{r.stdout}\n{r.stderr}")
    return r.stdout


def export(npz, out, precision, fmt="bin", critic=True):
    from hdpg.export import export_model
    export_model(npz, out, precision=precision, fmt=fmt, force=True, critic=critic)
    return out


def latency(tmp, D, reps):
    from embedded_models import synthetic_model
    build = os.path.join(tmp, "host")
    sh(["make", "-C", CSRC, f"BUILD={build}", "CFLAGS=-O3"])
    exe = os.path.join(build, "bench_act")
    sh(["cc", "-std=c99", "-O3", "-Wall", "-Wextra", f"-I{CSRC}",
        os.path.join(CSRC, "embed", "bench_act.c"), os.path.join(build, "libhdpg.a"), "-lm",
        "-o", exe])
    npz = synthetic_model(os.path.join(tmp, f"lat{D}.npz"), n=17, D=D, m=6)
    out = {}
    for precision in ("int16", "float32"):
        blob = export(npz, os.path.join(tmp, f"lat{D}_{precision}.bin"), precision)
        text = sh([exe, blob, str(reps)])
        out[precision] = float(re.search(r"ns_per_act ([\d.]+)", text).group(1)) / 1000.0
    return out


def footprint(tmp, D, critic):
    from embedded_models import synthetic_model
    npz = synthetic_model(os.path.join(tmp, f"fp{D}.npz"), n=17, D=D, m=6)
    tag = f"{D}{'' if critic else '_nocritic'}"
    src = export(npz, os.path.join(tmp, f"fp{tag}.c"), "int16", "c", critic=critic)
    build = os.path.join(tmp, f"m4_{tag}")
    # A roomy memory map, so that images over the goal still link and are measured.
    text = sh(["make", "-C", CSRC, f"BUILD={build}", "m4", f"MODEL_C={src}", "M4_FLASH=1M",
               "M4_RAM=128K"])
    sizes = {m.group(1): int(m.group(2))
             for m in re.finditer(r"^(\.\w+)\s+(\d+)\s+\d+", text, re.M)}
    from embedded_models import deepest_stack
    chain, _ = deepest_stack(os.path.join(build, "m4"))
    return {"D": D, "critic": critic, "blob": _blob_size(npz, tmp, critic),
            "flash": sizes[".text"] + sizes.get(".data", 0),
            "ram": sizes.get(".data", 0) + sizes.get(".bss", 0) + sizes[".stack"],
            "bss": sizes.get(".bss", 0), "stack_reserve": sizes[".stack"],
            "stack_chain": chain}


def _blob_size(npz, tmp, critic):
    from hdpg.export import build_blob
    from hdpg.modelio import load_model
    arrays, meta = load_model(npz)
    return len(build_blob(arrays, meta, "int16", critic=critic))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dims", type=int, nargs="+", default=[1000, 1500])
    ap.add_argument("--latency-dim", type=int, default=1500)
    ap.add_argument("--reps", type=int, default=20000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="hdpg-bench-embedded-")
    try:
        result = {"latency_us": latency(tmp, args.latency_dim, args.reps),
                  "latency_dim": args.latency_dim, "footprint": []}
        if shutil.which("arm-none-eabi-gcc") and shutil.which("arm-none-eabi-size"):
            for D in args.dims:
                for critic in (True, False):
                    result["footprint"].append(footprint(tmp, D, critic))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if args.json:
        print(json.dumps(result))
        return
    lat = result["latency_us"]
    print(f"host C act latency (hdpg_model_act, n=17, m=6, D={args.latency_dim}, 1 thread):")
    print(f"  int16   {lat['int16']:.2f} us   (goal <= 5 us)")
    print(f"  float32 {lat['float32']:.2f} us")
    if not result["footprint"]:
        print("Cortex-M4 footprint: skipped (no arm-none-eabi-gcc)")
        return
    print("\nCortex-M4 (-mcpu=cortex-m4 -mthumb -Os, no OS), int16, n=17, m=6:")
    print(f"  {'D':>5} {'critic':>6} {'model blob':>10} {'flash':>8} {'RAM':>6} "
          f"{'(bss + stack)':>14} {'deepest stack':>13}")
    for r in result["footprint"]:
        print(f"  {r['D']:>5} {'yes' if r['critic'] else 'no':>6} {r['blob']:>10} "
              f"{r['flash']:>8} {r['ram']:>6} {r['bss']:>6} + {r['stack_reserve']:<5} "
              f"{r['stack_chain']:>13}")
    print("  bytes; flash = .text + .data (code, cos table, model), RAM = .data + .bss + "
          "stack reserve; goal for D=1000: flash <= 65536, RAM <= 4096")


if __name__ == "__main__":
    main()
