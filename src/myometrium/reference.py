"""A plain NumPy implementation of Eq. (1), written for reading: the tests' oracle.

It shares no code with the compiled kernels except the counter-based noise generator (so that a
run "with the same noise" can be compared sample for sample). It integrates one member at a time
with whole-lattice array operations: RK4 for the drift, then V += sigma sqrt(dt) xi. The per-site
control (:class:`~myometrium.params.ControlMapParams`: the tissue's gain sensitivities and release
times, a refractory interval) follows the rules of :mod:`myometrium.kernels.control`, written here
again as array operations. A coupling schedule D(t) is evaluated at the stage times t, t + dt/2,
t + dt; the structured noise of :mod:`myometrium.model.noise` (sigma(t), Ornstein-Uhlenbeck in
time, Gaussian in space) is built here from the same white fields with NumPy: the spatial
convolution by FFT on the torus, the OU update as written in that module. Feedback delay is not
supported here (tau = 0); the delay buffer is tested against an exact DDE solution instead.

References
----------
Ferro, Somazzi & Sornette, Eq. (1).
"""

from __future__ import annotations

import numpy as np

from .kernels.rng import STREAM_PROCESS, normals
from .model.noise import ou_coefficients, spatial_kernel
from .params import AbstractSchedule, CellParams, ControlMapParams, ControlParams
from .tissue import Tissue


def laplacian(V: np.ndarray) -> np.ndarray:
    """Discrete 5-point Laplacian on the periodic lattice."""
    return np.roll(V, 1, 0) + np.roll(V, -1, 0) + np.roll(V, 1, 1) + np.roll(V, -1, 1) - 4.0 * V


def rhs(state, alpha, tissue: Tissue, cell: CellParams, control: ControlParams, D: float,
        gain=None, cg=None):
    """Right-hand side of Eq. (1) (tau = 0) for the whole lattice; ``state`` = (V, g, Vp, mu).

    ``gain`` (L, L) the gain sensitivities s_i (default the tissue's), ``cg`` the control rates
    c_i gamma (default ``tissue.ctrl * control.gamma``)."""
    V, g, Vp, mu = state
    gain = tissue.gain if gain is None else gain
    cg = tissue.ctrl * control.gamma if cg is None else cg
    n_p = tissue.n_p
    dV = (
        cell.A * V * (V - cell.omega) * (1.0 - V)
        - g
        + n_p * cell.Cr * (Vp - V)
        + D * laplacian(V)
        - mu
    )
    dg = cell.eps * (V - g)
    dVp = cell.K * (cell.VpR - Vp) - cell.Cr * (Vp - V)
    dmu = cg * (alpha * gain * (V - control.VT) - mu)
    return np.stack([dV, dg, dVp, dmu])


def integrate(
    tissue: Tissue,
    schedule: AbstractSchedule,
    steps: int,
    dt: float,
    cell: CellParams = CellParams(),
    control: ControlParams = ControlParams(),
    D: float | AbstractSchedule = 1.0,
    sigma: float | AbstractSchedule = 0.0,
    noise_key: int = 0,
    increments=None,
    control_map: ControlMapParams | None = None,
    tau_n: float = 0.0,
    ell_n: float = 0.0,
    ou_scale: str = "intensity",
) -> np.ndarray:
    """Integrate ``steps`` steps; returns the final state (4, L, L).

    ``D`` and ``sigma`` are numbers or schedules (D(t) at the stage times, sigma(t) at each step's
    start); ``tau_n``, ``ell_n``, ``ou_scale`` the noise structure (:mod:`myometrium.model.noise`).
    ``increments``, if given, is a callable ``k -> (L, L)`` array of standard normals replacing the
    counter-based generator (used to test the noise scheme with a chosen Brownian path).
    ``control_map`` gives the refractory level and interval (the gain sensitivities and release
    times are the tissue's).
    """
    if control.tau != 0:
        raise ValueError("the NumPy reference supports tau = 0 only")
    y = np.array(tissue.init, dtype=float)
    L = tissue.L
    cm = control_map if control_map is not None else ControlMapParams()
    gain = np.array(tissue.gain, dtype=float)
    cbase = tissue.ctrl * control.gamma
    cg = cbase
    vlast = y[0].copy()
    kcross = np.full((L, L), -np.inf)
    events = cm.refractory_t > 0 or np.isfinite(tissue.release).any()
    d_of = D.alpha if isinstance(D, AbstractSchedule) else (lambda t: np.full(np.shape(t), float(D)))
    s_of = sigma.alpha if isinstance(sigma, AbstractSchedule) else (lambda t: np.full(np.shape(t), float(sigma)))
    noisy = bool(np.max(s_of(dt * np.arange(steps))) > 0) if steps else False
    rho, s_ou, c_ou = ou_coefficients(dt, tau_n, ou_scale)
    kf = np.fft.fft(spatial_kernel(L, ell_n)) if ell_n > 0 else None
    state = np.zeros((L, L))
    for k in range(steps):
        t = k * dt
        if events:  # the switches at the start of the step (kernels.control)
            gain = np.where(k * dt >= tissue.release, 0.0, gain)
            kcross = np.where((vlast < cm.refractory_V) & (y[0] >= cm.refractory_V), float(k), kcross)
            vlast = y[0].copy()
            cg = np.where(k - kcross < cm.refractory_t / dt, 0.0, cbase)
        tt = np.array([t, t + 0.5 * dt, t + dt])
        a0, ah, a1 = schedule.alpha(tt)
        d0, dh, d1 = d_of(tt)
        k1 = rhs(y, a0, tissue, cell, control, d0, gain, cg)
        k2 = rhs(y + 0.5 * dt * k1, ah, tissue, cell, control, dh, gain, cg)
        k3 = rhs(y + 0.5 * dt * k2, ah, tissue, cell, control, dh, gain, cg)
        k4 = rhs(y + dt * k3, a1, tissue, cell, control, d1, gain, cg)
        y = y + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if noisy:
            xi = increments(k) if increments is not None else normals(noise_key, STREAM_PROCESS, k, L)
            if kf is not None:  # circular convolution with k(y) k(x), by FFT along each axis
                xi = np.real(np.fft.ifft(np.fft.fft(xi, axis=1) * kf[None, :], axis=1))
                xi = np.real(np.fft.ifft(np.fft.fft(xi, axis=0) * kf[:, None], axis=0))
            if tau_n > 0:
                state = xi if k == 0 else rho * state + s_ou * xi
                xi = c_ou * state
            y[0] = y[0] + float(s_of(np.array([t]))[0]) * np.sqrt(dt) * xi
    return y
