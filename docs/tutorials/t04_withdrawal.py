"""Tutorial 4: control withdrawn at term, frame by frame (what the explorer runs).

:class:`myometrium.app.session.LiveRun` plays a lattice frame by frame, streamed from one long
``simulate`` run in a background thread, and keeps running statistics (f_o over an exponential
window). Here the gain is 4 alpha_c^(2cell) until t = 200, then falls to 0: the lattice,
quiescent once its initial transient has died out (f_o = 0 from t ~ 120 with p_th = 1e-5),
switches to oscillation on the cells' own time scale, within a few time units, once the brake is
released (the paper's Discussion).
"""

from myometrium.analysis.meanfield import alpha_c_two_cell
from myometrium.app.session import LiveRun, Settings

ac = alpha_c_two_cell(1.0, 0.7)
run = LiveRun(Settings(L=16, alpha=4 * ac, t_withdraw=200.0, steps_per_frame=50, t_window=10.0, seed=1))
f_o = {}
while run.t < 300.0:
    fr = run.advance()
    f_o[round(fr["t"])] = fr["f_o"]
    if round(fr["t"]) % 20 == 0:
        print(f"t = {fr['t']:5.1f}  alpha = {fr['alpha']:.3f}  f_o = {fr['f_o']:.2f}  "
              f"rolling power = {fr['power']:.2e}")
run.close()  # the producer thread ends
assert f_o[200] == 0.0 and f_o[220] == 1.0  # quiescent under control, oscillating after withdrawal
