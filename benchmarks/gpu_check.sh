#!/usr/bin/env bash
# The device checks of the "cuda" backend, one script for a machine with a CUDA GPU:
#   1. tests/test_cuda.py for real on the device (NUMBA_ENABLE_CUDASIM unset), with the 1,000-step
#      agreement on the paper's lattice (MYOMETRIUM_CUDA_FULL=1);
#   2. myometrium bench --device cuda --json (rates, CPU beside, the bandwidth bound);
#   3. Fig. 5's paper-scale EWS ensemble (9 n_c x 2 classes x 100 members), timed
#      (benchmarks/gpu_fig5.py), cut at FIG5_LIMIT seconds (it reports the batches it finished);
#   4. Fig. 2a's paper-scale searches of one (D, n_c) = (1, 0.7), its 10 realisations in lockstep
#      on the GPU (benchmarks/gpu_fig2a.py), cut at FIG2A_LIMIT seconds, with the estimate for
#      the 27 (D, n_c) of the grid.
# Usage: WHEELS=dir-of-wheels OUT=dir bash benchmarks/gpu_check.sh
#   WHEELS: wheels of numba-cuda and its dependencies (cuda-bindings, cuda-core, cuda-pathfinder) for
#   a machine without network; PYTHON: the interpreter (default python3).
set -uo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
OUT=${OUT:-gpu_check_out}
FIG5_LIMIT=${FIG5_LIMIT:-420}
FIG2A_LIMIT=${FIG2A_LIMIT:-150}
mkdir -p "$OUT"
unset NUMBA_ENABLE_CUDASIM
if [ -n "${WHEELS:-}" ]; then
  $PY -m pip install -q --no-index --find-links "$WHEELS" numba-cuda || exit 1
fi
export PYTHONPATH="$PWD/src${PYTHONPATH:+:$PYTHONPATH}"
$PY - <<'PY' | tee "$OUT/device.txt"
from myometrium.backends import cuda_unavailable
from numba import cuda
print("cuda backend:", cuda_unavailable() or "available")
cuda.detect()
PY
rc=0
t0=$(date +%s)
MYOMETRIUM_CUDA_FULL=1 $PY -m pytest -q -rs -s -p no:cacheprovider tests/test_cuda.py 2>&1 | tee "$OUT/tests.txt"
rc=$(( rc | ${PIPESTATUS[0]} ))
echo "tests: $(( $(date +%s) - t0 )) s" | tee -a "$OUT/times.txt"
t0=$(date +%s)
$PY -m myometrium bench --device cuda --json --rounds 2 > "$OUT/bench_cuda.json" 2> "$OUT/bench_cuda.err"
rc=$(( rc | $? ))
echo "bench: $(( $(date +%s) - t0 )) s" | tee -a "$OUT/times.txt"
t0=$(date +%s)
timeout "$FIG5_LIMIT" $PY benchmarks/gpu_fig5.py --out "$OUT/fig5.json" 2>&1 | tee "$OUT/fig5.txt"
echo "fig5: $(( $(date +%s) - t0 )) s (limit $FIG5_LIMIT s)" | tee -a "$OUT/times.txt"
t0=$(date +%s)
timeout "$FIG2A_LIMIT" $PY benchmarks/gpu_fig2a.py --out "$OUT/fig2a.json" --cells 1.0:0.7 2>&1 | tee "$OUT/fig2a.txt"
echo "fig2a: $(( $(date +%s) - t0 )) s (limit $FIG2A_LIMIT s)" | tee -a "$OUT/times.txt"
exit $rc
