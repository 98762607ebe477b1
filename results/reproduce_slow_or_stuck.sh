#!/usr/bin/env bash
# Re-creates results/README.md, "Deadlocks, sixth pass": the shipped ours (results/runs/ours/seed0-4) on the
# scenarios with three times their time limits (envs/scenarios/*_t<steps>.yaml, evaluation only), 50 trials
# per seed at 1.0 m: the door with its own screen and with the open side, random, dense and the corridor
# with the open side; then the per-seed tables.
# Run from the repository root: bash results/reproduce_slow_or_stuck.sh
# Wall time on 2 CPU cores (one evaluation per core): about 1 to 2 min per evaluation, 25 min in all.
set -euo pipefail
G=.venv/bin/gbsrl
L=results/levers
make install
open_side() {  # RUN SCENARIO DIR: the open side, into the file names benchmarks/seed_table.py reads
  # (the config.yml beside them holds the open side)
  time $G evaluate "$1" --scenario "envs/scenarios/$2.yaml" --arrival 1.0 --episodes 50 --threads 1 --no-progress \
      --log-every -1 --screen-set escape_side=open -o "$3/"
  mv "$3/eval_$2_screen-escape-side-open.csv" "$3/eval_$2.csv"
  mv "$3/eval_$2_screen-escape-side-open_episodes.csv" "$3/eval_$2_episodes.csv"
}
for k in 0 1 2 3 4; do
  time $G evaluate results/runs/ours/seed$k --scenario envs/scenarios/door_t1800.yaml --arrival 1.0 --episodes 50 \
      --threads 1 --no-progress --log-every -1 -o $L/door_t1800/own/seed$k/
  open_side results/runs/ours/seed$k door_t1800 $L/door_t1800/open/seed$k
  for s in random_t1200 dense_t1800 corridor_t1800; do
    open_side results/runs/ours/seed$k $s $L/time_x3/$s/seed$k
  done
done
.venv/bin/python benchmarks/seed_table.py --runs "own screen=$L/door_t1800/own/seed*" \
    --runs "open side=$L/door_t1800/open/seed*" --scenarios door_t1800 -o $L/door_t1800/seed_table.md
for s in random_t1200 dense_t1800 corridor_t1800; do
  .venv/bin/python benchmarks/seed_table.py --runs "open side=$L/time_x3/$s/seed*" --scenarios $s -o $L/time_x3/$s/seed_table.md
done
