#!/usr/bin/env bash
# The documentation's movies (docs/media/*.mp4), made with `myometrium animate` at small scale
# (L = 32; a few minutes on two cores). alpha_c^(2cell)(D = 1, n_c = 0.7) = 0.0938
# (`myometrium meanfield hopf --D 1 --nc 0.7`): the gains below are alpha_c + 0.01 and 4 alpha_c (f_o = 0
# from t ~ 205 on this lattice, before the withdrawal).
set -euo pipefail
cd "$(dirname "$0")/media"
M="${MYOMETRIUM:-myometrium}"
$M animate --L 32 --D 1 --nc 0.7 --alpha 0 --steps 3000 --stride 20 --seed 1 \
  --title "uncontrolled (alpha = 0): the lattice synchronises" --out uncontrolled.mp4
$M animate --L 32 --D 1 --nc 0.7 --alpha 0.104 --sigma 0.05 --steps 4000 --stride 20 --seed 1 --outline \
  --title "alpha_c + 0.01, sigma = 0.05: noise-driven local waves" --out near-boundary-noise.mp4
$M animate --L 32 --D 1 --nc 0.7 --ramp 0.375:0:300:1 --steps 5000 --stride 25 --seed 1 --outline \
  --fields V,mu --window 20 --title "control withdrawn at t = 300" --out withdrawn.mp4
