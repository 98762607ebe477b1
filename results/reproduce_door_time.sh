#!/usr/bin/env bash
# Re-creates results/README.md, "Deadlocks, sixth pass": the shipped ours (results/runs/ours/seed0-4) on
# envs/scenarios/door_t1800.yaml (the door with three times its time limit), 50 trials per seed at 1.0 m,
# with its own screen and with the open side, then the per-seed table.
# Run from the repository root: bash results/reproduce_door_time.sh
# Wall time on 2 CPU cores (one evaluation per core): about 1 to 1.5 min per evaluation, 7 min in all.
set -euo pipefail
G=.venv/bin/gbsrl
D=results/levers/door_t1800
make install
for k in 0 1 2 3 4; do
  time $G evaluate results/runs/ours/seed$k --scenario envs/scenarios/door_t1800.yaml --arrival 1.0 --episodes 50 \
      --threads 1 --no-progress --log-every -1 -o $D/own/seed$k/
  time $G evaluate results/runs/ours/seed$k --scenario envs/scenarios/door_t1800.yaml --arrival 1.0 --episodes 50 \
      --threads 1 --no-progress --log-every -1 --screen-set escape_side=open -o $D/open/seed$k/
  # the file names benchmarks/seed_table.py reads (the config.yml beside them holds the open side)
  mv $D/open/seed$k/eval_door_t1800_screen-escape-side-open.csv $D/open/seed$k/eval_door_t1800.csv
  mv $D/open/seed$k/eval_door_t1800_screen-escape-side-open_episodes.csv $D/open/seed$k/eval_door_t1800_episodes.csv
done
.venv/bin/python benchmarks/seed_table.py --runs "own screen=$D/own/seed*" --runs "open side=$D/open/seed*" \
    --scenarios door_t1800 -o $D/seed_table.md
