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
#   (t) (p) with fallback_turn=nominal alone: the lever cells, the corridor with 8 robots, Table II.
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
