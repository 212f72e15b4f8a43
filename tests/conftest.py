"""Shared test helpers."""

import numpy as np
import pytest


def _fd_jacobian(f, x, h=1e-6):
    """Central finite differences: error O(h^2) ~ 1e-12 relative to the O(1) entries."""
    n = x.size
    J = np.zeros((n, n))
    for k in range(n):
        e = np.zeros(n)
        e[k] = h
        J[:, k] = (f(x + e) - f(x - e)) / (2 * h)
    return J


@pytest.fixture
def fd_jacobian():
    """The finite-difference Jacobian ``fd_jacobian(f, x, h=1e-6)`` used as an independent reference."""
    return _fd_jacobian
