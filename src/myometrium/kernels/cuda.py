"""The CUDA kernel of the lattice (backend ``"cuda"``): one GPU thread per site and member.

Private: call :func:`myometrium.engine.simulate` with ``backend="cuda"``. Importing this module
imports ``numba.cuda`` (the optional ``numba-cuda`` package); :mod:`myometrium.backends` imports it
only when the backend is used.

Why Numba-CUDA: the physics and the CPU kernels are Numba already, and Numba-CUDA compiles the same
``@njit`` functions for the device. The kernel below is only indexing: every value it computes comes
from the functions the CPU kernels call, so there is no second copy of Eq. (1) or of the integrator:

* the RK4 stages :func:`.rk4.stage_first`, :func:`.rk4.stage_mid`, :func:`.rk4.stage_last` (which
  call :func:`myometrium.model.equations.drift`) and the Laplacian :func:`.rk4.laplacian`;
* the delay ring buffer's read, :func:`.lattice.delay_nodes` and :func:`.lattice._lagrange4`;
* the noise: the counter-based generator's word hash and float32 Box--Muller
  (:func:`.rng.normal_pair_seeded`); the 64-bit step seeds are computed on the host by
  :func:`.rng.seed_halves` and handed over per chunk with the gain table.

Two kernels, the same arithmetic (:data:`KERNEL` picks; the tests run both against the CPU):

* ``"tiled"`` (:func:`tiled_kernel`, the default): one launch a step; a block owns a tile of
  16 x 16 sites of one member and recomputes a halo of 4 sites, so that the four RK4 stages run
  from one read of the state with only ``__syncthreads`` between them (V's stage values in shared
  memory, the rest in registers); the state is double-buffered in device memory.
* ``"stages"`` (:func:`stage_kernel`): one launch a stage over a grid of (sites, members), the
  launch boundary as the barrier the stencil needs; stage values in device memory.

The last stage also applies the noise increment, checks the guard |V| < vmax (first bad step and
lowest bad site per member by atomic minima), writes V into the delay ring buffer, adds to the
window sums (s1, s2, smu2) and records V and mu at the recording stride. A member that diverged or
is inactive returns at once.

Device layout: slot-major, ``D[slot, b, i]`` with the slots of :mod:`.layout` (a warp reads 32
consecutive sites of one member: coalesced), ring buffer ``H[j, b, i]``. State and window sums
stay on the device for the whole run; per chunk the host sends the gain table, the step seeds and
the active flags, and receives the state, the window sums, the recorded frames and the status.

Floating point: the device evaluates the same IEEE expressions with the same explicit fused
multiply-adds. NVVM contracts a separate multiply and add into one fused operation by default
(``-fma=1``), which the CPU never does (no fast-math), so the kernel is compiled with contraction
off (:func:`exact_fp`); division and square root are the correctly rounded ``div.rn``/``sqrt.rn``
and the generator's transcendentals are polynomials, so the device is expected to give the CPU's
bits (checked on hardware by ``benchmarks/gpu_check.sh``). Under Numba's CUDA simulator the
kernel runs the CPU-compiled functions, so there the results are the CPU's bits.

References
----------
Ferro, Somazzi & Sornette, Eq. (1).
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
from numba import cuda, njit

from ..model.equations import P_DT, P_SIGMA, P_VMAX, P_VT
from .lattice import _lagrange4, delay_nodes
from .layout import (
    S_AG,
    S_AMU,
    S_AV,
    S_AVP,
    S_C,
    S_G,
    S_MU,
    S_NP,
    S_S1,
    S_S2,
    S_SA,
    S_SB,
    S_SG,
    S_SMU,
    S_SMU2,
    S_SVP,
    S_V,
    S_VP,
    S_VREF,
    STATUS_DIVERGED,
)
from .rk4 import laplacian, stage_first, stage_last, stage_mid
from .rng import normal_pair_seeded, seed_halves, words_seeded

#: Threads per block (sites of one member per block; a member is grid row blockIdx.y).
THREADS = 128
#: Members of one batch: the grid's second dimension (one row of blocks per member).
MAX_MEMBERS = 65535
#: "No bad step/site yet" in the device's divergence report.
NONE = np.int64(2**62)
#: The window sums' slots, copied back at each chunk end with the state.
SUM_SLOTS = (S_VREF, S_SMU2 + 1)


def bytes_per_site_step(window: bool = True, delayed: bool = False, kernel: str | None = None) -> int:
    """Bytes of global memory one site-step moves at least (float64), each value counted once
    (the stencil's neighbours and the fused kernel's halo re-reads come from cache).

    ``"tiled"`` (:func:`tiled_kernel`): reads the state and the two coefficients (6), writes the
    state (4): 10 doubles. ``"stages"`` (:func:`stage_kernel`): stage 1 reads 6 (V, g, Vp, mu,
    n_p C_r, c gamma), writes 8 (4 accumulators, 4 stage values); stages 2 and 3 read 14 (stage
    values, accumulators, state, coefficients), write 8; stage 4 reads 14, writes 4: 76 doubles.
    Both: the window sums add 4 reads and 3 writes, the delay 3 x 4 reads of the ring buffer (the
    fused kernel: the same) and 1 write. Divided into the device's bandwidth it is the kernel's
    memory-bound rate."""
    kernel = KERNEL if kernel is None else kernel
    d = (10 if kernel == "tiled" else 76) + (7 if window else 0) + (13 if delayed else 0)
    return 8 * d


def simulated() -> bool:
    """Whether ``numba.cuda`` is Numba's CUDA simulator (``NUMBA_ENABLE_CUDASIM=1``)."""
    from numba import config

    return bool(config.ENABLE_CUDASIM)


@contextlib.contextmanager
def exact_fp():
    """Compile CUDA kernels inside this block without NVVM's multiply-add contraction (``-fma=0``;
    NVVM's default contracts, giving results the CPU backend does not). Numba-CUDA exposes no
    per-kernel option for it, so the block passes it to NVVM's compile call; explicit
    :func:`myometrium._numerics.fma` calls stay fused."""
    if simulated():
        yield
        return
    from numba.cuda.cudadrv import nvvm

    orig = nvvm.compile_ir

    def compile_ir(llvmir, **options):
        if not options.get("fastmath"):
            options.setdefault("fma", False)
        return orig(llvmir, **options)

    nvvm.compile_ir = compile_ir
    try:
        yield
    finally:
        nvvm.compile_ir = orig


@njit(cache=True)
def seed_table(keys, stream, k0, n, lo, hi):
    """lo[b, j], hi[b, j] = the seed halves of (keys[b], stream, k0 + j) (:func:`.rng.seed_halves`)."""
    for b in range(keys.shape[0]):
        for j in range(n):
            lo[b, j], hi[b, j] = seed_halves(keys[b], stream, k0 + j)


@cuda.jit(device=True, inline=True)
def _delayed(H, k, tau_steps, c, b, i):
    """V(t_k - tau + c h) at site i of member b, read from the ring buffer as the CPU kernels do."""
    initial, i0, i1, i2, i3, u = delay_nodes(k, tau_steps, c, H.shape[0])
    if initial:
        return H[0, b, i]
    return _lagrange4(H[i0, b, i], H[i1, b, i], H[i2, b, i], H[i3, b, i], u)


@cuda.jit(device=True, inline=True)
def _noise(slo, shi, j, b, i, n):
    """The N(0, 1) sample of site i (of n) at chunk step j: the cos branch of pair i for i < P =
    ceil(n / 2), else the sin branch of pair i - P (:mod:`.rng`)."""
    P = (n + 1) // 2
    if i < P:
        return normal_pair_seeded(slo[b, j], shi[b, j], i)[0]
    return normal_pair_seeded(slo[b, j], shi[b, j], i - P)[1]


@cuda.jit
def stage_kernel(stage, D, H, L, k, k0, tau_steps, alpha, slo, shi, prm, active, bad_step, bad_site,
                 acc_on, rec_stride, recV, recMu, rec_mu_on):
    """RK4 stage ``stage`` (0..3) of global step k at every site of every active member; the last
    stage also does the step's noise, guard, delay buffer, window sums and recording."""
    i = cuda.blockIdx.x * cuda.blockDim.x + cuda.threadIdx.x
    b = cuda.blockIdx.y
    n = L * L
    if i >= n or not active[b] or bad_step[b] != NONE:
        return
    y = i // L
    x = i - y * L
    ym = y - 1 if y > 0 else L - 1
    yp = y + 1 if y < L - 1 else 0
    xm = x - 1 if x > 0 else L - 1
    xp = x + 1 if x < L - 1 else 0
    up = ym * L + x
    down = yp * L + x
    left = y * L + xm
    right = y * L + xp
    j = k - k0
    h = prm[P_DT]
    VT = prm[P_VT]
    delayed = tau_steps > 0.0
    npc = D[S_NP, b, i]
    cg = D[S_C, b, i]
    if stage == 0:
        v = D[S_V, b, i]
        lap = laplacian(D[S_V, b, up], D[S_V, b, down], D[S_V, b, left], D[S_V, b, right], v)
        r = (_delayed(H, k, tau_steps, 0.0, b, i) if delayed else v) - VT
        (D[S_AV, b, i], D[S_AG, b, i], D[S_AVP, b, i], D[S_AMU, b, i],
         D[S_SA, b, i], D[S_SG, b, i], D[S_SVP, b, i], D[S_SMU, b, i]) = stage_first(
            v, D[S_G, b, i], D[S_VP, b, i], D[S_MU, b, i], lap, npc, cg, alpha[b, 2 * j], r,
            0.5 * h, prm)
    elif stage == 1 or stage == 2:
        si = S_SA if stage == 1 else S_SB
        so = S_SB if stage == 1 else S_SA
        coef = 0.5 * h if stage == 1 else h
        v = D[si, b, i]
        lap = laplacian(D[si, b, up], D[si, b, down], D[si, b, left], D[si, b, right], v)
        r = (_delayed(H, k, tau_steps, 0.5, b, i) if delayed else v) - VT
        (D[S_AV, b, i], D[S_AG, b, i], D[S_AVP, b, i], D[S_AMU, b, i],
         D[so, b, i], D[S_SG, b, i], D[S_SVP, b, i], D[S_SMU, b, i]) = stage_mid(
            v, D[S_SG, b, i], D[S_SVP, b, i], D[S_SMU, b, i], lap, npc, cg, alpha[b, 2 * j + 1], r,
            coef, D[S_AV, b, i], D[S_AG, b, i], D[S_AVP, b, i], D[S_AMU, b, i],
            D[S_V, b, i], D[S_G, b, i], D[S_VP, b, i], D[S_MU, b, i], prm)
    else:
        sigma = prm[P_SIGMA]
        sq = sigma * math.sqrt(h)
        xi = _noise(slo, shi, j, b, i, n) if sigma != 0.0 else 0.0
        v = D[S_SA, b, i]
        lap = laplacian(D[S_SA, b, up], D[S_SA, b, down], D[S_SA, b, left], D[S_SA, b, right], v)
        r = (_delayed(H, k, tau_steps, 1.0, b, i) if delayed else v) - VT
        Vn, gn, pn, mn = stage_last(
            v, D[S_SG, b, i], D[S_SVP, b, i], D[S_SMU, b, i], lap, npc, cg, alpha[b, 2 * j + 2], r,
            h / 6.0, D[S_AV, b, i], D[S_AG, b, i], D[S_AVP, b, i], D[S_AMU, b, i],
            D[S_V, b, i], D[S_G, b, i], D[S_VP, b, i], D[S_MU, b, i], xi, sq, prm)
        D[S_V, b, i] = Vn
        D[S_G, b, i] = gn
        D[S_VP, b, i] = pn
        D[S_MU, b, i] = mn
        if not (abs(Vn) < prm[P_VMAX]):
            cuda.atomic.min(bad_step, b, k + 1)
            cuda.atomic.min(bad_site, b, i)
        if delayed:
            H[(k + 1) % H.shape[0], b, i] = Vn
        if acc_on:
            dv = Vn - D[S_VREF, b, i]
            D[S_S1, b, i] += dv
            D[S_S2, b, i] += dv * dv
            D[S_SMU2, b, i] += mn * mn
        if rec_stride > 0 and (k + 1) % rec_stride == 0:
            f = (k + 1) // rec_stride - k0 // rec_stride - 1
            recV[b, f, i] = Vn
            if rec_mu_on:
                recMu[b, f, i] = mn


#: The fused kernel's halo: four RK4 stages shrink the valid region by one site each.
HALO = 4
#: Side of the fused kernel's tile of owned sites (a block of (TILE + 2 HALO)^2 threads).
TILE = 16
#: Slot bases of the fused kernel's two state buffers: (V, g, Vp, mu) in slots 0..3 and, as the
#: stage slots are free there, in slots S_SA..S_SA + 3 (layout: S_SA, S_SB, S_SG, S_SVP).
STATE_BASES = (S_V, S_SA)
#: The kernel :class:`DeviceRun` uses: "tiled" (:func:`tiled_kernel`, one launch a step) or
#: "stages" (:func:`stage_kernel`, one launch a stage; the simpler of the two, kept as its check).
KERNEL = "tiled"
_TILED: dict = {}


def tiled_kernel(T: int):
    """The fused step kernel for tiles of T x T owned sites (compiled once per T).

    One launch is one step: a block loads the state of its tile and a halo of HALO sites (periodic
    wrap) from buffer ``src``, keeps the V stage values in shared memory and everything else of a
    site in registers, evaluates stage s on the sites HALO - s deep or more into the halo (the
    stencil then only reads values valid at stage s - 1; the halo's stages are recomputed, bit for
    bit as their owners compute them), and writes its owned sites' new state into buffer ``dst``
    (the state is double-buffered: other blocks still read the old one). The noise, guard, delay
    buffer, window sums and recording act on owned sites as in :func:`stage_kernel`. Global
    traffic per site-step is the state and coefficients read (halo re-reads mostly from cache), the
    state written and the window sums, instead of the four stage launches' stage values.
    """
    if T in _TILED:
        return _TILED[T]
    W = T + 2 * HALO
    # registers bounded so that a whole block is resident (the simulator takes no such option)
    opts = {} if simulated() else {"launch_bounds": W * W}

    @cuda.jit(**opts)
    def step_kernel(src, dst, D, H, L, ntx, k, k0, tau_steps, alpha, slo, shi, prm, active, bad_step,
                    bad_site, acc_on, rec_stride, recV, recMu, rec_mu_on):
        b = cuda.blockIdx.y
        if not active[b] or bad_step[b] != NONE:
            return  # uniform over the block: no thread waits at a barrier
        sh = cuda.shared.array((2, W, W), np.float64)
        tx = cuda.threadIdx.x
        ty = cuda.threadIdx.y
        gy = (cuda.blockIdx.x // ntx) * T + ty - HALO
        gx = (cuda.blockIdx.x % ntx) * T + tx - HALO
        y = (gy + HALO * L) % L
        x = (gx + HALO * L) % L
        i = y * L + x
        n = L * L
        j = k - k0
        h = prm[P_DT]
        VT = prm[P_VT]
        delayed = tau_steps > 0.0
        v = D[src, b, i]
        g = D[src + 1, b, i]
        p = D[src + 2, b, i]
        m = D[src + 3, b, i]
        npc = D[S_NP, b, i]
        cg = D[S_C, b, i]
        sh[0, ty, tx] = v
        cuda.syncthreads()
        aV = aG = aP = aM = sg = sp = sm = 0.0
        d = min(min(tx, W - 1 - tx), min(ty, W - 1 - ty))  # depth into the block
        if d >= 1:
            lap = laplacian(sh[0, ty - 1, tx], sh[0, ty + 1, tx], sh[0, ty, tx - 1], sh[0, ty, tx + 1], v)
            r = (_delayed(H, k, tau_steps, 0.0, b, i) if delayed else v) - VT
            aV, aG, aP, aM, sv, sg, sp, sm = stage_first(v, g, p, m, lap, npc, cg, alpha[b, 2 * j], r,
                                                         0.5 * h, prm)
            sh[1, ty, tx] = sv
        cuda.syncthreads()
        for st in range(1, 3):
            si = st % 2  # stage 2 reads buffer 1, stage 3 buffer 0
            if d >= st + 1:
                u = sh[si, ty, tx]
                lap = laplacian(sh[si, ty - 1, tx], sh[si, ty + 1, tx], sh[si, ty, tx - 1],
                                sh[si, ty, tx + 1], u)
                r = (_delayed(H, k, tau_steps, 0.5, b, i) if delayed else u) - VT
                aV, aG, aP, aM, sv, sg, sp, sm = stage_mid(
                    u, sg, sp, sm, lap, npc, cg, alpha[b, 2 * j + 1], r, 0.5 * h if st == 1 else h,
                    aV, aG, aP, aM, v, g, p, m, prm)
                sh[1 - si, ty, tx] = sv
            cuda.syncthreads()
        if d >= HALO and gy < L and gx < L:  # an owned site
            sigma = prm[P_SIGMA]
            sq = sigma * math.sqrt(h)
            xi = _noise(slo, shi, j, b, i, n) if sigma != 0.0 else 0.0
            u = sh[1, ty, tx]
            lap = laplacian(sh[1, ty - 1, tx], sh[1, ty + 1, tx], sh[1, ty, tx - 1], sh[1, ty, tx + 1], u)
            r = (_delayed(H, k, tau_steps, 1.0, b, i) if delayed else u) - VT
            Vn, gn, pn, mn = stage_last(u, sg, sp, sm, lap, npc, cg, alpha[b, 2 * j + 2], r, h / 6.0,
                                        aV, aG, aP, aM, v, g, p, m, xi, sq, prm)
            D[dst, b, i] = Vn
            D[dst + 1, b, i] = gn
            D[dst + 2, b, i] = pn
            D[dst + 3, b, i] = mn
            if not (abs(Vn) < prm[P_VMAX]):
                cuda.atomic.min(bad_step, b, k + 1)
                cuda.atomic.min(bad_site, b, i)
            if delayed:
                H[(k + 1) % H.shape[0], b, i] = Vn
            if acc_on:
                dv = Vn - D[S_VREF, b, i]
                D[S_S1, b, i] += dv
                D[S_S2, b, i] += dv * dv
                D[S_SMU2, b, i] += mn * mn
            if rec_stride > 0 and (k + 1) % rec_stride == 0:
                f = (k + 1) // rec_stride - k0 // rec_stride - 1
                recV[b, f, i] = Vn
                if rec_mu_on:
                    recMu[b, f, i] = mn

    _TILED[T] = step_kernel
    return step_kernel


@cuda.jit
def _noise_kernel(lo, hi, n, words, xi):
    """xi[i] = the device's sample of site i; words[q] = the two words of pair q (one field)."""
    i = cuda.grid(1)
    if i < n:
        xi[i] = _noise(lo, hi, 0, 0, i, n)
    if i < (n + 1) // 2:
        words[i, 0], words[i, 1] = words_seeded(lo[0, 0], hi[0, 0], i)


def noise_field(key, stream: int, step: int, L: int) -> tuple[np.ndarray, np.ndarray]:
    """The device's noise of one (L, L) field: (words (ceil(L^2 / 2), 2) int64, samples (L^2,)), for
    comparison with :func:`.rng.words` and :func:`.rng.normals`."""
    n = L * L
    lo = np.zeros((1, 1), dtype=np.int64)
    hi = np.zeros((1, 1), dtype=np.int64)
    seed_table(np.array([key], dtype=np.uint64), np.uint64(stream), np.uint64(step), 1, lo, hi)
    words = cuda.device_array(((n + 1) // 2, 2), dtype=np.int64)
    xi = cuda.device_array(n)
    with exact_fp():
        _noise_kernel[(n + 127) // 128, 128](cuda.to_device(lo), cuda.to_device(hi), n, words, xi)
    return words.copy_to_host(), xi.copy_to_host()


class DeviceRun:
    """The device's copy of one run (:class:`.layout.RunArrays`): built once, advanced chunk by
    chunk (:meth:`advance`), with the results copied into the host's arrays at each chunk end."""

    def __init__(self, run, kernel: str | None = None, tile: int | None = None):
        B, n = run.P.shape[0], run.L * run.L
        self.B, self.n = B, n
        self.kernel = KERNEL if kernel is None else kernel
        self.tile = min(TILE if tile is None else tile, run.L)
        self.cur = 0  # which of STATE_BASES holds the state (the fused kernel)
        self.D = cuda.to_device(np.ascontiguousarray(run.P[:, :, :n].transpose(1, 0, 2)))
        if run.tau_steps > 0:
            self.H = cuda.to_device(np.ascontiguousarray(run.hist[:, :, :n].transpose(1, 0, 2)))
        else:
            self.H = cuda.to_device(np.zeros((1, 1, 1)))
        # a tuple: passed by value (a kernel argument in registers), and under the simulator the
        # CPU-compiled stage functions accept it where they would not accept a simulated array
        self.prm = tuple(float(p) for p in run.prm)
        self.bad_step = cuda.to_device(np.full(B, NONE, dtype=np.int64))
        self.bad_site = cuda.to_device(np.full(B, NONE, dtype=np.int64))
        if run.rec_stride > 0:
            self.recV = cuda.device_array((B, run.recV.shape[1], n))
            self.recMu = cuda.device_array((B, run.recMu.shape[1], n) if run.rec_mu_on else (1, 1, 1))
        else:
            self.recV = self.recMu = cuda.device_array((1, 1, 1))
        self.acc_started = False
        self.noisy = float(run.prm[P_SIGMA]) != 0.0

    def advance(self, run, chunk) -> None:
        """Advance every active member by ``chunk.n`` steps from ``chunk.k0``."""
        from .rng import STREAM_PROCESS

        B, n, k0, nst = self.B, self.n, int(chunk.k0), int(chunk.n)
        if chunk.acc_on and not self.acc_started:
            # the window's reference V, taken by the engine at the window's first step
            self.D[S_VREF].copy_to_device(np.ascontiguousarray(run.P[:, S_VREF, :n]))
            self.acc_started = True
        alpha = cuda.to_device(np.ascontiguousarray(chunk.alpha))
        lo = np.zeros((B, nst), dtype=np.int64)
        hi = np.zeros((B, nst), dtype=np.int64)
        if self.noisy:
            seed_table(run.keys, np.uint64(STREAM_PROCESS), np.uint64(k0), nst, lo, hi)
        lo, hi = cuda.to_device(lo), cuda.to_device(hi)
        active = cuda.to_device(np.ascontiguousarray(run.active, dtype=np.bool_))
        threads = min(THREADS, 32 * ((n + 31) // 32))
        grid = ((n + threads - 1) // threads, B)
        acc_on = bool(chunk.acc_on)
        tau = float(run.tau_steps)
        stride = int(run.rec_stride)
        mu_on = bool(run.rec_mu_on)
        with exact_fp():  # the first launch compiles
            if self.kernel == "tiled":
                T, L = self.tile, run.L
                ntx = (L + T - 1) // T
                launch = tiled_kernel(T)[(ntx * ntx, B), (T + 2 * HALO, T + 2 * HALO)]
                for k in range(k0, k0 + nst):
                    launch(STATE_BASES[self.cur], STATE_BASES[1 - self.cur], self.D, self.H, L, ntx,
                           k, k0, tau, alpha, lo, hi, self.prm, active, self.bad_step,
                           self.bad_site, acc_on, stride, self.recV, self.recMu, mu_on)
                    self.cur = 1 - self.cur
            else:
                launch = stage_kernel[grid, threads]  # configured once: launches are queued
                for k in range(k0, k0 + nst):
                    for stage in range(4):
                        launch(stage, self.D, self.H, run.L, k, k0, tau, alpha, lo, hi, self.prm,
                               active, self.bad_step, self.bad_site, acc_on, stride, self.recV,
                               self.recMu, mu_on)
        cuda.synchronize()
        self._copy_back(run)

    def _copy_back(self, run) -> None:
        """State, window sums, recorded frames and divergence report into the host's arrays."""
        n, L = self.n, run.L
        base = STATE_BASES[self.cur]
        run.P[:, S_V:S_MU + 1, :n] = self.D[base:base + 4].copy_to_host().transpose(1, 0, 2)
        s0, s1 = SUM_SLOTS
        run.P[:, s0:s1, :n] = self.D[s0:s1].copy_to_host().transpose(1, 0, 2)
        if run.rec_stride > 0:
            B, F = run.recV.shape[0], run.recV.shape[1]
            run.recV[...] = self.recV.copy_to_host().reshape(B, F, L, L)
            if run.rec_mu_on:
                run.recMu[...] = self.recMu.copy_to_host().reshape(B, F, L, L)
        bs = self.bad_step.copy_to_host()
        bad = bs != NONE
        if bad.any():
            run.status[bad] = STATUS_DIVERGED
            run.bad_step[bad] = bs[bad]
            run.bad_site[bad] = self.bad_site.copy_to_host()[bad]
