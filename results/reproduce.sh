#!/usr/bin/env bash
# Re-creates everything in results/ from scratch with the project's own commands (about 40 min
# on 2 CPU cores). Run from the repository root: bash results/reproduce.sh
set -euo pipefail
rm -rf runs/ours/seed0 runs/mappo/seed0
time make train                                   # = gbsrl train zoo/ours.yml
time .venv/bin/gbsrl train zoo/mappo.yml          # the same budget
time .venv/bin/gbsrl evaluate runs/ours/seed0 --episodes 100 --n-agents 4 5 6 7 8
time .venv/bin/gbsrl evaluate runs/mappo/seed0 --episodes 100
for c in ours_no_cblf ours_no_attention ours_no_gat; do   # the ablations, same budget
  rm -rf runs/$c/seed0
  time .venv/bin/gbsrl train zoo/$c.yml --no-progress
  time .venv/bin/gbsrl evaluate runs/$c/seed0 --episodes 100
done
for n in ours mappo ours_no_cblf ours_no_attention ours_no_gat; do
  mkdir -p results/runs/$n/seed0
  cp runs/$n/seed0/{config.yml,meta.json,monitor.csv,progress.csv,eval.csv,eval_episodes.csv,model.zip,model_vecnormalize.pkl} \
     results/runs/$n/seed0/
done
runs=(results/runs/{ours,mappo,ours_no_cblf,ours_no_attention,ours_no_gat}/seed0)
.venv/bin/gbsrl table "${runs[@]}" -o results
.venv/bin/gbsrl plot "${runs[@]}" -o results/learning_curves.png --title "random scenario, N=4, 2M agent-steps each"
.venv/bin/gbsrl render --run-dir runs/ours/seed0 --seed 1000000 --arrival 1.0 --every 5 \
    --strip results/episode_ours_strip.png -o results/episode_ours.gif
