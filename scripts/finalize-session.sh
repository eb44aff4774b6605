#!/usr/bin/env bash
# Stops the background training runs, exports their newest checkpoints as policies, and measures
# the experiments and benchmarks into out/final/ (the figures quoted in the README and issue notes).
set -uo pipefail
cd "$(dirname "$0")/.."
Q=${Q:-target/release/quadwheel}
pkill -f "train (recovery|locomotion)" && sleep 3  # also binaries copied elsewhere (/tmp/qw-train)
mkdir -p out/final policies
# TASKS="recovery" exports only that one (a policy shipped by hand stays as it is).
for task in ${TASKS:-recovery locomotion}; do
  ck=$(ls runs/$task/model_*.safetensors 2>/dev/null | sort -V | tail -1)
  [ -n "$ck" ] || continue
  it=$(basename "$ck" .safetensors | cut -d_ -f2)
  $Q export-policy --checkpoint "$ck" --out policies/$task.safetensors >/dev/null 2>&1 || exit 1
  cp "$ck" policies/$task-checkpoint.safetensors
  cp runs/$task/learning_curve.png policies/$task-learning_curve.png 2>/dev/null
  cp runs/$task/train_log.csv policies/$task-train_log.csv 2>/dev/null
  echo "$task: iteration $it from $ck"
done
export RUST_LOG=warn
# The 100-trial navigation eval is sequential (one core): it runs beside the rest.
( /usr/bin/time -f "%e s wall" -o out/final/eval_nav_100_time.txt \
    $Q eval nav --trials 100 --json > out/final/eval_nav_100.json 2>/dev/null ) &
nav_pid=$!
/usr/bin/time -f "%e s wall" -o out/final/eval_recovery_time.txt $Q eval recovery --terrain all --trials 200 --json > out/final/eval_recovery.json 2>/dev/null
$Q eval tracking --episodes 100 --out out/final/tracking --json > out/final/eval_tracking.json 2>/dev/null
$Q eval terrain --trials-per-level 10 --plot out/final/terrain.png --json > out/final/eval_terrain.json 2>/dev/null
$Q eval nav --trials 20 --push --json > out/final/eval_nav_push.json 2>/dev/null
$Q eval localization --trials 10 --json > out/final/eval_localization.json 2>/dev/null
$Q eval nav --trials 20 --tracker wheels --json > out/final/eval_nav_wheels.json 2>/dev/null
wait $nav_pid
for b in sim ppo mapping mppi; do $Q bench $b --json > out/final/bench_$b.json 2>/dev/null; done
rm -f /tmp/rate.qwposes
/usr/bin/time -f "%e s wall for 2000 poses" $Q collect-poses --count 2000 --out /tmp/rate.qwposes > out/final/collect_rate.txt 2>&1
$Q demo --tracker policy --out out/final/demo-policy > out/final/demo_policy.txt 2>&1
ls -la out/final
