#!/usr/bin/env bash
# Re-creates results/ with the project's own commands: every config of zoo/ trained on the scenario
# suite (envs/scenarios/suite.yaml, N = 4, 8 worlds), 2M agent-steps per run for every config
# (PPO and off-policy families alike), 5 seeds for the PPO configs and 3 for the off-policy ones,
# then evaluated on the suite. Run from the repository root: bash results/reproduce.sh
# Wall time on 2 CPU cores, 2 Ray tasks of 1 thread at a time: see results/README.md.
# The new runs are built beside the old ones (results/.reproduce); results/runs and
# results/zero_shot/suite are replaced only once everything new exists, then the tables and the
# curves are rebuilt from them. A run cut short leaves results/ as it was; run it again: the sweeps
# skip the finished runs.
set -euo pipefail
G=.venv/bin/gbsrl
R=runs/suite_sweep
STAGE=results/.reproduce
make install
PPO=(zoo/ours.yml zoo/ours_no_attention.yml zoo/ours_no_gat.yml zoo/ours_no_cblf.yml zoo/mappo.yml)
OFF=(zoo/maddpg.yml zoo/matd3.yml zoo/masac.yml)
# training + Table I's evaluation (suite mixture, N = 4, arrival 1.0 / 0.8 / 0.3 m, 100 trials each),
# as the seeds were run for results/README.md: seed 0, seeds 1-2 (every config), seeds 3-4 (PPO only)
time $G sweep "${PPO[@]}" "${OFF[@]}" --seeds 0 --runs-root $R
time $G sweep "${PPO[@]}" "${OFF[@]}" --seeds 1-2 --runs-root $R
time $G sweep "${PPO[@]}" --seeds 3-4 --runs-root $R
# generalisation matrix: every run on each of the six scenarios, 1.0 m, 50 trials each
for run in $R/*/seed*; do time $G evaluate $run --scenario suite --arrival 1.0 --episodes 50; done
# Table II: ours at N = 4 .. 8 (the world stays 6 x 6 m)
for run in $R/ours/seed*; do time $G evaluate $run --n-agents 4 5 6 7 8 --episodes 100; done
rm -rf $STAGE
# Table II beyond n_max: ours zero-shot at N = 16 on `random`, the world grown to 12 x 12 m (the mixture's
# geometry is fixed); -o DIR/eval.csv puts the run's config.yml beside it, for gbsrl table
for k in 0 1 2 3 4; do
  time $G evaluate $R/ours/seed$k --scenario random --n-agents 16 --arrival 1.0 --episodes 50 \
      -o $STAGE/zero_shot/suite/ours/seed$k/eval.csv
done
# what is kept: the configs, logs and evaluations of every run, the model of seed 0 of each config
for run in $R/*/seed*; do
  dst=$STAGE/runs/${run#$R/}; mkdir -p $dst
  cp $run/config.yml $run/meta.json $run/monitor.csv $run/progress*.csv $run/eval*.csv $dst/
  if [ ${run##*/} = seed0 ]; then cp $run/model.zip $dst/; fi
done
# the swap: each folder replaced in one step, once its new version is complete
swap() { rm -rf "$2.old"; if [ -e "$2" ]; then mv "$2" "$2.old"; fi; mkdir -p "$(dirname "$2")"; mv "$1" "$2"; rm -rf "$2.old"; }
swap $STAGE/runs results/runs
swap $STAGE/zero_shot/suite results/zero_shot/suite
rm -rf $STAGE
$G table results/zero_shot/suite/ours/seed* -o results/zero_shot/suite
$G table results/runs/*/seed* -o results
$G plot results/runs/{ours,ours_no_attention,ours_no_gat,ours_no_cblf,mappo,maddpg,matd3,masac}/seed* \
    -o results/learning_curves.png --title "scenario suite, N=4, 2M agent-steps per run"
