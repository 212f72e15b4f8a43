"""``bench --device cuda``: site-steps per second of the ``"cuda"`` backend beside the CPU backend,
and the device's memory-bandwidth bound for the kernel, measured in one run.

The cases are the engine's production shapes on a GPU: L = 64 with 16, 256 and 1,024 members and
L = 256 with 16 members, noisy, with the window sums on (a whole-run analysis window). The bound
is the device's copy bandwidth (a device-to-device copy of 1 GiB, timed; the peak from the
memory clock and bus width beside it where the device reports them) divided by the kernel's bytes
per site-step (:func:`myometrium.kernels.cuda.bytes_per_site_step`).
"""

from __future__ import annotations

import time

import numba

from .backends import cuda_unavailable
from .bench import _config, machine
from .engine import simulate
from .errors import ParameterError
from .params import IntegrationParams

#: (name, L, members)
CASES = (("L64_x16", 64, 16), ("L64_x256", 64, 256), ("L64_x1024", 64, 1024), ("L256_x16", 256, 16))


def _rate(L: int, members: int, steps: int, backend: str) -> float:
    cfg = _config(L, members, True, steps)
    cfg = cfg.replace(integration=IntegrationParams(dt=0.1, steps=steps, equilibration=0))
    ds = simulate(cfg, backend=backend, chunk=steps)
    return float(ds.attrs["site_steps"]) / float(ds.attrs["wall_s"])


def device_bandwidth() -> dict:
    """The device: name, copy bandwidth measured (bytes/s; read + write of a 1 GiB copy, best of 5)
    and the peak from its attributes (None where not reported)."""
    from numba import cuda

    dev = cuda.get_current_device()
    n = (1 << 30) // 8
    a = cuda.device_array(n)
    b = cuda.device_array(n)
    b.copy_to_device(a)  # warm
    cuda.synchronize()
    best = 0.0
    for _ in range(5):
        t0 = time.perf_counter()
        b.copy_to_device(a)
        cuda.synchronize()
        best = max(best, 2 * 8 * n / (time.perf_counter() - t0))
    try:
        peak = 2 * dev.MEMORY_CLOCK_RATE * 1e3 * dev.GLOBAL_MEMORY_BUS_WIDTH / 8
    except Exception:  # noqa: BLE001 - attribute not reported by this driver
        peak = None
    name = dev.name.decode() if isinstance(dev.name, bytes) else str(dev.name)
    return {"name": name, "copy_bytes_per_s": best, "peak_bytes_per_s": peak}


def run_cuda_benchmarks(quick: bool = False, rounds: int = 3) -> dict:
    """Every case on the GPU and on the CPU backend (best over ``rounds``), and the bound."""
    why = cuda_unavailable()
    if why is not None:
        raise ParameterError("--device", f"'cuda' only where it can run: {why}", "cuda")
    if isinstance(rounds, bool) or not isinstance(rounds, int) or rounds < 1:
        raise ParameterError("rounds", "an integer >= 1", rounds)
    from .kernels import cuda as KC

    gpu_steps, cpu_steps = (20, 4) if quick else (400, 20)
    simulate(_config(8, 2, True, 4), backend="cpu", chunk=4)  # compile outside the timings
    bw = None if KC.simulated() else device_bandwidth()
    default = KC.KERNEL
    bps = {k: KC.bytes_per_site_step(window=True, kernel=k) for k in ("tiled", "stages")}
    cases = []
    try:
        for kern in ("tiled", "stages"):
            KC.KERNEL = kern
            simulate(_config(8, 2, True, 4), backend="cuda", chunk=4)  # compile
        for name, L, members in CASES:
            if quick:
                L, members = min(L, 8), min(members, 2)
            case = {"name": name, "L": L, "members": members}
            for kern in ("tiled", "stages"):
                KC.KERNEL = kern
                g = max(_rate(L, members, gpu_steps, "cuda") for _ in range(rounds))
                case[f"cuda_{kern}_site_steps_per_s"] = g
                if bw is not None:
                    case[f"cuda_{kern}_fraction_of_bandwidth_bound"] = g / (bw["copy_bytes_per_s"] / bps[kern])
            case["cuda_site_steps_per_s"] = case[f"cuda_{default}_site_steps_per_s"]
            c = max(_rate(L, members, cpu_steps, "cpu") for _ in range(rounds))
            case["cpu_site_steps_per_s"] = c
            case["speedup"] = case["cuda_site_steps_per_s"] / c
            if bw is not None:
                case["fraction_of_bandwidth_bound"] = case[f"cuda_{default}_fraction_of_bandwidth_bound"]
            cases.append(case)
    finally:
        KC.KERNEL = default
    res = {"cases": cases, "kernel": default, "bytes_per_site_step": bps[default],
           "bytes_per_site_step_by_kernel": bps, "simulated": KC.simulated(),
           "machine": machine() | {"numba_threads": numba.get_num_threads()}}
    if bw is not None:
        res["device"] = bw
        res["bandwidth_bound_site_steps_per_s"] = bw["copy_bytes_per_s"] / bps[default]
        res["bandwidth_bound_by_kernel"] = {k: bw["copy_bytes_per_s"] / v for k, v in bps.items()}
        if bw["peak_bytes_per_s"]:
            res["peak_bandwidth_bound_site_steps_per_s"] = bw["peak_bytes_per_s"] / bps[default]
    return res


__all__ = ["CASES", "device_bandwidth", "run_cuda_benchmarks"]
