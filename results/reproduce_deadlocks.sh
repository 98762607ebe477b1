#!/usr/bin/env bash
# Re-creates the deadlock study of results/README.md ("Deadlocks", version 0.3): the ours family
# with the screen's liveness layer and the intervention penalty (zoo/ours.yml), the paper's screen
# (zoo/ours_paper.yml) and the penalty alone (zoo/ours_yield.yml), 2M agent-steps per run on the
# scenario suite, then the evaluations, the lever table and the tables.
# Run from the repository root: bash results/reproduce_deadlocks.sh
# Wall time on 2 CPU cores, 3 Ray tasks of 1 thread at a time: see results/README.md.
set -euo pipefail
G=.venv/bin/gbsrl
PY=.venv/bin/python
R=runs/deadlocks
OUT=results/.reproduce_deadlocks
make install
rm -rf $OUT && mkdir -p $OUT/levers
# training + Table I's evaluation (suite mixture, N = 4, arrival 1.0 / 0.8 / 0.3 m, 100 trials each)
time $G sweep zoo/ours.yml --seeds 0-4 --num-cpus 3 --runs-root $R -o $OUT/sweep_ours
time $G sweep zoo/ours_paper.yml zoo/ours_yield.yml zoo/ours_no_attention.yml zoo/ours_no_gat.yml --seeds 0-4 \
    --num-cpus 3 --runs-root $R -o $OUT/sweep_rest
HELD_OUT="corridor_long swap_crowd door"
for k in 0 1 2 3 4; do
  run=$R/ours/seed$k
  # the generalisation matrix: each suite scenario and the held-out ones, 1.0 and 0.3 m, 50 trials, with the screen ...
  time $G evaluate $run --scenario suite $HELD_OUT --arrival 1.0 0.3 --episodes 50
  # ... and the policy alone (learned safety), 1.0 m
  time $G evaluate $run --scenario suite $HELD_OUT --arrival 1.0 --episodes 50 --no-screen
  # the lever table's (c): the run's own screen, with the smallest h of every cell
  time $PY benchmarks/liveness_eval.py --runs $run --episodes 50 --variant old -o $OUT/levers/lever_ours_seed$k.csv
  # Table I and II: the suite mixture at N = 4 (the sweep's cells again, bit for bit) and 8, every arrival
  # distance, 100 trials (rewrites eval.csv)
  time $G evaluate $run --n-agents 4 8 --episodes 100
done
for c in ours_paper ours_yield; do for k in 0 1 2 3 4; do
  # the lever table's (a) and (b): each run with its own screen (old) and with the liveness layer (new)
  time $PY benchmarks/liveness_eval.py --runs $R/$c/seed$k --episodes 30 --variant old new -o $OUT/levers/lever_${c}_seed$k.csv
done; done
$PY benchmarks/liveness_table.py $OUT/levers/lever_*.csv -o $OUT/levers.md \
    --name "ours_paper:old=paper's screen (0.2)" --name "ours_paper:new=(a) liveness, no retraining" \
    --name "ours_yield:old=(b) penalty, paper's screen" --name "ours_yield:new=(b) penalty + liveness at evaluation" \
    --name "ours:old=(c) both, trained with them (zoo/ours.yml)"
# what is kept: the configs, logs, evaluations and models of every run (no checkpoints)
for run in $R/*/seed*; do
  dst=$OUT/runs/${run#$R/}; mkdir -p $dst
  cp $run/config.yml $run/meta.json $run/monitor.csv $run/progress*.csv $run/eval*.csv $run/model.zip $dst/
done
# swap the new runs in only once every one of them is complete
for c in ours ours_paper ours_yield ours_no_attention ours_no_gat; do rm -rf results/runs/$c; mv $OUT/runs/$c results/runs/$c; done
mkdir -p results/levers && mv $OUT/levers/*.csv results/levers/ && mv $OUT/levers.md results/levers.md
$G table results/runs/*/seed* -o results
