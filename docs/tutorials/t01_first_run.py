"""Tutorial 1: a first lattice run, with and without control.

Run it with ``python docs/tutorials/t01_first_run.py``. It simulates Eq. (1) on a small lattice
(L = 16, 3,000 steps) at three control gains and prints the fraction of oscillating sites f_o
(Eq. 5) and the control effort mu_bar (Eq. 6) of each member. The gains are set relative to the
two-cell mean-field threshold alpha_c^(2cell)(D, n_c) (SI Eq. A8).
"""

from myometrium.analysis.meanfield import alpha_c_two_cell
from myometrium.engine import simulate
from myometrium.params import ControlParams, IntegrationParams, SimulationConfig, TissueParams

D, nc = 1.0, 0.7
alpha_c = alpha_c_two_cell(D, nc)
print(f"alpha_c^(2cell)(D={D}, n_c={nc}) = {alpha_c:.4f}")

results = {}
for alpha in (0.0, 2 * alpha_c, 4 * alpha_c):
    cfg = SimulationConfig(
        tissue=TissueParams(L=16, D=D, nc=nc),
        control=ControlParams(alpha=alpha),
        integration=IntegrationParams(steps=3000),  # the window (T_eq, T] is the second half
        members=2,
        seed=1,
    )
    ds = simulate(cfg)
    results[alpha] = ds.f_o.values
    print(f"alpha = {alpha:.4f}: f_o = {ds.f_o.values}, mu_bar = {ds.mu_bar.values.round(5)}")

# Without control every site oscillates; well above alpha_c none does.
assert (results[0.0] == 1.0).all()
assert (results[4 * alpha_c] == 0.0).all()
