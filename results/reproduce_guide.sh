#!/usr/bin/env bash
# Re-creates results/README.md, "Deadlocks, seventh pass": the shipped ours (results/runs/ours/seed0-4)
# deployed with the open side and the map-based guide (gbsrl evaluate --guide map), on the same trials as
# the open side alone: the lever cells (50 trials per scenario at 1.0 m), the corridor with 8 robots
# (50 trials), Table II (the suite's mixture with 8 robots, 100 trials) and Table I (4 robots, 1.0 and 0.3 m,
# 100 trials; with the open side alone too); then the per-seed tables.
# Run from the repository root: bash results/reproduce_guide.sh [SEEDS...]   (default: 0 1 2 3 4)
# results/levers/guide_path_cell (the waypoint at the path's cell, no push-out) is this script as of commit
# d6348cb, run in a checkout of that commit, its results/levers/guide copied there; its seed tables are the cells,
# corridor_n8 and table2 commands below, with L=results/levers/guide_path_cell and the group "open side + guide at the path's cell".
# Wall time on 2 CPU cores (two seeds at a time): about 8 min per seed without Table I, 20 min in all;
# Table I adds about 6 min per seed.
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
  table1 $k
}
table1() {  # Table I (the suite's mixture, 4 robots, 1.0 and 0.3 m, 100 trials): open side with and without the guide
  local k=$1 run=results/runs/ours/seed$1
  local sets=(--arrival 1.0 0.3 --episodes 100 --screen-set escape_side=open --threads 1 --no-progress --log-every -1)
  $G evaluate $run "${sets[@]}" --guide map -o $L/table1/seed$k/
  $G evaluate $run "${sets[@]}" -o $L/table1_open_side/seed$k/
}
seeds=("${@:-0 1 2 3 4}")
mkdir -p $L
for k in ${seeds[@]}; do
  OMP_NUM_THREADS=1 one_seed $k > $L/seed$k.log 2>&1 &
  if (( $(jobs -r | wc -l) >= 2 )); then wait -n; fi
done
wait
# what holds the robots left when seed 0's trials of the corridor with 8 robots time out, with and without the guide
tmp=$(mktemp -d)
sed 's/^n_agents: 4/n_agents: 8\nguide: map/; s/^name: corridor/name: corridor_n8_guided/' envs/scenarios/corridor.yaml > $tmp/corridor_n8_guided.yaml
sed 's/^n_agents: 4/n_agents: 8/; s/^name: corridor/name: corridor_n8/' envs/scenarios/corridor.yaml > $tmp/corridor_n8.yaml
.venv/bin/python benchmarks/timeout_anatomy.py --runs results/runs/ours/seed0 --variant open --episodes 50 \
    --scenarios $tmp/corridor_n8_guided.yaml $tmp/corridor_n8.yaml -o $L/anatomy_corridor_n8_seed0.csv
# the same for the door (added on 2026-12-25, commit 71ee786)
sed 's/^name: door/name: door_guided/' envs/scenarios/door.yaml > $tmp/door_guided.yaml && echo "guide: map" >> $tmp/door_guided.yaml
OMP_NUM_THREADS=1 .venv/bin/python benchmarks/timeout_anatomy.py --runs results/runs/ours/seed0 --variant open --episodes 50 \
    --scenarios $tmp/door_guided.yaml door -o $L/anatomy_door_seed0.csv
T=benchmarks/seed_table.py
V=screen-escape-side-open
.venv/bin/python $T --runs "open side + guide=$L/cells/seed*" --variant "open side + guide=${V}_guide-map" \
    --scenarios random corridor dense corridor_long swap_crowd door -o $L/cells/seed_table.md
.venv/bin/python $T --runs "open side=results/levers/corridor_n8/ours_open_side/seed*" --variant "open side=$V" \
    --runs "open side + guide=$L/corridor_n8/seed*" --variant "open side + guide=${V}_guide-map" --scenarios corridor \
    -o $L/corridor_n8/seed_table.md
.venv/bin/python $T --runs "open side=results/levers/n8/ours_hard_g995_open/seed*" --runs "open side + guide=$L/table2/seed*" \
    --variant "open side + guide=${V}_guide-map" --scenarios suite -o $L/table2/seed_table.md
for a in 1.0 0.3; do
  .venv/bin/python $T --runs "open side=$L/table1_open_side/seed*" --variant "open side=$V" \
      --runs "open side + guide=$L/table1/seed*" --variant "open side + guide=${V}_guide-map" --scenarios suite \
      --arrival $a -o $L/table1/seed_table_$a.md
done
