#!/usr/bin/env bash
# Re-creates everything in results/ from scratch with the project's own commands (about 20 min
# on 2 CPU cores). Run from the repository root: bash results/reproduce.sh
set -euo pipefail
rm -rf runs/ours/seed0 runs/mappo/seed0
time make train                                   # = gbsrl train zoo/ours.yml
time .venv/bin/gbsrl train zoo/mappo.yml          # the same budget
time .venv/bin/gbsrl evaluate runs/ours/seed0 --episodes 100 --n-agents 4 5 6 7 8
time .venv/bin/gbsrl evaluate runs/mappo/seed0 --episodes 100
for n in ours mappo; do
  mkdir -p results/runs/$n/seed0
  cp runs/$n/seed0/{config.yml,meta.json,monitor.csv,progress.csv,eval.csv,eval_episodes.csv,model.zip,model_vecnormalize.pkl} \
     results/runs/$n/seed0/
done
.venv/bin/gbsrl table results/runs/ours/seed0 results/runs/mappo/seed0 -o results/table1.csv
.venv/bin/gbsrl plot results/runs/ours/seed0 results/runs/mappo/seed0 -o results/learning_curves.png \
    --title "ours vs MAPPO, random scenario, N=4"
.venv/bin/gbsrl render --run-dir runs/ours/seed0 --seed 1000000 --arrival 1.0 --every 5 \
    --strip results/episode_ours_strip.png -o results/episode_ours.gif
