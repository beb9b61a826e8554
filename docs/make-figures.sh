#!/usr/bin/env bash
# The figures and result files of docs/figures, written into the folder OUT:
#
#     bash docs/make-figures.sh docs/figures && python docs/tables.py
#
# The docs' own blocks write into the reader's working folder; only this script writes here.
# docs/tables.py then renders the numbers of README.md and docs/reproduce.md from the JSON
# files below (gait.json, periodic.json, continuation.json, sweeps.json). Bulky by-products
# (the sweeps, the atlas store, CSV data) stay in OUT but are ignored by git (.gitignore).
# Measured: 39 min of wall time, 8 min of CPU, on the 2-core machine at load 4-16 (other
# jobs running; the sweeps of an earlier run into the same OUT were reused).
set -euo pipefail
out=${1:?usage: bash docs/make-figures.sh OUT}
mkdir -p "$out"

pvpdw demo --out "$out"                                  # pvpdw_demo.png
pvpdw gait --json > "$out/gait.json"                     # Table I: what a simulation settles on
pvpdw periodic --json > "$out/periodic.json"             # Table I: the 1-period gait, multipliers
pvpdw figures --out "$out" --quiet                       # fig4-9.png, walk.gif, sweeps.json, sweeps/
pvpdw continue --param l_T --from -0.3 --to 0.5 --param R=0.3 --max-period 16 --codegen \
    --sweep "$out/sweeps/sweep_l_T_-0.3..1_by_0.01_R=0.3.jsonl" --out "$out" --no-progress
                                                         # bifurcation.png, continuation.json
pvpdw atlas --grid l_T=-0.3:0.5:100 --grid R=0.15:0.45:100 --out "$out/atlas-lT-R" --quiet
pvpdw curve --kind pd --params l_T,R --from l_T=0.19,R=0.3 --range R=0.15:0.45 \
    --codegen --out "$out/curves/pd1" --no-progress
pvpdw curve --kind pd --period 2 --params l_T,R --from l_T=0.33,R=0.3 --range R=0.15:0.45 \
    --codegen --out "$out/curves/pd2" --no-progress
pvpdw curve --kind validity --period 4 --params l_T,R --from l_T=0.335,R=0.3 --bracket 0.16 \
    --range R=0.15:0.45 --codegen --out "$out/curves/val4" --no-progress
pvpdw atlas-plot "$out/atlas-lT-R" --out "$out/atlas.png" \
    --curves "$out"/curves/{pd1,pd2,val4}/curve.json
pvpdw system-study --out "$out"                          # systems_*.png, systems_study.json
pvpdw basin --grid alpha=0.05:0.45:60 --grid dtheta1=0.1:1.3:60 --out "$out/basin-open" \
    --quiet --json > "$out/basin-open.json"              # robustness-of-gaits.md, Basins
pvpdw basin --grid alpha=0.05:0.45:60 --grid dtheta1=0.1:1.3:60 --controller stepcontrol \
    --out "$out/basin-closed" --quiet --json > "$out/basin-closed.json"
pvpdw basin-plot "$out/basin-open" "$out/basin-closed" --out "$out/basins.png"
pvpdw mfpt --sigma 0.001,0.0015,0.002 --controller none,stepcontrol,energy --runs 200 --max-steps 5000 \
    --serial --quiet --out "$out/mfpt-controllers.json" > /dev/null   # robustness-of-gaits.md, the three controllers
pvpdw mfpt-plot "$out/mfpt-controllers.json" --out "$out/mfpt-controllers.png"
pvpdw continue --param l_T --from 0.1 --to 0.36 --param R=0.3 --max-period 32 --out "$out/cascade" \
    --no-progress && cp "$out/cascade/continuation.json" "$out/cascade.json"   # the doublings to 32 -> 64
pvpdw lyapunov --grid l_T=0.30:0.352:131 --param R=0.3 --steps 400 --discard 200 \
    --cascade "$out/cascade.json" --out "$out"                  # lyapunov.json, lyapunov.png
