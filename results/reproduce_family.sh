#!/usr/bin/env bash
# Re-creates the 0.4 ours family of results/README.md ("The ours family on lever (i)"): zoo/ours.yml
# and its three ablations (ours_no_attention, ours_no_gat, ours_no_cblf), each trained on
# envs/scenarios/suite_hard.yaml with gamma 0.995, 5 seeds, 2M agent-steps per run, then evaluated:
# Table I on the suite's own mixture (the commands name it; the mixture file's evaluate_on: suite,
# which came after the runs, plays the same cells), Table II at N = 8 for ours, and the
# generalisation matrix at 1.0 m with and without the screen.
# Run from the repository root: bash results/reproduce_family.sh
# Wall time on 2 CPU cores: see results/README.md. The 0.3 runs of the family it replaces are
# kept in results/before_suite_hard/ (each run dir holds the config.yml it was trained with).
set -euo pipefail
G=.venv/bin/gbsrl
R=runs/family
HELD_OUT="corridor_long swap_crowd door"
make install
time $G sweep zoo/ours.yml zoo/ours_no_gat.yml zoo/ours_no_attention.yml zoo/ours_no_cblf.yml --seeds 0-4 --num-cpus 2 \
    --no-evaluate --runs-root $R -o $R/sweep
for k in 0 1 2 3 4; do
  run=$R/ours/seed$k
  # Table I and II: N = 4 and 8, 1.0 / 0.8 / 0.3 m, 100 trials per cell, on the suite's mixture
  time $G evaluate $run --scenario envs/scenarios/suite.yaml --n-agents 4 8 --episodes 100 -o $run/eval.csv
  # the generalisation matrix at 1.0 m, 50 trials per cell: the policy alone, then with its screen
  time $G evaluate $run --scenario suite $HELD_OUT --arrival 1.0 --episodes 50 --no-screen
  time $G evaluate $run --scenario suite $HELD_OUT --arrival 1.0 --episodes 50
done
for c in ours_no_gat ours_no_attention ours_no_cblf; do for k in 0 1 2 3 4; do
  # Table I (N = 4, 1.0 / 0.8 / 0.3 m, 100 trials per cell, on the suite's mixture)
  time $G evaluate $R/$c/seed$k --scenario envs/scenarios/suite.yaml --episodes 100 -o $R/$c/seed$k/eval.csv
done; done
for c in ours_no_gat ours_no_attention ours_no_cblf; do for k in 0 1 2 3 4; do
  # their generalisation matrix at 1.0 m, 50 trials per cell, with the screen and (where they have one) alone
  time $G evaluate $R/$c/seed$k --scenario suite $HELD_OUT --arrival 1.0 --episodes 50
  [ $c = ours_no_cblf ] || time $G evaluate $R/$c/seed$k --scenario suite $HELD_OUT --arrival 1.0 --episodes 50 --no-screen
done; done
# the 0.3 runs aside, the new ones in (configs, logs, evaluations and models; no checkpoints)
for c in ours ours_no_attention ours_no_gat ours_no_cblf; do
  mkdir -p results/before_suite_hard && rm -rf results/before_suite_hard/$c && mv results/runs/$c results/before_suite_hard/$c
  for run in $R/$c/seed*; do
    dst=results/runs/$c/${run##*/}; mkdir -p $dst
    cp $run/config.yml $run/meta.json $run/monitor.csv $run/progress*.csv $run/eval*.csv $run/model.zip $dst/
  done
done
$G table results/runs/*/seed* -o results
$G table results/before_suite_hard/*/seed* -o results/before_suite_hard
$G plot results/runs/{ours,ours_no_attention,ours_no_gat,ours_no_cblf,mappo,maddpg,matd3,masac}/seed* \
    -o results/learning_curves.png --title "scenario suite, N=4, 2M agent-steps per run"
