"""What every kernel is given: the packed per-member buffer's slots and the two argument records.

Private: the engine builds these (:mod:`myometrium.engine`, :mod:`myometrium.backends`), the kernels
read them. A kernel is called as ``advance(run, chunk, ...)``, where ``run`` (:class:`RunArrays`)
holds what stays the same for the whole run (the packed buffer, the delay ring buffer, the
recorders, the status arrays) and ``chunk`` (:class:`ChunkArgs`) what changes from one chunk to the
next (its first step, its length, the gain table, the D(t) and sigma(t) tables where they are not
constants, whether the analysis window is open). Both are named tuples, which Numba passes as one
typed record.

Packed buffer ``P[b, slot, :L*L + PAD]``: every per-site array of member b is one slot of one
allocation, and slots are PAD doubles longer than L*L. Without the padding, slots L*L*8 bytes apart
(a multiple of 4 kB for L >= 32) map to the same L1/L2 cache sets and the ~20 streams of an RK4
stage evict each other (29 ns against 5 ns per site and stage at L = 64, BENCHMARKS.md). A new
per-site field is a new slot here; a new recorded field a new array of :class:`RunArrays`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

(S_V, S_G, S_VP, S_MU, S_NP, S_C, S_SA, S_SB, S_SG, S_SVP, S_SMU, S_AV, S_AG, S_AVP, S_AMU,
 S_VREF, S_S1, S_S2, S_SMU2, S_NOISE, S_D0, S_D1, S_D2) = range(23)
#: The per-site control slots (:class:`myometrium.params.ControlMapParams`): ``S_GAIN`` the gain
#: sensitivity s_i every kernel multiplies alpha by (set to 0 once the site is released);
#: ``S_TREL`` the release time t_i (inf: never); ``S_KCROSS`` the step index of the last upward
#: crossing of V_r (-inf: none); ``S_VLAST`` V at the previous step end (for the crossing test);
#: ``S_CBASE`` c gamma as drawn, which ``S_C`` returns to after a refractory interval.
S_GAIN, S_TREL, S_KCROSS, S_VLAST, S_CBASE = range(23, 28)
#: ``S_OU``: the per-site Ornstein-Uhlenbeck noise state (:mod:`.noise`).
S_OU = 28
N_SLOTS = 29
PAD = 40  # doubles (320 bytes = 5 cache lines) between consecutive slots

#: Defaults of the optional fields: no table (D, sigma constant), no noise structure.
_NO_TABLE = np.zeros((1, 0))
_NONE = np.zeros(0)
_NO_TAPS = np.zeros(0, dtype=np.int64)

STATUS_OK = 0
STATUS_DIVERGED = 1


class RunArrays(NamedTuple):
    """The arrays and constants of one run, built once by the engine.

    ``P`` (B, N_SLOTS, L*L + PAD) packed state, coefficients, window sums and work slots; ``L``
    lattice size; ``prm`` packed parameters (:func:`myometrium.model.equations.pack_params`);
    ``keys`` (B,) uint64 noise keys; ``active`` (B,) bool, members still running; ``hist`` (B, m,
    L*L + PAD) delay ring buffer ((B, 1, 1) without delay); ``tau_steps`` tau / dt (0: no delay);
    ``rec_stride`` recording stride (0: nothing recorded); ``recV``, ``recMu`` (B, frames, L, L)
    recorders (``rec_mu_on``: whether mu is recorded); ``status``, ``bad_step``, ``bad_site`` (B,)
    int64, the divergence report; ``events`` whether the control switches run before each step
    (:func:`.control.control_events`: release times, refractory intervals), with ``ev_vr`` the
    crossing level V_r and ``ev_tr`` the refractory interval in steps (t_r / dt).
    The structure of the process noise (:mod:`.noise`,
    :mod:`myometrium.model.noise`): ``noise_on`` whether a step's noise field is generated when the
    amplitude is a table (a constant amplitude decides by ``prm[P_SIGMA] != 0``); ``ou`` (rho,
    sqrt(1 - rho^2), c) of the Ornstein-Uhlenbeck update, empty for white noise in time; ``xoff``,
    ``xw`` the taps (offsets, weights) of the spatial kernel, empty for independent sites."""

    P: np.ndarray
    L: int
    prm: np.ndarray
    keys: np.ndarray
    active: np.ndarray
    hist: np.ndarray
    tau_steps: float
    rec_stride: int
    recV: np.ndarray
    recMu: np.ndarray
    rec_mu_on: bool
    status: np.ndarray
    bad_step: np.ndarray
    bad_site: np.ndarray
    events: bool = False
    ev_vr: float = 0.0
    ev_tr: float = 0.0
    noise_on: bool = False
    ou: np.ndarray = _NONE
    xoff: np.ndarray = _NO_TAPS
    xw: np.ndarray = _NONE


class ChunkArgs(NamedTuple):
    """One chunk of steps: global steps ``k0 .. k0 + n - 1``; ``alpha`` (B, 2n + 1) the gain at the
    half steps of the chunk (row b for member b); ``acc_on`` whether the window sums accumulate;
    ``D`` (B, 2n + 1) the coupling D(t) at the same half steps, or (1, 0) when D is the constant
    ``prm[P_D]``; ``sigma`` (B, 2n + 1) the noise amplitude at the half steps (a step uses the
    value at its start), or (1, 0) when it is the constant ``prm[P_SIGMA]``."""

    alpha: np.ndarray
    k0: int
    n: int
    acc_on: bool
    D: np.ndarray = _NO_TABLE
    sigma: np.ndarray = _NO_TABLE
