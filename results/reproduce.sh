#!/usr/bin/env bash
# Re-creates results/ with the project's own commands: every config of zoo/ trained on the scenario
# suite (envs/scenarios/suite.yaml, N = 4, 8 worlds), 2M agent-steps per run for every config
# (PPO and off-policy families alike), 5 seeds for the PPO configs and 3 for the off-policy ones,
# then evaluated on the suite. Run from the repository root: bash results/reproduce.sh
# Wall time on 2 CPU cores, 2 Ray tasks of 1 thread at a time: see results/README.md.
set -euo pipefail
G=.venv/bin/gbsrl
R=runs/suite_sweep
make install
PPO=(zoo/ours.yml zoo/ours_no_attention.yml zoo/ours_no_gat.yml zoo/ours_no_cblf.yml zoo/mappo.yml)
OFF=(zoo/maddpg.yml zoo/matd3.yml zoo/masac.yml)
# training + Table I's evaluation (suite mixture, N = 4, arrival 1.0 / 0.8 / 0.3 m, 100 trials each)
time $G sweep "${PPO[@]}" "${OFF[@]}" --seeds 0-2 --runs-root $R
time $G sweep "${PPO[@]}" --seeds 3-4 --runs-root $R
# generalisation matrix: every run on each of the six scenarios, 1.0 m, 50 trials each
for run in $R/*/seed*; do time $G evaluate $run --scenario suite --arrival 1.0 --episodes 50; done
# Table II: ours at N = 4 .. 8 (the world stays 6 x 6 m)
for run in $R/ours/seed*; do time $G evaluate $run --n-agents 4 5 6 7 8 --episodes 100; done
# Table II beyond n_max: ours zero-shot at N = 16 on `random`, the world grown to 12 x 12 m (the mixture's geometry is fixed)
for k in 0 1 2 3 4; do
  mkdir -p results/zero_shot/suite/ours/seed$k; cp $R/ours/seed$k/config.yml results/zero_shot/suite/ours/seed$k/
  time $G evaluate $R/ours/seed$k --scenario random --n-agents 16 --arrival 1.0 --episodes 50 --out results/zero_shot/suite/ours/seed$k/eval.csv
done
$G table results/zero_shot/suite/ours/seed* -o results/zero_shot/suite
# what is kept: the configs, logs and evaluations of every run, the model of seed 0 of each config
rm -rf results/runs
for run in $R/*/seed*; do
  dst=results/runs/${run#$R/}; mkdir -p $dst
  cp $run/config.yml $run/meta.json $run/monitor.csv $run/progress*.csv $run/eval*.csv $dst/
  if [ ${run##*/} = seed0 ]; then cp $run/model.zip $dst/; if [ -f $run/model_vecnormalize.pkl ]; then cp $run/model_vecnormalize.pkl $dst/; fi; fi
done
$G table results/runs/*/seed* -o results
$G plot results/runs/{ours,ours_no_attention,ours_no_gat,ours_no_cblf,mappo,maddpg,matd3,masac}/seed* \
    -o results/learning_curves.png --title "scenario suite, N=4, 2M agent-steps per run"
