#!/usr/bin/env bash
# Re-creates results/README.md, "Deadlocks, seventh pass": the shipped ours (results/runs/ours/seed0-4)
# deployed with the open side and the map-based guide (gbsrl evaluate --guide map), on the same trials as
# the open side alone: the lever cells (50 trials per scenario at 1.0 m), the corridor with 8 robots
# (50 trials) and Table II (the suite's mixture with 8 robots, 100 trials); then the per-seed tables.
# Run from the repository root: bash results/reproduce_guide.sh [SEEDS...]   (default: 0 1 2 3 4)
# Wall time on 2 CPU cores (two seeds at a time): about 15-20 min per seed, 45 min in all.
set -euo pipefail
G=.venv/bin/gbsrl
L=results/levers/guide
make install
one_seed() {
  local k=$1 run=results/runs/ours/seed$1
  local sets=(--screen-set escape_side=open --guide map --threads 1 --no-progress --log-every -1)
  $G evaluate $run --scenario random corridor dense corridor_long swap_crowd door --arrival 1.0 --episodes 50 \
      "${sets[@]}" -o $L/cells/seed$k/
  $G evaluate $run --scenario corridor --n-agents 8 --arrival 1.0 --episodes 50 "${sets[@]}" -o $L/corridor_n8/seed$k/
  $G evaluate $run --n-agents 8 --arrival 1.0 --episodes 100 "${sets[@]}" -o $L/table2/seed$k/
}
seeds=("${@:-0 1 2 3 4}")
mkdir -p $L
for k in ${seeds[@]}; do
  OMP_NUM_THREADS=1 one_seed $k > $L/seed$k.log 2>&1 &
  if (( $(jobs -r | wc -l) >= 2 )); then wait -n; fi
done
wait
