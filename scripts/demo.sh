#!/usr/bin/env bash
# make demo: the main job on the embedded default rig. Output goes to out/.
set -euo pipefail
TPMGEN=${1:-tpmgen}
OUT=${OUT:-out}
mkdir -p "$OUT"
step() { printf '\n== %s\n' "$*"; }

step "rig"
"$TPMGEN" rig show
step "regenerate the firmware (generated_c/)"
"$TPMGEN" generate
"$TPMGEN" generate --check
step "build for the host"
"$TPMGEN" build --target host
step "verify the firmware against the reference"
"$TPMGEN" verify --cases 2000
step "experiment 1: square (paper section 6.1), on the twin (the default rig: latency, spool, friction map, coupling, sensors; docs/twin.md)"
"$TPMGEN" simulate square --backend firmware --plot "$OUT/figures"
step "experiment 1 on the paper's ideal plant (--rig ideal)"
"$TPMGEN" simulate square --backend firmware --rig ideal --plot "$OUT/figures-ideal"
step "experiment 2: star (paper section 6.2), on the twin"
"$TPMGEN" simulate star --backend firmware --plot "$OUT/figures"
step "experiment 2 on the paper's ideal plant (--rig ideal)"
"$TPMGEN" simulate star --backend firmware --rig ideal --plot "$OUT/figures-ideal"
step "the supervisor's fault campaign (docs/safety.md)"
"$TPMGEN" faults --quiet
step "experiment 3: vision-guided pick-and-place of a moving object"
"$TPMGEN" pick-place --runs 1 --seed 0 --plot "$OUT/pickplace"
step "done: figures in $OUT/"
