"""The structure of a step's process-noise field, applied in place after the white field is filled:
the spatial convolution on the torus and the Ornstein-Uhlenbeck update in time.

Private: the CPU kernels (:mod:`.sweep`, :mod:`.lattice`) call :func:`structure_field` on the
step's field (slot ``S_NOISE``) right after :func:`.rng.fill_field`, before the sweep; the
discretisation, the normalisation and the covariances they produce are documented in
:mod:`myometrium.model.noise` (which also builds the coefficients and the kernel taps).

Each site's OU state lives in slot ``S_OU`` of its member's packed buffer, so a member's noise is a
function of its key and the step alone, whatever the batch, the chunks or the bands. The passes
take row (or site) ranges so that the band kernel can split them across threads; any split gives
the same bits (each output value is the same sum, in the same order, of the same inputs).
"""

from __future__ import annotations

from numba import njit

from .._numerics import fma


@njit(cache=True, error_model="numpy")
def conv_x(src, dst, L, xoff, xw, y0, y1):
    """dst[y, x] = sum_t xw[t] src[y, (x - xoff[t]) mod L] on rows [y0, y1) (flat (L*L,) arrays),
    the taps summed in order."""
    for y in range(y0, y1):
        base = y * L
        for x in range(L):
            dst[base + x] = 0.0
        for t in range(xoff.shape[0]):
            o = xoff[t]
            w = xw[t]
            # x - o wraps below x = o: two branch-free runs
            for x in range(o):
                dst[base + x] = fma(w, src[base + x - o + L], dst[base + x])
            for x in range(o, L):
                dst[base + x] = fma(w, src[base + x - o], dst[base + x])


@njit(cache=True, error_model="numpy")
def conv_y(src, dst, L, xoff, xw, y0, y1):
    """dst[y, x] = sum_t xw[t] src[(y - xoff[t]) mod L, x] on rows [y0, y1), the taps in order."""
    for y in range(y0, y1):
        base = y * L
        for x in range(L):
            dst[base + x] = 0.0
        for t in range(xoff.shape[0]):
            ys = y - xoff[t]
            if ys < 0:
                ys += L
            sb = ys * L
            w = xw[t]
            for x in range(L):
                dst[base + x] = fma(w, src[sb + x], dst[base + x])


@njit(cache=True, error_model="numpy")
def ou_update(xi, state, ou, k, q0, q1):
    """Sites [q0, q1): the OU state ``state`` advanced by the white (or spatially structured) field
    ``xi`` of step ``k`` (xi_0 = eta_0 at k = 0, the stationary law; then xi_k = rho xi_{k-1} +
    sqrt(1 - rho^2) eta_k), and ``xi`` replaced by c xi_k, what the step adds times sigma sqrt(h)."""
    rho = ou[0]
    s = ou[1]
    c = ou[2]
    if k == 0:
        for q in range(q0, q1):
            state[q] = xi[q]
            xi[q] = c * xi[q]
    else:
        for q in range(q0, q1):
            z = fma(rho, state[q], s * xi[q])
            state[q] = z
            xi[q] = c * z


@njit(cache=True)
def structure_field(xi, state, tmp, L, k, ou, xoff, xw):
    """The whole field of step ``k`` in place: the spatial convolution (``xw`` non-empty; ``tmp`` an
    (L*L,) work array), then the OU update (``ou`` non-empty)."""
    if xw.shape[0] > 0:
        conv_x(xi, tmp, L, xoff, xw, 0, L)
        conv_y(tmp, xi, L, xoff, xw, 0, L)
    if ou.shape[0] > 0:
        ou_update(xi, state, ou, k, 0, L * L)
