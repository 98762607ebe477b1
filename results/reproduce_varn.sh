#!/usr/bin/env bash
# Re-creates the varying-N study of results/README.md ("Does the architecture matter?", 0.4): the
# ours family trained on the suite with N drawn per episode (zoo/ours_varn*.yml), evaluated on the
# suite at N = 4 (Table I, next to the 4-robot family), on random at N = 4 ... 32 (beyond the
# training n_max of 8: Table II's extension, beyond_nmax.md) and on the held-out scenarios.
# Run from the repository root: bash results/reproduce_varn.sh
# Wall time on 2 CPU cores, 3 Ray tasks of 1 thread at a time: see results/README.md.
set -euo pipefail
G=.venv/bin/gbsrl
R=runs/varn
make install
# training + Table I's evaluation (suite, N = 4, arrival 1.0 / 0.8 / 0.3 m, 100 trials each)
time $G sweep zoo/ours_varn.yml zoo/ours_varn_no_attention.yml --seeds 0-4 --num-cpus 3 --n-agents 4 \
    --runs-root $R -o $R/tables
time $G sweep zoo/ours_varn_no_gat.yml --seeds 0-4 --num-cpus 3 --n-agents 4 --runs-root $R -o $R/tables
# beyond n_max (8): random at N = 4 ... 32, the world grown at the training density above 8, 20 trials;
# (eval_random_beyond.csv: a run's eval_random.csv of the generalisation matrix stays as it is); the MLP
# actor cannot act on more slots than it was built for: its runs stop at N = 8
for run in $R/ours_varn/seed* $R/ours_varn_no_gat/seed* results/before_suite_hard/ours/seed* results/before_suite_hard/ours_no_gat/seed*; do
  time $G evaluate $run --scenario random --n-agents 4 8 12 16 32 --arrival 1.0 --episodes 20 \
      -o $run/eval_random_beyond.csv
done
for run in $R/ours_varn_no_attention/seed* results/before_suite_hard/ours_no_attention/seed*; do
  time $G evaluate $run --scenario random --n-agents 4 8 --arrival 1.0 --episodes 20 -o $run/eval_random_beyond.csv
done
# beyond n_max by the task rule (the rows of the 7 nearest robots: every actor acts), 20 trials
for run in $R/*/seed* results/before_suite_hard/ours/seed* results/before_suite_hard/ours_no_attention/seed*; do
  time $G evaluate $run --scenario random --n-agents 12 16 32 --zero-shot-rule task --arrival 1.0 --episodes 20 \
      -o $run/eval_random_task_beyond.csv
done
# the held-out deadlock scenarios, 1.0 m, 20 trials
for run in $R/*/seed*; do
  time $G evaluate $run --scenario corridor_long swap_crowd door --arrival 1.0 --episodes 20
done
# per method: each suite scenario and the held-out ones, 1.0 m, 50 trials, with the screen and without it
for run in results/before_suite_hard/ours_no_attention/seed* results/before_suite_hard/ours_no_gat/seed*; do
  time $G evaluate $run --scenario suite corridor_long swap_crowd door --arrival 1.0 --episodes 50
  time $G evaluate $run --scenario suite corridor_long swap_crowd door --arrival 1.0 --episodes 50 --no-screen
done
for run in $R/*/seed*; do
  time $G evaluate $run --scenario suite_varn corridor_long swap_crowd door --arrival 1.0 --episodes 20 --no-screen
done
# what is kept: configs, logs, evaluations and models (no checkpoints)
for run in $R/*/seed*; do
  dst=results/runs/${run#$R/}; mkdir -p $dst
  cp $run/config.yml $run/meta.json $run/monitor.csv $run/progress*.csv $run/eval*.csv $run/model.zip $dst/
done
$G table results/runs/*/seed* -o results
