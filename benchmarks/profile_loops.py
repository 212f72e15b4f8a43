"""Where the engine's time goes, instruction by instruction, on a machine without performance counters.

    python benchmarks/profile_loops.py [--L 64] [--members 16] [--noise] [--threads 1]
                                       [--backend sweep] [--seconds 6] [--annotate 1] [--json]

A KVM guest often exposes no hardware counters (``perf stat``: not supported), but the kernel's
software clock still interrupts the process at a fixed rate: ``perf record -e cpu-clock`` gives the
instruction pointer of each interrupted instant. Numba's machine code has no symbols, so the script
copies the hot code out of the running process with ``gdb`` (``dump binary memory``) and
disassembles it with ``objdump``; each sample is then attributed to its instruction, and the
instructions to their loops (a loop: the instructions between a backward jump and its target).

Prints, for the hottest loops, the share of the samples, the instruction count, the 512-bit
floating-point operations, loads and stores per iteration; with ``--annotate K`` the K hottest loops
instruction by instruction with their samples. Needs ``perf`` (Debian: linux-perf), ``gdb`` and
``objdump`` (binutils) on the PATH, and permission to attach to a child process (root, or
``ptrace_scope`` 0). A sample lands on the instruction after the one the core was stuck on, as a
rule, so read the counts per loop, and per instruction only as a hint. The child runs the engine
case on ``--threads`` threads; with one thread the samples are those of one core.
"""

from __future__ import annotations

import argparse
import bisect
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

CHILD = r"""
import sys
from myometrium import bench
from myometrium.engine import simulate
L, members, noise, backend = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3] == "1", sys.argv[4]
simulate(bench._config(L, members, noise, 20), backend=backend)  # compile (or load the cache)
print("ready", flush=True)
while True:
    simulate(bench._config(L, members, noise, 2000), backend=backend)
"""

_INSN = re.compile(r"\s*([0-9a-f]+):\t[0-9a-f ]+\t(.*)")
_JUMP = re.compile(r"j\w+\s+(0x[0-9a-f]+)")
_FP = re.compile(r"v(add|sub|mul|div|fmadd|fmsub|fnmadd|fnmsub|max|min|sqrt)\w*pd\b")


def _need(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        sys.exit(f"profile_loops: '{tool}' is not on the PATH (needs perf, gdb and objdump)")
    return path


def _sample(args, tmp: Path) -> tuple[list[int], list[Path]]:
    """Run the case in a child, sample it, copy its hot code; returns (ips, disassemblies)."""
    env = dict(os.environ, NUMBA_NUM_THREADS=str(args.threads))
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(args.L), str(args.members), "1" if args.noise else "0",
         args.backend], stdout=subprocess.PIPE, env=env, text=True)
    regions = []
    try:
        if child.stdout.readline().strip() != "ready":
            sys.exit("profile_loops: the engine case did not start (see the error above)")
        time.sleep(1.0)
        data = tmp / "perf.data"
        subprocess.run([_need("perf"), "record", "-q", "-e", "cpu-clock", "-F", "1000",
                        "-p", str(child.pid), "-o", str(data), "--", "sleep", str(args.seconds)],
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        out = subprocess.run([_need("perf"), "script", "-i", str(data), "-F", "ip"],
                             check=True, capture_output=True, text=True).stdout
        ips = [int(x, 16) for x in out.split()]
        if not ips:
            sys.exit("profile_loops: perf recorded no samples")
        # each megabyte of address space with >= 1% of the samples: the JIT code being run (and
        # whatever else is hot); copied out of the process while it still runs
        for mb, n in Counter(ip >> 20 for ip in ips).most_common():
            if n < 0.01 * len(ips):
                break
            hot = [ip for ip in ips if ip >> 20 == mb]
            lo, hi = min(hot) - 256, max(hot) + 256
            code = tmp / f"code{len(regions)}.bin"
            subprocess.run([_need("gdb"), "-p", str(child.pid), "-batch", "-ex",
                            f"dump binary memory {code} {lo:#x} {hi:#x}"],
                           check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            regions.append((code, lo))
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    dis = []
    for code, lo in regions:
        if not code.exists():
            continue  # gdb could not read it (not mapped any more)
        dis.append(code.with_suffix(".dis"))
        with open(dis[-1], "w") as fh:
            subprocess.run([_need("objdump"), "-D", "-b", "binary", "-m", "i386:x86-64",
                            f"--adjust-vma={lo:#x}", str(code)], check=True, stdout=fh)
    return ips, dis


def _loops(ins: list[tuple[int, str]], cnt: Counter) -> list[dict]:
    """Innermost loops (no other loop inside), by samples."""
    addrs = [a for a, _ in ins]
    spans = []
    for i, (a, t) in enumerate(ins):
        m = _JUMP.match(t)
        if m:
            tgt = int(m.group(1), 16)
            if tgt < a and a - tgt < 8192:
                spans.append((bisect.bisect_left(addrs, tgt), i))
    spans = [s for s in spans
             if not any(o != s and s[0] <= o[0] and o[1] <= s[1] and (o[1] - o[0]) < (s[1] - s[0])
                        for o in spans)]
    # innermost spans that overlap without one containing the other are one loop with two
    # back-edges (a branch inside the body, a rotated entry): merged
    merged = []
    for j, i in sorted(spans):
        if merged and j <= merged[-1][1]:
            merged[-1] = (min(j, merged[-1][0]), max(i, merged[-1][1]))
        else:
            merged.append((j, i))
    out = []
    for j, i in merged:
        body = [t for _, t in ins[j:i + 1]]
        out.append({
            "start": hex(ins[j][0]), "end": hex(ins[i][0]), "first": j, "last": i,
            "samples": sum(cnt[k] for k in range(j, i + 1)),
            "instructions": len(body),
            "fp_512": sum(1 for t in body if "zmm" in t and _FP.match(t)),
            "loads": sum(1 for t in body if re.search(r"\)\s*(\{1to8\})?,\s*%[xyz]mm", t)),
            "stores": sum(1 for t in body if re.match(r"vmov\w*\s+%[xyz]mm\d+(\{%k\d\})?,\s*-?\w*\(", t)),
        })
    return sorted(out, key=lambda d: -d["samples"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--L", type=int, default=64)
    ap.add_argument("--members", type=int, default=16)
    ap.add_argument("--noise", action="store_true")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--backend", default="sweep")
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--top", type=int, default=8)
    ap.add_argument("--annotate", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    for tool in ("perf", "gdb", "objdump"):
        _need(tool)
    with tempfile.TemporaryDirectory(prefix="myo_prof_") as t:
        ips, dis = _sample(args, Path(t))
        ins = []
        for path in dis:
            for line in open(path):
                m = _INSN.match(line)
                if m:
                    ins.append((int(m.group(1), 16), m.group(2).strip()))
    ins.sort()
    addrs = [a for a, _ in ins]
    per_ip = Counter(ips)
    cnt = Counter()
    for ip, n in per_ip.items():
        i = bisect.bisect_right(addrs, ip) - 1
        if 0 <= i < len(ins) and ip - addrs[i] < 16:
            cnt[i] += n
    total = len(ips)
    loops = _loops(ins, cnt)
    in_loops = sum(d["samples"] for d in loops)
    report = {"case": vars(args), "samples": total, "samples_in_code_copied": sum(cnt.values()),
              "loops": [dict(d, share=d["samples"] / total) for d in loops[:args.top]],
              "share_in_innermost_loops": in_loops / total}
    if args.json:
        print(json.dumps({**report, "loops": [{k: v for k, v in d.items() if k not in ("first", "last")}
                                              for d in report["loops"]]}, indent=1))
        return
    print(f"{total} samples ({args.seconds:g} s at 1 kHz, {args.threads} thread(s)); "
          f"{in_loops / total:.1%} in innermost loops, "
          f"{1 - sum(cnt.values()) / total:.1%} in code not copied (less than 1% a megabyte)")
    print(f"{'share':>6} {'instr':>5} {'fp512':>5} {'loads':>5} {'stores':>6}  address")
    for d in report["loops"]:
        print(f"{d['share']:6.1%} {d['instructions']:5d} {d['fp_512']:5d} {d['loads']:5d} "
              f"{d['stores']:6d}  {d['start']}-{d['end']}")
    for d in report["loops"][:args.annotate]:
        print(f"\nloop {d['start']}: {d['share']:.1%} of the samples")
        for k in range(d["first"], d["last"] + 1):
            print(f"{cnt[k]:6d}  {ins[k][1]}")


if __name__ == "__main__":
    main()
