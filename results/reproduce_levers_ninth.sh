#!/usr/bin/env bash
# Re-creates the ninth pass of the deadlock study (results/README.md, "Deadlocks, ninth pass"):
#   (r) the shipped ours (results/runs/ours/seed0-4) deployed as (p) (the open side, r_safe 0.15 m) with
#       stall_count=since_progress: a stall counts the screened steps since the robot last moved
#       stall_distance, not only those in a row, so a robot that the policy turns one way and the screen
#       turns back, every other step, stalls and escapes. No retraining. The lever cells
#       (benchmarks/liveness_eval.py, 50 trials per scenario at 1.0 m), the corridor with 8 robots
#       (50 trials), Table II (the suite's mixture with 8 robots, 100 trials) and Table I (4 robots,
#       1.0 / 0.8 / 0.3 m, 100 trials), the same cells as (p) in results/reproduce_levers_eighth.sh.
#   (s) (r) with fallback_turn=nominal: a robot the screen stops turns in place the way its policy asks
#       (an escaping robot to its escape's side), not toward the most open beam; and
#   (t) (p) with fallback_turn=nominal alone: the lever cells, the corridor with 8 robots, Table II;
#       and (s) on Table I; then (s) against (p) on 150 trials of the door and dense.
# then the lever table over every pass (results/levers.md) and the per-seed tables.
# Run from the repository root: bash results/reproduce_levers_ninth.sh
# Wall time on 2 CPU cores (two evaluations at a time): see results/README.md.
set -euo pipefail
G=.venv/bin/gbsrl
PY=.venv/bin/python
L=results/levers
S=results/levers/stall
make install
mkdir -p $S
ev() { OMP_NUM_THREADS=1 $G evaluate "$@" --threads 1 --no-progress --log-every -1; }
one_seed() {
  local k=$1 run=results/runs/ours/seed$1
  local D=(--screen-set escape_side=open --screen-set r_safe=0.15 --screen-set stall_count=since_progress)
  OMP_NUM_THREADS=1 $PY benchmarks/liveness_eval.py --runs $run --episodes 50 --variant open+r0.15+sp \
      -o $L/lever_ours_open_r015_sp_seed$k.csv
  ev $run --scenario corridor --n-agents 8 --arrival 1.0 --episodes 50 "${D[@]}" -o $S/corridor_n8/seed$k/
  ev $run --n-agents 8 --arrival 1.0 --episodes 100 "${D[@]}" -o $S/table2/seed$k/
  ev $run --arrival 1.0 0.8 0.3 --episodes 100 "${D[@]}" -o $S/table1/seed$k/
}
for k in 0 1 2 3 4; do
  one_seed $k > $S/seed$k.log 2>&1 &
  if (( $(jobs -r | wc -l) >= 2 )); then wait -n; fi
done
wait
# (s) and (t): the fallback turns the policy's way
turns() {
  local k=$1 v=$2 dir=$3 run=results/runs/ours/seed$1
  local D=(--screen-set escape_side=open --screen-set r_safe=0.15 --screen-set fallback_turn=nominal)
  [[ $v == open+r0.15+sp+nt ]] && D+=(--screen-set stall_count=since_progress)
  OMP_NUM_THREADS=1 $PY benchmarks/liveness_eval.py --runs $run --episodes 50 --variant $v \
      -o $L/lever_ours_${dir}_seed$k.csv
  ev $run --scenario corridor --n-agents 8 --arrival 1.0 --episodes 50 "${D[@]}" -o $S/$dir/corridor_n8/seed$k/
  ev $run --n-agents 8 --arrival 1.0 --episodes 100 "${D[@]}" -o $S/$dir/table2/seed$k/
}
for v in open+r0.15+sp+nt:open_r015_sp_nt open+r0.15+nt:open_r015_nt; do for k in 0 1 2 3 4; do
  mkdir -p $S/${v#*:}
  turns $k ${v%%:*} ${v#*:} > $S/${v#*:}/seed$k.log 2>&1 &
  if (( $(jobs -r | wc -l) >= 2 )); then wait -n; fi
done; done
wait
# (s): Table I (4 robots, 1.0 / 0.8 / 0.3 m, 100 trials)
for k in 0 1 2 3 4; do
  ev results/runs/ours/seed$k --arrival 1.0 0.8 0.3 --episodes 100 --screen-set escape_side=open --screen-set r_safe=0.15 \
      --screen-set stall_count=since_progress --screen-set fallback_turn=nominal -o $S/open_r015_sp_nt/table1/seed$k/ \
      > $S/open_r015_sp_nt/table1_seed$k.log 2>&1 &
  if (( $(jobs -r | wc -l) >= 2 )); then wait -n; fi
done
wait
# (s) against (p) on fresh trials: 150 trials of the door and dense per seed (trials 50-149 were not
# looked at when (s) was chosen)
P=(--screen-set escape_side=open --screen-set r_safe=0.15)
D=("${P[@]}" --screen-set stall_count=since_progress --screen-set fallback_turn=nominal)
mkdir -p $S/confirm
for k in 0 1 2 3 4; do for v in s p; do
  if [[ $v == s ]]; then X=("${D[@]}"); else X=("${P[@]}"); fi
  ev results/runs/ours/seed$k --scenario door dense --arrival 1.0 --episodes 150 "${X[@]}" -o $S/confirm/$v/seed$k/ \
      > $S/confirm/${v}_seed$k.log 2>&1 &
  if (( $(jobs -r | wc -l) >= 2 )); then wait -n; fi
done; done
wait
# the lever table over every pass (results/reproduce_levers.sh, _fourth.sh, _fifth.sh and _eighth.sh first)
$PY benchmarks/liveness_table.py results/levers/lever_*.csv -o results/levers.md \
    --name "ours_paper:old=paper's screen (0.2)" --name "ours_paper:new=(a) liveness, no retraining" \
    --name "ours_yield:old=(b) penalty, paper's screen" --name "ours_yield:new=(b) penalty + liveness at evaluation" \
    --name "ours_yield:open=(b) penalty + liveness, open side, at evaluation" \
    --name "ours:old=(c) both, trained with them (zoo/ours.yml)" --name "ours:open=(c) + open side at evaluation" \
    --name "ours_executed:old=(d) (c) + executed actions in PPO's buffer" \
    --name "ours_hard:old=(e) (c) on the harder mixture" --name "ours_hard:open=(e) + open side at evaluation" \
    --name "ours_hard_open:old=(f) (e) trained with the open side" \
    --name "ours_walls:old=(g) (f) on walls with the gap off the way" \
    --name "ours_hard_walls:old=(h) (e) with a few walls off the way" \
    --name "ours_hard_walls:open=(h) + open side at evaluation" \
    --name "ours_hard_g995:open=(i) (e) with gamma 0.995, open side at evaluation" \
    --name "ours_g995:open=(j) (c) with gamma 0.995, open side at evaluation" \
    --name "ours_hard_g998:open=(k) (e) with gamma 0.998, open side at evaluation" \
    --name "ours_walls_g995:open=(l) (i) with a few walls off the way, open side at evaluation" \
    --name "ours_open:old=(m) (i) trained with the open side" \
    --name "ours_crowd:open=(n) (i) with a corridor of 8 robots, open side at evaluation" \
    --name "ours:open+r0.15=(p) (i) deployed with r_safe 0.15 and the open side" \
    --name "ours_r015:open=(q) (i) trained with r_safe 0.15, open side at evaluation" \
    --name "ours:open+r0.15+sp=(r) (p) with stalls counted since the last progress" \
    --name "ours:open+r0.15+sp+nt=(s) (r) with the fallback turning the policy's way" \
    --name "ours:open+r0.15+nt=(t) (p) with the fallback turning the policy's way"
# the per-seed tables
T=benchmarks/seed_table.py
VR=screen-escape-side-open-r-safe-0.15
VS=$VR-stall-count-since-progress
VT=$VR-fallback-turn-nominal
VST=$VR-fallback-turn-nominal-stall-count-since-progress  # the order of the --screen-set flags of turns()
VST1=$VR-stall-count-since-progress-fallback-turn-nominal  # (s)'s Table I: the flags in the deployment's order
$PY $T --runs "(p)=$L/r_safe/corridor_n8/seed*" --variant "(p)=$VR" --runs "(r)=$S/corridor_n8/seed*" --variant "(r)=$VS" \
    --runs "(s)=$S/open_r015_sp_nt/corridor_n8/seed*" --variant "(s)=$VST" \
    --runs "(t)=$S/open_r015_nt/corridor_n8/seed*" --variant "(t)=$VT" --scenarios corridor -o $S/seed_table_corridor_n8.md
$PY $T --runs "(p)=$L/r_safe/table2/seed*" --variant "(p)=$VR" --runs "(r)=$S/table2/seed*" --variant "(r)=$VS" \
    --runs "(s)=$S/open_r015_sp_nt/table2/seed*" --variant "(s)=$VST" \
    --runs "(t)=$S/open_r015_nt/table2/seed*" --variant "(t)=$VT" --scenarios suite -o $S/seed_table_table2.md
for a in 1.0 0.8 0.3; do
  $PY $T --runs "(p)=$L/r_safe/table1/seed*" --variant "(p)=$VR" --runs "(r)=$S/table1/seed*" --variant "(r)=$VS" \
      --runs "(s)=$S/open_r015_sp_nt/table1/seed*" --variant "(s)=$VST1" --scenarios suite --arrival $a \
      -o $S/seed_table_table1_$a.md
done
# the confirmation: all 150 trials, then trials 50-149 alone (not played by the 50-trial cells (s) was chosen on)
for t in 0:150 50:150; do
  $PY $T --runs "(p)=$S/confirm/p/seed*" --variant "(p)=$VR" --runs "(s)=$S/confirm/s/seed*" --variant "(s)=$VST1" \
      --scenarios door dense --trials $t -o $S/confirm/seed_table_trials_${t/:/-}.md
done
# (s) slow or stuck: the corridor with 8 robots with three times the time limit
for k in 0 1 2 3 4; do
  ev results/runs/ours/seed$k --scenario corridor_t1800 --n-agents 8 --arrival 1.0 --episodes 50 "${D[@]}" \
      -o $S/confirm/corridor_n8_t1800/seed$k/ > $S/confirm/corridor_n8_t1800_seed$k.log 2>&1 &
  if (( $(jobs -r | wc -l) >= 2 )); then wait -n; fi
done
wait
$PY $T --runs "(s), 1,800 steps=$S/confirm/corridor_n8_t1800/seed*" --variant "(s), 1,800 steps=$VST1" --scenarios corridor_t1800 \
    -o $S/confirm/seed_table_corridor_n8_t1800.md
OMP_NUM_THREADS=1 $PY benchmarks/timeout_anatomy.py --runs results/runs/ours/seed2 --scenarios corridor --n-agents 8 \
    --variant open+r0.15+sp+nt --episodes 50 -o $S/confirm/anatomy_corridor_n8_seed2.csv > $S/confirm/anatomy_corridor_n8_seed2.log
