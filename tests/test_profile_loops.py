"""The loop attribution of benchmarks/profile_loops.py (its sampling needs perf and gdb; the
attribution is plain code, tested here on a hand-made disassembly)."""

from __future__ import annotations

import importlib.util
from collections import Counter
from pathlib import Path

spec = importlib.util.spec_from_file_location(
    "profile_loops", Path(__file__).parents[1] / "benchmarks" / "profile_loops.py")
profile_loops = importlib.util.module_from_spec(spec)
spec.loader.exec_module(profile_loops)

# an outer loop (0x100-0x140) around an inner one (0x110-0x130) with two back-edges (a branch
# inside the body), as LLVM lays out a vector loop with a select
INS = [
    (0x100, "mov    %rax,%rbx"),
    (0x110, "vmovupd 0x40(%rax,%r11,1),%zmm1"),
    (0x116, "vfmadd213pd (%rsi,%r11,1),%zmm9,%zmm1"),
    (0x11c, "vaddpd %zmm1,%zmm2,%zmm3"),
    (0x122, "vmovupd %zmm3,(%r15,%r11,1)"),
    (0x128, "jbe    0x110"),
    (0x12e, "vmovupd 0x0(%rbp,%r11,1),%zmm18{%k1}{z}"),
    (0x130, "jmp    0x116"),
    (0x136, "add    $0x1,%rcx"),
    (0x140, "jne    0x100"),
]


def test_innermost_loop_with_two_back_edges_is_one_loop():
    cnt = Counter({1: 5, 2: 3, 4: 2, 6: 1, 8: 7})
    loops = profile_loops._loops(INS, cnt)
    inner = loops[0]
    assert (inner["start"], inner["end"]) == ("0x110", "0x130")  # both back-edges merged
    assert inner["samples"] == 5 + 3 + 2 + 1  # the outer loop's own instruction (0x136) not counted
    assert inner["instructions"] == 7
    assert inner["fp_512"] == 2  # vfmadd213pd, vaddpd on zmm
    assert inner["loads"] == 3  # two loads into zmm, one folded into the FMA
    assert inner["stores"] == 1
    assert len(loops) == 1  # the outer loop contains another: not innermost
