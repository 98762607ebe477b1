#!/usr/bin/env bash
# Re-creates the eighth pass of the deadlock study (results/README.md, "Deadlocks, eighth pass"):
#   (o) zoo/ours_guided.yml: ours trained with the map-based guide (2M agent-steps), seeds 0-1, deployed
#       as trained (--guide map) with the open side: the door, the corridor, the corridor with 8 robots
#   (p) the shipped ours (results/runs/ours/seed0-4) deployed with the open side and the safety radius
#       r_safe 0.15 m instead of 0.2, no retraining: the lever cells (benchmarks/liveness_eval.py, 50
#       trials per scenario at 1.0 m), the corridor with 8 robots (50 trials), Table II (the suite's mixture
#       with 8 robots, 100 trials) and Table I (4 robots, 1.0 / 0.8 / 0.3 m, 100 trials); first the scan
#       that chose 0.15 among 0.125, 0.15 and 0.175 on seeds 0 and 1
#   (q) zoo/ours_r015.yml: ours trained with r_safe 0.15 (2M agent-steps, 5 seeds), deployed with its own
#       screen and the open side: the lever cells, the corridor with 8 robots and Table II
# then the per-seed tables (results/reproduce_levers_ninth.sh builds the lever table over every pass).
# Run from the repository root: bash results/reproduce_levers_eighth.sh
# Wall time on 2 CPU cores (two evaluations at a time): see results/README.md.
set -euo pipefail
G=.venv/bin/gbsrl
PY=.venv/bin/python
R=runs/levers
L=results/levers
make install
mkdir -p $L/r_safe $L/guided
ev() { OMP_NUM_THREADS=1 $G evaluate "$@" --threads 1 --no-progress --log-every -1; }
open=(--screen-set escape_side=open)
# (p) the scan, seeds 0 and 1 (at 0.15 m the same trials as seeds 0-1 of the five-seed cells below: the scan's
# table reads these folders)
scan() {
  local k=$1 r=$2 run=results/runs/ours/seed$1 S=(--screen-set escape_side=open --screen-set r_safe=$2)
  ev $run --scenario door corridor dense random --arrival 1.0 --episodes 50 "${S[@]}" -o $L/r_safe/scan/r$r/seed$k/
  ev $run --scenario corridor --n-agents 8 --arrival 1.0 --episodes 50 "${S[@]}" -o $L/r_safe/scan/r$r/n8_seed$k/
}
for r in 0.125 0.15 0.175; do for k in 0 1; do
  scan $k $r > $L/r_safe/scan_r${r}_seed$k.log 2>&1 &
  if (( $(jobs -r | wc -l) >= 2 )); then wait -n; fi
done; done
wait
# (p) all five seeds
one_seed() {
  local k=$1 run=results/runs/ours/seed$1 S=(--screen-set escape_side=open --screen-set r_safe=0.15)
  OMP_NUM_THREADS=1 $PY benchmarks/liveness_eval.py --runs $run --episodes 50 --variant open+r0.15 \
      -o $L/lever_ours_open_r015_seed$k.csv
  ev $run --scenario corridor --n-agents 8 --arrival 1.0 --episodes 50 "${S[@]}" -o $L/r_safe/corridor_n8/seed$k/
  ev $run --n-agents 8 --arrival 1.0 --episodes 100 "${S[@]}" -o $L/r_safe/table2/seed$k/
  ev $run --arrival 1.0 0.8 0.3 --episodes 100 "${S[@]}" -o $L/r_safe/table1/seed$k/
  ev $run --arrival 0.8 --episodes 100 "${open[@]}" -o $L/r_safe/table1_open_side_0.8/seed$k/  # the open side alone at 0.8 m
}
for k in 0 1 2 3 4; do
  one_seed $k > $L/r_safe/seed$k.log 2>&1 &
  if (( $(jobs -r | wc -l) >= 2 )); then wait -n; fi
done
wait
# (p) slow or stuck: the seeds whose dense and door cells fell short, with three times the time limit
for k in 2 3 4; do
  ev results/runs/ours/seed$k --scenario dense_t1800 door_t1800 --arrival 1.0 --episodes 50 --screen-set escape_side=open \
      --screen-set r_safe=0.15 -o $L/r_safe/time_x3/seed$k/ > $L/r_safe/time_x3_seed$k.log 2>&1
done
OMP_NUM_THREADS=1 $PY benchmarks/timeout_anatomy.py --runs results/runs/ours/seed3 results/runs/ours/seed4 --variant open+r0.15 \
    --episodes 50 --scenarios dense door -o $L/r_safe/anatomy_seed3_4.csv
# (p) with the map-based guide on top: the door, dense and the corridor with 8 robots
pg() {
  local k=$1 run=results/runs/ours/seed$1 S=(--screen-set escape_side=open --screen-set r_safe=0.15 --guide map)
  ev $run --scenario door dense --arrival 1.0 --episodes 50 "${S[@]}" -o $L/r_safe/guide/seed$k/
  ev $run --scenario corridor --n-agents 8 --arrival 1.0 --episodes 50 "${S[@]}" -o $L/r_safe/guide/n8_seed$k/
}
mkdir -p $L/r_safe/guide
for k in 0 1 2 3 4; do
  pg $k > $L/r_safe/guide/seed$k.log 2>&1 &
  if (( $(jobs -r | wc -l) >= 2 )); then wait -n; fi
done
wait
# (o) trained with the guide, seeds 0 and 1
OMP_NUM_THREADS=1 $G sweep zoo/ours_guided.yml --seeds 0-1 --num-cpus 2 --runs-root $R --no-evaluate -o $R/sweep_guided
for k in 0 1; do
  run=$R/ours_guided/seed$k dst=$L/runs/ours_guided/seed$k; mkdir -p $dst
  cp $run/config.yml $run/meta.json $run/monitor.csv $run/progress*.csv $run/model.zip $dst/
done
guided() {
  local k=$1 run=$R/ours_guided/seed$1 S=(--screen-set escape_side=open --guide map)
  ev $run --scenario door corridor --arrival 1.0 --episodes 50 "${S[@]}" -o $L/guided/seed$k/
  ev $run --scenario corridor --n-agents 8 --arrival 1.0 --episodes 50 "${S[@]}" -o $L/guided/n8_seed$k/
}
guided 0 > $L/guided/seed0.log 2>&1 &
guided 1 > $L/guided/seed1.log 2>&1
wait
# (q) trained with r_safe 0.15, five seeds
OMP_NUM_THREADS=1 $G sweep zoo/ours_r015.yml --seeds 0-4 --num-cpus 2 --runs-root $R --no-evaluate -o $R/sweep_r015
trained() {
  local k=$1 run=$R/ours_r015/seed$1
  OMP_NUM_THREADS=1 $PY benchmarks/liveness_eval.py --runs $run --episodes 50 --variant open \
      -o $L/lever_ours_r015_seed$k.csv
  ev $run --scenario corridor --n-agents 8 --arrival 1.0 --episodes 50 "${open[@]}" -o $L/r_safe/trained/corridor_n8/seed$k/
  ev $run --n-agents 8 --arrival 1.0 --episodes 100 "${open[@]}" -o $L/r_safe/trained/table2/seed$k/
}
for k in 0 1 2 3 4; do
  dst=$L/runs/ours_r015/seed$k; mkdir -p $dst
  cp $R/ours_r015/seed$k/{config.yml,meta.json,monitor.csv,progress.csv,model.zip} $dst/
  trained $k > $L/r_safe/trained_seed$k.log 2>&1 &
  if (( $(jobs -r | wc -l) >= 2 )); then wait -n; fi
done
wait
# the lever table over every pass: results/reproduce_levers_ninth.sh builds it (run this script first)
# the per-seed tables
T=benchmarks/seed_table.py
V=screen-escape-side-open
VR=screen-escape-side-open-r-safe-0.15
$PY $T --runs "open side=$L/corridor_n8/ours_open_side/seed*" --variant "open side=$V" \
    --runs "open side, r_safe 0.15=$L/r_safe/corridor_n8/seed*" --variant "open side, r_safe 0.15=$VR" \
    --scenarios corridor -o $L/r_safe/corridor_n8/seed_table.md
$PY $T --runs "open side=$L/n8/ours_hard_g995_open/seed*" --runs "open side, r_safe 0.15=$L/r_safe/table2/seed*" \
    --variant "open side, r_safe 0.15=$VR" --scenarios suite -o $L/r_safe/table2/seed_table.md
# (p) with the guide
$PY $T --runs "(p) + guide=$L/r_safe/guide/seed*" --variant "(p) + guide=${VR}_guide-map" --scenarios door dense \
    -o $L/r_safe/guide/seed_table.md
$PY $T --runs "(p)=$L/r_safe/corridor_n8/seed*" --variant "(p)=$VR" --runs "(p) + guide=$L/r_safe/guide/n8_seed*" \
    --variant "(p) + guide=${VR}_guide-map" --scenarios corridor -o $L/r_safe/guide/seed_table_corridor_n8.md
# (q) against (p)
$PY $T --runs "(p)=$L/r_safe/corridor_n8/seed*" --variant "(p)=$VR" --runs "(q)=$L/r_safe/trained/corridor_n8/seed*" \
    --variant "(q)=$V" --scenarios corridor -o $L/r_safe/trained/corridor_n8/seed_table.md
$PY $T --runs "(p)=$L/r_safe/table2/seed*" --variant "(p)=$VR" --runs "(q)=$L/r_safe/trained/table2/seed*" \
    --variant "(q)=$V" --scenarios suite -o $L/r_safe/trained/table2/seed_table.md
for a in 1.0 0.8 0.3; do
  first=$L/guide/table1_open_side
  [[ $a == 0.8 ]] && first=$L/r_safe/table1_open_side_0.8
  $PY $T --runs "open side=$first/seed*" --variant "open side=$V" \
      --runs "open side, r_safe 0.15=$L/r_safe/table1/seed*" --variant "open side, r_safe 0.15=$VR" --scenarios suite \
      --arrival $a -o $L/r_safe/table1/seed_table_$a.md
done
