#!/usr/bin/env bash
# Re-creates the fourth pass of the deadlock study (results/README.md, "Deadlocks, fourth pass"): four
# more levers beside zoo/ours_hard.yml (lever (e)), 2M agent-steps per run, their lever cells with the
# open escape side at evaluation, Table I of (i) on the suite's mixture, and Table II's N = 8 at 1.0 m
# for ours, ours_hard and (i), with their own screen and the open side. Then the lever table, with the
# passes before it (results/reproduce_levers.sh first).
#   (h) zoo/ours_hard_walls.yml: (e) with one draw in twelve of a wall whose gap is off the robots' way
#   (i) zoo/ours_hard_g995.yml: (e) with gamma 0.995
#   (j) zoo/ours_g995.yml: zoo/ours.yml with gamma 0.995 (the suite as it is)
#   (k) zoo/ours_hard_g998.yml: (e) with gamma 0.998 (3 seeds)
# Run from the repository root: bash results/reproduce_levers_fourth.sh
# Wall time on 2 CPU cores: see results/README.md.
set -euo pipefail
G=.venv/bin/gbsrl
PY=.venv/bin/python
R=runs/levers
OUT=results/.reproduce_levers
N8=results/levers/n8
make install
mkdir -p $OUT/levers
time $G sweep zoo/ours_hard_walls.yml zoo/ours_hard_g995.yml zoo/ours_g995.yml --seeds 0-4 --num-cpus 2 \
    --runs-root $R --no-evaluate -o $OUT/sweep_fourth
time $G sweep zoo/ours_hard_g998.yml --seeds 0-2 --num-cpus 1 --runs-root $R --no-evaluate -o $OUT/sweep_g998
for k in 0 1 2 3 4; do
  # the lever cells, 50 trials per scenario at 1.0 m, with the open side ((h) seed 0 also with its own screen)
  v=open; [ $k = 0 ] && v="old open"
  time $PY benchmarks/liveness_eval.py --runs $R/ours_hard_walls/seed$k --episodes 50 --variant $v \
      -o $OUT/levers/lever_ours_hard_walls_seed$k.csv
  for c in ours_hard_g995 ours_g995; do
    time $PY benchmarks/liveness_eval.py --runs $R/$c/seed$k --episodes 50 --variant open -o $OUT/levers/lever_${c}_seed$k.csv
  done
  # Table I of (i) on the suite's own mixture (not its training mixture): into the run's eval.csv
  time $G evaluate $R/ours_hard_g995/seed$k --scenario envs/scenarios/suite.yaml --arrival 1.0 0.8 0.3 --episodes 100 \
      -o $R/ours_hard_g995/seed$k/eval.csv
  # Table II at N = 8, 1.0 m, one folder per deployment and seed (gbsrl table reads each as a run dir)
  time $G evaluate results/before_suite_hard/ours/seed$k --n-agents 8 --arrival 1.0 --episodes 100 --screen-set escape_side=open \
      -o $N8/ours_open/seed$k/eval.csv
  for c in ours_hard ours_hard_g995; do
    src=results/runs/$c/seed$k; [ $c = ours_hard_g995 ] && src=$R/$c/seed$k
    time $G evaluate $src --scenario envs/scenarios/suite.yaml --n-agents 8 --arrival 1.0 --episodes 100 \
        -o $N8/$c/seed$k/eval.csv
    time $G evaluate $src --scenario envs/scenarios/suite.yaml --n-agents 8 --arrival 1.0 --episodes 100 \
        --screen-set escape_side=open -o $N8/${c}_open/seed$k/eval.csv
  done
done
for k in 3 4; do  # ours seeds 0-2 hold N = 8 in their eval.csv already
  time $G evaluate results/before_suite_hard/ours/seed$k --n-agents 8 --arrival 1.0 --episodes 100 -o $N8/ours/seed$k/eval.csv
done
for k in 0 1 2; do
  time $PY benchmarks/liveness_eval.py --runs $R/ours_hard_g998/seed$k --episodes 50 --variant open \
      -o $OUT/levers/lever_ours_hard_g998_seed$k.csv
done
mv $OUT/levers/*.csv results/levers/
for c in ours_hard_g995; do  # the lever kept for Table I; the others' models beside their lever cells
  for run in $R/$c/seed*; do
    dst=results/runs/$c/${run##*/}; mkdir -p $dst
    cp $run/config.yml $run/meta.json $run/monitor.csv $run/progress*.csv $run/eval*.csv $run/model.zip $dst/
  done
done
for c in ours_hard_walls ours_g995 ours_hard_g998; do
  for run in $R/$c/seed*; do
    dst=results/levers/runs/$c/${run##*/}; mkdir -p $dst
    cp $run/config.yml $run/meta.json $run/monitor.csv $run/progress*.csv $run/model.zip $dst/
  done
done
# the lever table over every pass: results/reproduce_levers_fifth.sh, run after this one, builds results/levers.md
$G table results/runs/*/seed* -o results
for d in ours ours_open ours_hard ours_hard_open ours_hard_g995 ours_hard_g995_open; do
  runs=$N8/$d/seed*; [ $d = ours ] && runs="results/before_suite_hard/ours/seed0 results/before_suite_hard/ours/seed1 results/before_suite_hard/ours/seed2 $N8/ours/seed*"
  $G table $runs -o $N8/tables_$d
done
