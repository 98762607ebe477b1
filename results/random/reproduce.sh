#!/usr/bin/env bash
# Re-creates results/random/ (version 0.3's single-seed runs on the `random` scenario) with the
# project's own commands (about 1 h 30 min on 2 CPU cores, one training at a time). Run from the
# repository root: bash results/random/reproduce.sh. The runs were made when the zoo trained on
# `random`; since the zoo trains on the suite, every training here says --set env.scenario=random.
set -euo pipefail
G=.venv/bin/gbsrl
make install
# Table I / II rows: every config with the same budget (2M agent-steps), seed 0
for c in ours mappo ours_no_cblf ours_no_attention ours_no_gat maddpg matd3 masac; do
  rm -rf runs/$c/seed0
  time $G train zoo/$c.yml --no-progress --log-every 120 --set env.scenario=random
  if [ $c = ours ]; then n="--n-agents 4 5 6 7 8"; else n=""; fi
  time $G evaluate runs/$c/seed0 --episodes 100 $n
done
# Measurements of the options (seed 0): the R_c-only critic and MAPPO's value normalisation (1M agent-steps), GATv2 (500k)
rm -rf runs/ours_comm/seed0 runs/mappo_valuenorm/seed0 runs/ours_gatv2/seed0
time $G train zoo/ours.yml --no-progress --log-every 120 --set env.scenario=random --run-dir runs/ours_comm/seed0 --set name=ours_comm \
  --set policy_kwargs.critic_graph=comm --timesteps 1000000
time $G evaluate runs/ours_comm/seed0 --episodes 100
time $G train zoo/mappo.yml --no-progress --log-every 120 --set env.scenario=random --run-dir runs/mappo_valuenorm/seed0 --set name=mappo_valuenorm \
  --set scale_reward=false --set policy_kwargs.value_norm=running --timesteps 1000000
time $G evaluate runs/mappo_valuenorm/seed0 --episodes 100
time $G train zoo/ours.yml --no-progress --log-every 120 --set env.scenario=random --run-dir runs/ours_gatv2/seed0 --set name=ours_gatv2 \
  --set policy_kwargs.gat_version=2 --timesteps 500000
time $G evaluate runs/ours_gatv2/seed0 --episodes 100
main=(ours mappo ours_no_cblf ours_no_attention ours_no_gat maddpg matd3 masac)
for n in "${main[@]}" ours_comm mappo_valuenorm ours_gatv2; do
  mkdir -p results/random/runs/$n/seed0
  cp runs/$n/seed0/{config.yml,meta.json,monitor.csv,progress.csv,eval.csv,eval_episodes.csv,model.zip} results/random/runs/$n/seed0/
  if [ -f runs/$n/seed0/model_vecnormalize.pkl ]; then cp runs/$n/seed0/model_vecnormalize.pkl results/random/runs/$n/seed0/; fi
done
runs=("${main[@]/#/results/random/runs/}"); runs=("${runs[@]/%//seed0}")
$G table "${runs[@]}" -o results/random
$G plot "${runs[@]}" -o results/random/learning_curves.png --title "random scenario, N=4, 2M agent-steps each, seed 0"
.venv/bin/python results/learning_speed.py results/random/before/ours/seed0 \
    results/random/runs/{ours,ours_comm,ours_gatv2,mappo,mappo_valuenorm,ours_no_cblf,ours_no_attention,ours_no_gat,maddpg,matd3,masac}/seed0 \
    > results/random/learning_speed.txt
$G render --run-dir runs/ours/seed0 --seed 1000000 --arrival 1.0 --every 5 \
    --strip results/random/episode_ours_strip.png -o results/random/episode_ours.gif
