#!/usr/bin/env bash
# Regenerates the figures of VALIDATION.md and BENCHMARKS.md under docs/figures/: each study
# runs with the arguments its section documents, its chart is copied to docs/figures/<name>.png
# and its RESULT lines to docs/figures/<name>.txt (the numbers the documents quote).
#
#   docs/figures.sh                 # every figure (about an hour on 2 cores)
#   docs/figures.sh sloshing tg     # only the named ones
#   docs/figures.sh --list          # the names, commands and charts
set -euo pipefail
cd "$(dirname "$0")/.."

# name | example and its arguments | the chart it writes
FIGURES=(
  "taylor_green|taylor_green --out out/fig/taylor_green|out/fig/taylor_green/energy.png"
  "speed_accuracy|speed_accuracy --threads 1 --out out/fig/speed_accuracy|out/fig/speed_accuracy/pareto.png"
  "kappa_mu|bulk_viscosity --out out/fig/bulk_viscosity|out/fig/bulk_viscosity/kappa_vs_h.png"
  "angular_momentum|angular_momentum --out out/fig/angular_momentum|out/fig/angular_momentum/angular_momentum.png"
  "energy_budget|energy_budget --out out/fig/energy_budget|out/fig/energy_budget/energy_budget.png"
  "stability_map|stability_map --out out/fig/stability_map|out/fig/stability_map/stability_map.png"
  "poiseuille|poiseuille --ny 10,20,40 --out out/fig/poiseuille|out/fig/poiseuille/profiles.png"
  "couette|couette --ny 10,20,40 --out out/fig/couette|out/fig/couette/profiles.png"
  "elliptical_drop|elliptical_drop --out out/fig/elliptical_drop|out/fig/elliptical_drop/axes.png"
  "hydrostatic|hydrostatic --out out/fig/hydrostatic|out/fig/hydrostatic/max_speed.png"
  "standing_wave|standing_wave --periods 4 --density continuity --out out/fig/standing_wave|out/fig/standing_wave/energy.png"
  "dam_break_front|dam_break --a 1,0.05715 --n 40 --out out/fig/dam_break|out/fig/dam_break/front.png"
  "dam_break_pressure|dam_break --scene wall-impact --a 0.3 --n 40 --t-max 7 --every 0.1 --out out/fig/wall_impact|out/fig/wall_impact/pressure_y0.2.png"
  "sloshing|sloshing --out out/fig/sloshing|out/fig/sloshing/linear.png"
  "taylor_green_3d|taylor_green_3d --n 32 --out out/fig/taylor_green_3d|out/fig/taylor_green_3d/dissipation.png"
)

if [[ "${1:-}" == "--list" ]]; then
  for f in "${FIGURES[@]}"; do IFS='|' read -r name cmd png <<<"$f"; echo "$name: $cmd -> $png"; done
  exit 0
fi

# SKIP_BUILD=1: the examples are built already.
[[ -n "${SKIP_BUILD:-}" ]] || cargo build --release --features studies --examples
mkdir -p docs/figures
for f in "${FIGURES[@]}"; do
  IFS='|' read -r name cmd png <<<"$f"
  if [[ $# -gt 0 ]] && ! printf '%s\n' "$@" | grep -qx "$name"; then continue; fi
  read -r -a argv <<<"$cmd"
  echo "== $name: ${argv[*]}"
  start=$(date +%s)
  target/release/examples/"${argv[0]}" "${argv[@]:1}" | tee "out/fig-$name.log"
  grep '^RESULT' "out/fig-$name.log" > "docs/figures/$name.txt" || true
  cp "$png" "docs/figures/$name.png"
  echo "== $name: $(( $(date +%s) - start )) s"
done
