"""Tutorial 2: the critical gain of one realisation against the mean-field threshold.

The realisation-level alpha_c is the smallest gain at which no site oscillates (Sec. 3.1); it is
found by k-section on batched runs sharing one tissue
(:func:`myometrium.analysis.phase_boundary.critical_gain_bisection`). The paper finds it close,
on average over realisations, to the two-cell mean-field alpha_c^(2cell) (Fig. 2a), in runs of
327,680 steps. Here the scale is small (L = 16, 4,000 steps: seconds), and near alpha_c a short
run has not finished relaxing, so sites still above p_th push the bisection's alpha_c up (the
notes on ``myometrium.engine.DEFAULT_P_TH`` measure how alpha_c moves with the run's length).
"""

from myometrium.analysis.meanfield import alpha_c_two_cell
from myometrium.analysis.phase_boundary import critical_gain_bisection
from myometrium.params import IntegrationParams, SimulationConfig, TissueParams
from myometrium.tissue import realise_tissue

cfg = SimulationConfig(tissue=TissueParams(L=16, D=1.0, nc=0.7), integration=IntegrationParams(steps=4000))
tissue = realise_tissue(cfg.tissue, rng=3)
res = critical_gain_bisection(tissue, cfg, lo=0.0, hi=0.5, tol=0.01)
mf = alpha_c_two_cell(1.0, 0.7)
print(f"this realisation: alpha_c in {res.bracket}; two-cell mean field: {mf:.4f}")
assert res.bracket[0] < res.bracket[1] and res.bracket[1] - res.bracket[0] <= 0.01 + 1e-12
assert 0.0 < res.alpha_c < 0.5
