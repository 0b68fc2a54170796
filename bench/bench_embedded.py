"""The embedded runtime's figures: host C act latency of an exported model
(hdpg_model_act, one observation, one thread) at D = 1500, int16 and float32,
the bare-metal Cortex-M4 footprint of int16 policies (arm-none-eabi-size
of `make -C csrc m4`: flash = .text + .data, RAM = .data + .bss + the stack
reserve; the stack reserve is checked against the deepest call chain of
GCC's -fcallgraph-info=su), and the cost of one act on the Cortex-M4.

    python bench/bench_embedded.py [--dims 1000 1500] [--latency-dim 1500] [--json]
    python bench/bench_embedded.py --learn [--precision float32|int16] [--board m4|m3] [--json]
                                                        # learning on the M4 / M3 (minutes)

The cost on the M4 is counted, not timed: the image of `make -C csrc m4-run`
runs under qemu-system-arm (netduinoplus2, a Cortex-M4F) with one guest
instruction per translation block and every block's execution logged
(``-singlestep -d exec,nochain``), so the log has one line per executed
instruction; the lines between the markers hdpg_m4_act_begin and
hdpg_m4_act_end (csrc/embed/main_m4_run.c) are one act's instructions, exact
(QEMU's wall time says nothing about the part). The cycle figure is an
estimate from that trace: each executed instruction, disassembled, costs the
Cortex-M4 TRM's cycles for its class (1; loads 2; branches 1 + 2 for the
pipeline refill, counted as if always taken; divides 2-12 counted as 8;
VDIV / VSQRT 14), with memory at zero wait states (at 168 MHz an STM32F4's
flash needs 5, hidden by its ART accelerator's prefetch and cache on
straight-line code, not on every branch): so a lower bound near the truth
for this loop-heavy code, not a measurement. Time = cycles / 168 MHz.

--learn: the cost of learning on the M4 instead (m4_learn_cost): the image of
`make -C csrc m4-learn PRECISION=...` (HDPG learns the C Pendulum, batch 500,
re-encoded; float32 at D = 500, int16 at D = 300), instructions per training step
counted from the same kind of trace over one batch and its update, cycles
estimated as above, the seconds 150,000 steps would take at 168 MHz, RAM and
flash. --json prints one line per run with instructions_per_step,
cycles_per_step, ram_bytes, flash_bytes and seconds_150k_at_168mhz.

Models are synthetic (hdpg.q15.synthetic.random_model magnitudes), n = 17, m = 6
(HalfCheetah / Walker2d sizes): the footprint and the latency depend on the
sizes only. Each is measured with H and B stored in the blob and generated on
the board (``hdpg export --projection generated``, a model with
``projection='hash'``). Goals: int16 act <= 5 us at D = 1500 on the host; D = 1000 and D = 1500 with
the critic int16 in <= 64 KB flash and <= 4 KB RAM on Cortex-M4. Learning
(--learn): int16 cycles per training step <= 1/5 of float32's.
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


def export(npz, out, precision, fmt="bin", critic=True, projection="stored"):
    from hdpg.export import export_model
    export_model(npz, out, precision=precision, fmt=fmt, force=True, critic=critic,
                 projection=projection)
    return out


def int16_model(tmp, name, D, projection):
    """A synthetic n = 17, m = 6 model (HalfCheetah / Walker2d sizes) whose H and B can be
    exported as ``projection`` (stored or generated)."""
    from embedded_models import synthetic_model
    kind = "hash" if projection == "generated" else "gaussian"
    return synthetic_model(os.path.join(tmp, f"{name}{D}_{projection}.npz"), n=17, D=D, m=6,
                           projection=kind)


def latency(tmp, D, reps):
    build = os.path.join(tmp, "host")
    sh(["make", "-C", CSRC, f"BUILD={build}", "CFLAGS=-O3"])
    exe = os.path.join(build, "bench_act")
    sh(["cc", "-std=c99", "-O3", "-Wall", "-Wextra", f"-I{CSRC}",
        os.path.join(CSRC, "embed", "bench_act.c"), os.path.join(build, "libhdpg.a"), "-lm",
        "-o", exe])
    out = {}
    for label, precision, projection in (("int16", "int16", "stored"),
                                         ("int16 generated", "int16", "generated"),
                                         ("float32", "float32", "stored")):
        npz = int16_model(tmp, "lat", D, projection)
        blob = export(npz, os.path.join(tmp, f"lat{D}_{precision}_{projection}.bin"), precision,
                      projection=projection)
        text = sh([exe, blob, str(reps)])
        out[label] = float(re.search(r"ns_per_act ([\d.]+)", text).group(1)) / 1000.0
    return out


def footprint(tmp, D, critic, projection="stored"):
    npz = int16_model(tmp, "fp", D, projection)
    tag = f"{D}{'' if critic else '_nocritic'}_{projection}"
    src = export(npz, os.path.join(tmp, f"fp{tag}.c"), "int16", "c", critic=critic,
                 projection=projection)
    build = os.path.join(tmp, f"m4_{tag}")
    # A roomy memory map, so that images over the goal still link and are measured.
    text = sh(["make", "-C", CSRC, f"BUILD={build}", "m4", f"MODEL_C={src}", "M4_FLASH=1M",
               "M4_RAM=128K"])
    sizes = {m.group(1): int(m.group(2))
             for m in re.finditer(r"^(\.\w+)\s+(\d+)\s+\d+", text, re.M)}
    from embedded_models import deepest_stack
    chain, _ = deepest_stack(os.path.join(build, "m4"))
    return {"D": D, "critic": critic, "projection": projection,
            "blob": _blob_size(npz, critic, projection),
            "flash": sizes[".text"] + sizes.get(".data", 0),
            "ram": sizes.get(".data", 0) + sizes.get(".bss", 0) + sizes[".stack"],
            "bss": sizes.get(".bss", 0), "stack_reserve": sizes[".stack"],
            "stack_chain": chain}


M4_MHZ = 168
PROJECTIONS = ("stored", "generated")   # hdpg export --projection


# The Cortex-M3's multiplies are slower than the M4's single-cycle MAC unit
# (Cortex-M3 TRM, "Processor instruction timings": MLA / MLS 2, SMULL / UMULL
# 3-5 counted as 4, SMLAL / UMLAL 4-7 counted as 5); the rest is as on the M4.
M3_CYCLES = {"mla": 2, "mls": 2, "smull": 4, "umull": 4, "smlal": 5, "umlal": 5}


def _cycles_of(mnemonic, core="m4"):
    """Estimated cycles of one executed instruction on the Cortex-M4 (or M3: its
    multiplies, M3_CYCLES) (see the docstring)."""
    op = mnemonic.split(".")[0]
    if core == "m3" and op in M3_CYCLES:
        return M3_CYCLES[op]
    if op in ("vdiv", "vsqrt"):
        return 14
    if op in ("sdiv", "udiv"):
        return 8
    if op.startswith(("b", "cb")) and op not in ("bic", "bics", "bfi", "bfc"):
        return 3
    if op.startswith(("ldr", "ldm", "pop", "vldr", "vldm", "vpop")):
        return 2
    return 1


# libgcc's software floating point (__aeabi_fmul, __adddf3, __fixunsdfsi, ...):
# what a core with no FPU (or with a single-precision one, for double) pays instead.
SOFT_FLOAT = re.compile(r"^__(aeabi_(c?[fd](add|sub|rsub|mul|div|neg|r?cmp\w*|2\w+)|u?[il]2[fd])"
                        r"|[a-z]*(sf|df)[a-z0-9]*)$")


def m4_act_cost(tmp, D, critic=True, projection="stored", observations=3):
    """Instructions (exact, from the emulator) and estimated cycles of one int16 act on
    the Cortex-M4 at D (n = 17, m = 6): per act over ``observations`` acts; None when
    qemu-system-arm or the arm toolchain is missing."""
    if not (shutil.which("qemu-system-arm") and shutil.which("arm-none-eabi-gcc")):
        return None
    import numpy as np
    npz = int16_model(tmp, "cost", D, projection)
    tag = f"{D}{'' if critic else '_nocritic'}_{projection}"
    src = export(npz, os.path.join(tmp, f"cost{tag}.c"), "int16", "c", critic=critic,
                 projection=projection)
    build = os.path.join(tmp, f"m4run_{tag}")
    obs = os.path.join(tmp, f"cost{tag}.txt")
    rng = np.random.default_rng(D)
    with open(obs, "w") as f:
        for row in rng.standard_normal((observations, 17)) * 2:
            f.write(" ".join(repr(float(v)) for v in row) + "\n")
    sh(["make", "-s", "-C", CSRC, f"BUILD={build}", f"MODEL_C={src}",
        os.path.join(build, "m4-run", "hdpg_m4_run.elf")])
    elf = os.path.join(build, "m4-run", "hdpg_m4_run.elf")
    symbols = dict(line.split()[::-2] for line in sh(["arm-none-eabi-nm", elf]).splitlines()
                   if line.split()[-1] in ("hdpg_m4_act_begin", "hdpg_m4_act_end"))
    begin, end = int(symbols["hdpg_m4_act_begin"], 16), int(symbols["hdpg_m4_act_end"], 16)
    mnemonic = {}
    for line in sh(["arm-none-eabi-objdump", "-d", elf]).splitlines():
        m = re.match(r"^\s*([0-9a-f]+):\s+(?:[0-9a-f]{4}\s?)+\s+(\S+)", line)
        if m:
            mnemonic[int(m.group(1), 16)] = m.group(2)
    cmd = ["qemu-system-arm", "-M", "netduinoplus2", "-nographic", "-monitor", "none",
           "-serial", "none", "-semihosting-config", "enable=on,target=native",
           "-singlestep", "-d", "exec,nochain", "-kernel", elf]
    pc_re = re.compile(r"\[[0-9a-f]+/([0-9a-f]+)/")
    acts, counting, counts = [], False, {}
    with open(obs) as stdin:
        proc = subprocess.Popen(cmd, stdin=stdin, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True)
        for line in proc.stderr:
            m = pc_re.search(line)
            if not m:
                continue
            pc = int(m.group(1), 16)
            if pc == begin:
                counting, counts = True, {}
            elif pc == end and counting:
                counting = False
                acts.append(counts)
            elif counting:
                counts[pc] = counts.get(pc, 0) + 1
        proc.wait()
    if proc.returncode != 0 or len(acts) != observations:
        raise SystemExit(f"the M4 image under qemu: exit {proc.returncode}, {len(acts)} acts")
    insns = [sum(c.values()) for c in acts]
    cycles = [sum(k * _cycles_of(mnemonic.get(pc, "?")) for pc, k in c.items()) for c in acts]
    return {"D": D, "critic": critic, "projection": projection,
            "instructions": int(np.median(insns)),
            "instructions_min": min(insns), "instructions_max": max(insns),
            "cycles_estimate": int(np.median(cycles)),
            "us_at_168mhz": float(np.median(cycles)) / M4_MHZ}


LEARN_STEPS = 150_000     # the learning run's length (within 150k steps)
LEARN_D = {"float32": 500, "int16": 300}      # csrc/envs/pendulum_learn.c's configs
# Wall time of one measurement on this machine's emulator (three batches traced),
# said before it starts.
LEARN_MINUTES = {"float32": "7-25", "int16": "4-8"}   # 7 min 21 s each here (2026-12-22)
# The learning images: make target, folder and image name stem, QEMU machine.
BOARDS = {"m4": ("m4-learn", "hdpg_m4_learn", "netduinoplus2"),
          "m3": ("m3-learn", "hdpg_m3_learn", "mps2-an385")}


def m4_learn_cost(tmp, seed=0, precision="float32", board="m4"):
    """Instructions (exact) and estimated cycles per training step of the Cortex-M4
    learning image (`make m4-learn`: HDPG learns the C Pendulum, D = 500, batch 500):
    one batch of env steps and its update, counted between the second and the third
    line the image prints (hdpg_m4_learn_emit), so the steady state, not the start.

    Counted as m4_act_cost counts an act, but per translation block: QEMU logs each
    block once as translated (``-d in_asm``: its instructions) and each execution
    (``-d exec,nochain``), so a block's instructions times its executions is exact
    (with ``-singlestep`` the log would have one line per instruction, 10^8 per
    batch). Also the flat profile (instructions by the function a block belongs to),
    the image's RAM and flash, and the seconds of LEARN_STEPS steps at 168 MHz. None
    when qemu-system-arm or the arm toolchain is missing.

    board="m3": the Cortex-M3 image (`make m3-learn`: no FPU, -mfloat-abi=soft, on
    qemu's mps2-an385), its cycles with the M3's multiply timings; for either board
    ``soft_float_share`` and ``soft_float_cycles_per_step`` say what libgcc's
    software floating point (SOFT_FLOAT) takes of it."""
    if not (shutil.which("qemu-system-arm") and shutil.which("arm-none-eabi-gcc")):
        return None
    target, stem, machine = BOARDS[board]
    build = os.path.join(tmp, f"{board}learn-{precision}")
    folder = os.path.join(build, f"{target}-int16" if precision == "int16" else target)
    steps = 3 * 500
    sh(["make", "-s", "-C", CSRC, f"BUILD={build}", f"{target}-elf", f"SEED={seed}",
        f"STEPS={steps}", f"PRECISION={precision}"])
    elf = os.path.join(folder, f"{stem}_s{seed}_n{steps}.elf")
    emit = next(int(line.split()[0], 16) for line in sh(["arm-none-eabi-nm", elf]).splitlines()
                if line.split()[-1] == "hdpg_m4_learn_emit")
    sizes = {m.group(1): int(m.group(2)) for m in re.finditer(
        r"^(\.[\w.]+)\s+(\d+)\s+\d+", open(os.path.join(folder, "size.txt")).read(),
        re.M)}
    cmd = ["qemu-system-arm", "-M", machine, "-nographic", "-monitor", "none",
           "-serial", "none", "-semihosting-config", "enable=on,target=native",
           "-d", "in_asm,exec,nochain", "-kernel", elf]
    blocks = {}                  # pc -> (instructions, estimated cycles)
    cur_pc, cur_n, cur_c = None, 0, 0
    emits, insns, cycles, profile, profile_cycles = 0, 0, 0, {}, {}
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, bufsize=1 << 20)
    for line in proc.stderr:
        c0 = line[0]
        if c0 == "T":            # Trace 0: 0x... [flags/pc/cs_base/flags] symbol
            i = line.index("[")
            pc = int(line[i + 10:i + 18], 16)
            if pc == emit:
                emits += 1
                if emits == 3:
                    proc.kill()
                    break
            if emits == 2:
                n, c = blocks[pc]
                insns += n
                cycles += c
                sym = line[line.index("]") + 2:].strip()
                profile[sym] = profile.get(sym, 0) + n
                profile_cycles[sym] = profile_cycles.get(sym, 0) + c
        elif c0 == "0" and line[1] == "x":   # an instruction of the block being translated
            if cur_pc is None:
                cur_pc = int(line[2:10], 16)
            cur_n += 1
            cur_c += _cycles_of(line[24:].split()[0], board)
        elif cur_pc is not None:             # the block's end
            blocks[cur_pc] = (cur_n, cur_c)
            cur_pc, cur_n, cur_c = None, 0, 0
    proc.wait()
    if emits < 3:
        raise SystemExit(f"the {board} learning image under qemu: {emits} lines, "
                         f"exit {proc.returncode}")
    per_step = insns / 500
    cyc_step = cycles / 500
    soft = [k for k in profile if SOFT_FLOAT.match(k)]
    return {"board": board, "precision": precision, "D": LEARN_D[precision], "batch": 500,
            "instructions_per_step": per_step,
            "cycles_per_step": cyc_step,
            "us_per_step_at_168mhz": cyc_step / M4_MHZ,
            "seconds_150k_at_168mhz": cyc_step * LEARN_STEPS / (M4_MHZ * 1e6),
            "learn_steps": LEARN_STEPS,
            "ram_bytes": sizes.get(".data", 0) + sizes.get(".bss", 0) + sizes[".stack"],
            "flash_bytes": sizes[".text"] + sizes.get(".ARM.exidx", 0) + sizes.get(".data", 0),
            "bss": sizes.get(".bss", 0), "stack_reserve": sizes[".stack"],
            "soft_float_share": sum(profile[k] for k in soft) / insns,
            "soft_float_cycles_per_step": sum(profile_cycles[k] for k in soft) / 500,
            "profile": sorted(((k, v / insns) for k, v in profile.items()),
                              key=lambda kv: -kv[1])[:10]}


def _blob_size(npz, critic, projection):
    from hdpg.export import build_blob
    from hdpg.modelio import load_model
    arrays, meta = load_model(npz)
    return len(build_blob(arrays, meta, "int16", critic=critic, projection=projection))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dims", type=int, nargs="+", default=[1000, 1500])
    ap.add_argument("--latency-dim", type=int, default=1500)
    ap.add_argument("--reps", type=int, default=20000)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--learn", action="store_true",
                    help="only the cost of learning on the M4 (make m4-learn): instructions "
                         "per training step, counted over one batch; minutes of emulation")
    ap.add_argument("--precision", nargs="+", choices=("float32", "int16"),
                    default=["float32"], help="with --learn: the learners to measure")
    ap.add_argument("--board", choices=tuple(BOARDS), default="m4",
                    help="with --learn: the Cortex-M4 (make m4-learn) or the Cortex-M3 with "
                         "no FPU (make m3-learn)")
    args = ap.parse_args()
    if args.learn:
        print(f"measuring {', '.join(args.precision)} learning on the emulated "
              f"Cortex-{args.board.upper()}: "
              f"about {' + '.join(LEARN_MINUTES[p] for p in args.precision)} minutes",
              file=sys.stderr, flush=True)
        for precision in args.precision:
            tmp = tempfile.mkdtemp(prefix="hdpg-bench-embedded-")
            try:
                r = m4_learn_cost(tmp, precision=precision, board=args.board)
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
            if args.json:
                print(json.dumps(r), flush=True)
            elif r is None:
                print("Cortex-M4 learning cost: skipped (needs qemu-system-arm and "
                      "arm-none-eabi-gcc)")
                return
            else:
                print_learn(r)
        return
    tmp = tempfile.mkdtemp(prefix="hdpg-bench-embedded-")
    try:
        result = {"latency_us": latency(tmp, args.latency_dim, args.reps),
                  "latency_dim": args.latency_dim, "footprint": []}
        if shutil.which("arm-none-eabi-gcc") and shutil.which("arm-none-eabi-size"):
            for D in args.dims:
                for projection in PROJECTIONS:
                    for critic in (True, False):
                        result["footprint"].append(footprint(tmp, D, critic, projection))
        result["m4_act"] = [c for c in (m4_act_cost(tmp, D, projection=p) for D in args.dims
                                        for p in PROJECTIONS) if c]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if args.json:
        print(json.dumps(result))
        return
    lat = result["latency_us"]
    print(f"host C act latency (hdpg_model_act, n=17, m=6, D={args.latency_dim}, 1 thread):")
    print(f"  int16           {lat['int16']:.2f} us   (goal <= 5 us)")
    print(f"  int16 generated {lat['int16 generated']:.2f} us   (H and B regenerated per act)")
    print(f"  float32         {lat['float32']:.2f} us")
    if not result["footprint"]:
        print("Cortex-M4 footprint: skipped (no arm-none-eabi-gcc)")
        return
    print("\nCortex-M4 (-mcpu=cortex-m4 -mthumb -Os, no OS), int16, n=17, m=6:")
    print(f"  {'D':>5} {'projection':>10} {'critic':>6} {'model blob':>10} {'flash':>8} "
          f"{'RAM':>6} {'(bss + stack)':>14} {'deepest stack':>13}")
    for r in result["footprint"]:
        print(f"  {r['D']:>5} {r['projection']:>10} {'yes' if r['critic'] else 'no':>6} "
              f"{r['blob']:>10} {r['flash']:>8} {r['ram']:>6} {r['bss']:>6} + "
              f"{r['stack_reserve']:<5} {r['stack_chain']:>13}")
    print("  bytes; flash = .text + .data (code, cos table, model), RAM = .data + .bss + "
          "stack reserve; goal: flash <= 65536, RAM <= 4096 (D=1500 with critic)")
    if not result["m4_act"]:
        print("\nCortex-M4 act cost: skipped (needs qemu-system-arm and arm-none-eabi-gcc)")
        return
    print("\nOne int16 act on the Cortex-M4 (qemu-system-arm netduinoplus2; instructions counted "
          "from an instruction trace, cycles estimated, see the docstring):")
    print(f"  {'D':>5} {'projection':>10} {'instructions':>12} {'est. cycles':>12} "
          f"{'est. us @ 168 MHz':>18}")
    for r in result["m4_act"]:
        print(f"  {r['D']:>5} {r['projection']:>10} {r['instructions']:>12,} "
              f"{r['cycles_estimate']:>12,} {r['us_at_168mhz']:>18,.0f}")


def print_learn(r):
    target, _, machine = BOARDS[r["board"]]
    print(f"Learning Pendulum-v1 on the Cortex-{r['board'].upper()} (make {target} "
          f"PRECISION={r['precision']}: D = {r['D']}, batch {r['batch']}, re-encoded; "
          f"qemu-system-arm {machine}, instructions counted from its trace, cycles estimated "
          "as for an act):")
    print(f"  instructions per training step  {r['instructions_per_step']:>12,.0f}   "
          "(env step + act + observe + 1/500 of an update)")
    print(f"  est. cycles per training step   {r['cycles_per_step']:>12,.0f}   "
          f"= {r['us_per_step_at_168mhz']:,.0f} us at {M4_MHZ} MHz")
    print(f"  est. time for {r['learn_steps']:,} steps      {r['seconds_150k_at_168mhz']:>12,.0f} s"
          f"   ({r['seconds_150k_at_168mhz'] / 60:.1f} min)")
    print(f"  RAM {r['ram_bytes']:,} bytes (bss {r['bss']:,} + stack reserve "
          f"{r['stack_reserve']:,}), flash {r['flash_bytes']:,} bytes; no heap")
    print("  where the instructions go: " + ", ".join(f"{k} {v:.0%}" for k, v in r["profile"]))
    print(f"  software floating point (libgcc): {r['soft_float_share']:.0%} of the instructions, "
          f"{r['soft_float_cycles_per_step']:,.0f} est. cycles per step")


if __name__ == "__main__":
    main()
