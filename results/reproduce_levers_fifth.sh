#!/usr/bin/env bash
# Re-creates the fifth pass of the deadlock study (results/README.md, "Deadlocks, fifth pass"): two more
# levers beside zoo/ours.yml (lever (i) since 0.4), 2M agent-steps per run, 5 seeds, their lever cells
# (50 trials per scenario at 1.0 m), then the lever table over every pass (run the earlier passes'
# scripts first, results/reproduce_levers.sh and results/reproduce_levers_fourth.sh), and the one-lane
# corridor with 8 robots for the shipped ours, with its own screen and the open side.
#   (l) zoo/ours_walls_g995.yml: ours on suite_hard_walls (one draw in twelve of a wall whose gap is off
#       the robots' way), cells with the open side at evaluation
#   (m) zoo/ours_open.yml: ours trained with the open escape side, cells with that (its own) screen
#   (n) zoo/ours_crowd.yml: ours with one corridor draw in eleven holding 8 robots (3.6M rows), cells with
#       the open side, Table I / II at 1.0 m and the corridor with 8 robots
# Run from the repository root: bash results/reproduce_levers_fifth.sh
# Wall time on 2 CPU cores: see results/README.md.
set -euo pipefail
G=.venv/bin/gbsrl
PY=.venv/bin/python
R=runs/levers
OUT=results/.reproduce_levers
make install
mkdir -p $OUT/levers
time $G sweep zoo/ours_walls_g995.yml --seeds 0-4 --num-cpus 1 --runs-root $R --no-evaluate -o $OUT/sweep_fifth_l
time $G sweep zoo/ours_open.yml --seeds 0-4 --num-cpus 1 --runs-root $R --no-evaluate -o $OUT/sweep_fifth_m
time $G sweep zoo/ours_crowd.yml --seeds 0-4 --num-cpus 2 --runs-root $R --no-evaluate -o $OUT/sweep_fifth_n
for k in 0 1 2 3 4; do
  time $PY benchmarks/liveness_eval.py --runs $R/ours_walls_g995/seed$k --episodes 50 --variant open \
      -o $OUT/levers/lever_ours_walls_g995_seed$k.csv
  time $PY benchmarks/liveness_eval.py --runs $R/ours_open/seed$k --episodes 50 --variant old \
      -o $OUT/levers/lever_ours_open_trained_seed$k.csv
  time $PY benchmarks/liveness_eval.py --runs $R/ours_crowd/seed$k --episodes 50 --variant open \
      -o $OUT/levers/lever_ours_crowd_seed$k.csv
  time $G evaluate $R/ours_crowd/seed$k --scenario envs/scenarios/suite.yaml --n-agents 4 8 --arrival 1.0 --episodes 100 \
      --threads 1 -o results/levers/crowd/table12/seed$k
  time $G evaluate $R/ours_crowd/seed$k --scenario corridor --n-agents 8 --arrival 1.0 --episodes 50 --threads 1 \
      -o results/levers/crowd/corridor_n8/seed$k
  # the one-lane corridor with 8 robots (Table II's failures), the shipped ours, own screen and open side
  time $G evaluate results/runs/ours/seed$k --scenario corridor --n-agents 8 --arrival 1.0 --episodes 50 --threads 1 \
      -o results/levers/corridor_n8/ours/seed$k
  time $G evaluate results/runs/ours/seed$k --scenario corridor --n-agents 8 --arrival 1.0 --episodes 50 --threads 1 \
      --screen-set escape_side=open -o results/levers/corridor_n8/ours_open_side/seed$k
done
mv $OUT/levers/*.csv results/levers/
for c in ours_walls_g995 ours_open ours_crowd; do  # the models beside their lever cells
  for run in $R/$c/seed*; do
    dst=results/levers/runs/$c/${run##*/}; mkdir -p $dst
    cp $run/config.yml $run/meta.json $run/monitor.csv $run/progress*.csv $run/model.zip $dst/
  done
done
# the lever table over every pass: results/reproduce_levers_eighth.sh, run after this one, builds results/levers.md
