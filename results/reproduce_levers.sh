#!/usr/bin/env bash
# Re-creates the second and third passes of the deadlock study (results/README.md, "Deadlocks, second
# pass" and "third pass"): four more levers beside zoo/ours.yml ((d) - (g), 5 seeds each), 2M agent-steps
# per run, the open escape side at evaluation on the committed ours and ours_yield models, then the lever
# table (built by results/reproduce_levers_fourth.sh over every pass) and the anatomy of the timeouts left.
#   (d) zoo/ours_executed.yml: the screen's executed action in PPO's buffer, with its log-probability
#   (e) zoo/ours_hard.yml: the suite with more weight on its deadlock-prone scenarios (5 seeds since the third pass)
#   (f) zoo/ours_hard_open.yml: (e) trained with the open escape side
#   (g) zoo/ours_walls.yml: (f) on suite_walls.yaml, half its corridors with the gap off the robots' way
#   the open side: --variant open of benchmarks/liveness_eval.py (escape_side: open), no retraining
# Run from the repository root: bash results/reproduce_levers.sh
# Wall time on 2 CPU cores, 2-3 Ray tasks of 1 thread at a time: see results/README.md.
set -euo pipefail
G=.venv/bin/gbsrl
PY=.venv/bin/python
R=runs/levers
OUT=results/.reproduce_levers
HELD_OUT="corridor_long swap_crowd door"
make install
mkdir -p $OUT/levers
# training; (d) with Table I's evaluation (suite mixture, N = 4, 100 trials per arrival distance)
time $G sweep zoo/ours_executed.yml --seeds 0-4 --num-cpus 3 --runs-root $R -o $OUT/sweep_executed
# (e) trains on another mixture; Table I evaluates it on the suite's (below)
time $G sweep zoo/ours_hard.yml --seeds 0-4 --num-cpus 2 --runs-root $R --no-evaluate -o $OUT/sweep_hard
# the third pass: (f) and (g), evaluated as (e)
time $G sweep zoo/ours_hard_open.yml zoo/ours_walls.yml --seeds 0-4 --num-cpus 2 --runs-root $R --no-evaluate \
    -o $OUT/sweep_third
for k in 0 1 2 3 4; do
  # the lever table: the run's own screen, 50 trials per scenario, 1.0 m
  time $PY benchmarks/liveness_eval.py --runs $R/ours_executed/seed$k --episodes 50 --variant old \
      -o $OUT/levers/lever_ours_executed_seed$k.csv
  time $G evaluate $R/ours_executed/seed$k --scenario suite $HELD_OUT --arrival 1.0 --episodes 50 --no-screen
  time $G evaluate $R/ours_executed/seed$k --n-agents 4 8 --episodes 100
  time $PY benchmarks/liveness_eval.py --runs $R/ours_hard/seed$k --episodes 50 --variant old open \
      -o $OUT/levers/lever_ours_hard_seed$k.csv
  time $PY benchmarks/liveness_eval.py --runs $R/ours_hard_open/seed$k --episodes 50 --variant old \
      -o $OUT/levers/lever_ours_hard_open_trained_seed$k.csv
  time $PY benchmarks/liveness_eval.py --runs $R/ours_walls/seed$k --episodes 50 --variant old \
      -o $OUT/levers/lever_ours_walls_seed$k.csv
  for c in ours_hard ours_hard_open ours_walls; do
    # Table I's cells on the suite's own mixture (not their training mixture): into the run's eval.csv
    time $G evaluate $R/$c/seed$k --scenario envs/scenarios/suite.yaml --arrival 1.0 0.8 0.3 --episodes 100 \
        -o $R/$c/seed$k/eval.csv
  done
  # the open escape side at evaluation, no retraining
  time $PY benchmarks/liveness_eval.py --runs results/before_suite_hard/ours/seed$k --episodes 50 --variant open \
      -o $OUT/levers/lever_ours_open_eval_seed$k.csv
  time $PY benchmarks/liveness_eval.py --runs results/runs/ours_yield/seed$k --episodes 50 --variant open \
      -o $OUT/levers/lever_ours_yield_open_seed$k.csv
done
for run in $R/*/seed*; do
  dst=results/runs/${run#$R/}; mkdir -p $dst
  cp $run/config.yml $run/meta.json $run/monitor.csv $run/progress*.csv $run/eval*.csv $run/model.zip $dst/
done
mv $OUT/levers/*.csv results/levers/
# the lever table over every pass: results/reproduce_levers_fourth.sh, run after this one, builds results/levers.md
$G table results/runs/*/seed* -o results
# what holds the robots of the timeouts left: a jam between robots or a robot alone at a wall
$PY benchmarks/timeout_anatomy.py --runs results/before_suite_hard/ours/seed{0,1,2,3,4} --scenarios corridor_long door \
    --episodes 50 --variant open -o results/levers/anatomy_ours_open.csv
