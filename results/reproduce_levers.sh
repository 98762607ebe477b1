#!/usr/bin/env bash
# Re-creates the second pass of the deadlock study (results/README.md, "Deadlocks, second pass"):
# two more levers beside zoo/ours.yml ((d) 5 seeds, (e) 3), 2M agent-steps per run on the suite, and the
# open escape side at evaluation on the committed ours and ours_yield models; then the lever table.
#   (d) zoo/ours_executed.yml: the screen's executed action in PPO's buffer, with its log-probability
#   (e) zoo/ours_hard.yml: the suite with more weight on its deadlock-prone scenarios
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
time $G sweep zoo/ours_hard.yml --seeds 0-2 --num-cpus 2 --runs-root $R --no-evaluate -o $OUT/sweep_hard
for k in 0 1 2 3 4; do
  # the lever table: the run's own screen, 50 trials per scenario, 1.0 m
  time $PY benchmarks/liveness_eval.py --runs $R/ours_executed/seed$k --episodes 50 --variant old \
      -o $OUT/levers/lever_ours_executed_seed$k.csv
  time $G evaluate $R/ours_executed/seed$k --scenario suite $HELD_OUT --arrival 1.0 --episodes 50 --no-screen
  time $G evaluate $R/ours_executed/seed$k --n-agents 4 8 --episodes 100
  if [ $k -le 2 ]; then
    time $PY benchmarks/liveness_eval.py --runs $R/ours_hard/seed$k --episodes 50 --variant old \
        -o $OUT/levers/lever_ours_hard_seed$k.csv
    # Table I's cells on the suite's own mixture (not its training mixture): into the run's eval.csv
    time $G evaluate $R/ours_hard/seed$k --scenario envs/scenarios/suite.yaml --arrival 1.0 0.8 0.3 --episodes 100 \
        -o $R/ours_hard/seed$k/eval.csv
  fi
  # the open escape side at evaluation, no retraining
  time $PY benchmarks/liveness_eval.py --runs results/runs/ours/seed$k --episodes 50 --variant open \
      -o $OUT/levers/lever_ours_open_eval_seed$k.csv
  time $PY benchmarks/liveness_eval.py --runs results/runs/ours_yield/seed$k --episodes 50 --variant open \
      -o $OUT/levers/lever_ours_yield_open_seed$k.csv
done
for run in $R/*/seed*; do
  dst=results/runs/${run#$R/}; mkdir -p $dst
  cp $run/config.yml $run/meta.json $run/monitor.csv $run/progress*.csv $run/eval*.csv $run/model.zip $dst/
done
mv $OUT/levers/*.csv results/levers/
$PY benchmarks/liveness_table.py results/levers/lever_*.csv -o results/levers.md \
    --name "ours_paper:old=paper's screen (0.2)" --name "ours_paper:new=(a) liveness, no retraining" \
    --name "ours_yield:old=(b) penalty, paper's screen" --name "ours_yield:new=(b) penalty + liveness at evaluation" \
    --name "ours_yield:open=(b) penalty + liveness, open side, at evaluation" \
    --name "ours:old=(c) both, trained with them (zoo/ours.yml)" --name "ours:open=(c) + open side at evaluation" \
    --name "ours_executed:old=(d) (c) + executed actions in PPO's buffer" \
    --name "ours_hard:old=(e) (c) on the harder mixture"
$G table results/runs/*/seed* -o results
