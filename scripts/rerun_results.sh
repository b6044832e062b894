#!/usr/bin/env bash
# Rerun the README's result tables (all but Speed and the soak; issue 11's first), then docs/controllers.md's
# planner table, docs/learning.md's ppo8-guided runs and guided policies on images, the law's exponent
# (docs/controllers.md), the lost scan and the planner without provisional estimates (docs/benchmark.md), on this
# checkout's code, into ROOT (default out/results).
#
# Usage: bash scripts/rerun_results.sh [ROOT] [STEP ...]   (STEP: names below; none: every step)
# Resumable: a step that finished leaves ROOT/STEP.done and is skipped; an interrupted `minik bench` resumes its
# episodes from its --out folder. Each step logs to ROOT/STEP.log. Runs with the python on PATH (activate the
# venv first) and imports this checkout's packages (the CLI through `python -c`, not an installed `minik`).
# Times: each step's is given where the docs cite its command; several hours in all on the 2-core AMD EPYC.
set -uo pipefail
cd "$(dirname "$0")/.."
ROOT=${1:-out/results}
shift || true
minik() { python -c 'import sys, minik_cli; sys.exit(minik_cli.main())' "$@"; }
PI3=1.0471975511965976
RANDOM_N="random-3 random-4 random-5 random-6 random-7 random-8 random-9 random-10 random-15 random-20"

step() {  # step NAME: run the function of that name unless it is done or not asked for
  local name=$1
  if [ ${#WANTED[@]} -gt 0 ] && [[ ! " ${WANTED[*]} " =~ " $name " ]]; then return; fi
  if [ -e "$ROOT/$name.done" ]; then echo "$name: done before"; return; fi
  echo "$name: running ($(date -u +%H:%M:%S), log $ROOT/$name.log)"
  if "run_$name" > "$ROOT/$name.log" 2>&1; then touch "$ROOT/$name.done"; echo "$name: done ($(date -u +%H:%M:%S))"
  else echo "$name: FAILED, see $ROOT/$name.log"; fi
}

run_hashes() { python scripts/episode_hashes.py --check docs/data/episode_hashes.json; }  # which cases changed
run_health() { python scripts/estimate_health.py --seed 0-24 --jobs 2 --out "$ROOT/estimate_health.md"; }
run_time_split() { python scripts/time_split.py --out "$ROOT/time_split.md" --episodes "$ROOT/time_split.jsonl"; }
run_reference() {
  python scripts/reference_table.py --jobs 2 --out "$ROOT/bench" &&
    python scripts/reference_table.py --jobs 2 --out "$ROOT/bench" --controller planner
}
run_random_n() {
  for s in $RANDOM_N; do
    minik bench --suite "$s" --controllers planner --sensor onboard --noise 0.05 --jobs 2 --out "$ROOT/random-n/$s" ||
      return 1
  done
}
run_discovery_pi6() { python scripts/discovery_table.py --out "$ROOT/discovery_pi6.md"; }
run_discovery_pi3() { python scripts/discovery_table.py --omega $PI3 --out "$ROOT/discovery_pi3.md"; }
discovery_both_turns() {  # discovery_both_turns NAME ARG...: the table at pi/6 and at pi/3, ROOT/NAME_pi6.md, _pi3.md
  local name=$1; shift
  python scripts/discovery_table.py "$@" --out "$ROOT/${name}_pi6.md" &&
    python scripts/discovery_table.py "$@" --omega $PI3 --out "$ROOT/${name}_pi3.md"
}
run_discovery_wide() {  # starts over a 17 m square and over the whole arena
  discovery_both_turns discovery_17m --sizes 3,5,8,12 --seeds 10 --start-extent 17 &&
    discovery_both_turns discovery_20m --sizes 3,5,8,12 --seeds 10 --start-extent 20
}
run_discovery_corners() {  # the anchor at the centre, the others in the corners, 3,000 s each
  discovery_both_turns discovery_corners --corners --sizes 2,3,5,8 --seeds 10 --limit-s 3000
}
run_travel_floor() { python scripts/travel_floor.py --out "$ROOT/travel_floor.md" --split "$ROOT/time_split.jsonl"; }
run_holdouts() {
  for s in holdout holdout2 holdout3 holdout4 holdout5 holdout6 anywhere; do
    minik bench --suite "$s" --controllers planner --sensor onboard --noise 0.05 --jobs 2 --out "$ROOT/holdouts/$s" ||
      return 1
  done
}
run_holdouts_law() {
  for s in holdout holdout2 holdout5 holdout6; do
    minik bench --suite "$s" --controllers law --sensor onboard --noise 0.05 --jobs 2 --out "$ROOT/holdouts-law/$s" ||
      return 1
  done
}
run_faults() { python scripts/faults_table.py --jobs 2 --out "$ROOT/faults"; }
run_comm() { python scripts/comm_table.py --jobs 2 --out "$ROOT/comm"; }
run_learned() { python scripts/learned_table.py --jobs 2 --out "$ROOT/learned"; }
run_sensing() { python scripts/sensor_match.py --jobs 2 --out "$ROOT/sensor_match"; }
run_noise_study() { python scripts/onboard_noise_study.py --out "$ROOT/figures"; }
run_ppo8() {  # docs/learning.md, "One policy for 3 to 8 robots": bare and behind the safety layer, the holdouts,
  # random-6 over noise, and the communication faults
  local spec=ppo:models/ppo8-guided s
  for s in reference random-3 random-4 random-5 random-6 random-7 random-8; do
    minik bench --suite "$s" --controllers "$spec,safe+$spec" --sensor onboard --noise 0.05 --jobs 2 \
      --out "$ROOT/ppo8/$s" || return 1
  done
  for s in holdout holdout2 holdout3 holdout4 holdout5 holdout6; do
    minik bench --suite "$s" --max-robots 8 --controllers "$spec,planner" --sensor onboard --noise 0.05 --jobs 2 \
      --out "$ROOT/ppo8/$s" || return 1
  done
  minik bench --suite holdout6 --max-robots 8 --controllers "safe+$spec" --sensor onboard --noise 0.05 --jobs 2 \
    --out "$ROOT/ppo8/holdout6-safe" || return 1
  minik bench --suite random-6 --controllers "$spec,planner" --sensor onboard --noise 0.02,0.05,0.1,0.15 --jobs 2 \
    --out "$ROOT/ppo8/random-6-noise" &&
    python scripts/comm_table.py --jobs 2 --controllers "discovery+$spec" --out "$ROOT/ppo8/comm"
}
run_learned_images() {  # docs/learning.md, "On rendered images"
  local guided=ppo:models/ppo5-guided
  minik bench --suite reference --controllers "$guided,safe+$guided,ppo:models/ppo8-guided" --sensor aruco_image \
    --jobs 2 --out "$ROOT/ppo-image/aruco_image" &&
    minik bench --suite reference --controllers "$guided,safe+$guided" --sensor matched --jobs 2 \
      --out "$ROOT/ppo-image/matched"
}
run_kauto() {  # docs/controllers.md, the law's exponent: its on-board columns
  local s
  for s in random-7 random-10; do
    minik bench --suite "$s" --controllers law,law:k=auto --sensor onboard --noise 0.05 --limit 2 --jobs 2 \
      --out "$ROOT/kauto/$s" || return 1
  done
}
run_lost() {  # docs/benchmark.md, the lost scan
  python scripts/lost_scan.py anywhere reference holdout holdout2 holdout3 holdout4 random-3 random-4 random-5 \
    random-6 random-7 random-8 random-9 random-10 --jobs 2 --out "$ROOT/lost_scan.jsonl"
}
run_without_provisional() {  # docs/benchmark.md, "Provisional estimates": the planner without them (minik_v6's env)
  local env="--env provisional_lever=null" s out="$ROOT/without_provisional"
  mkdir -p "$out"
  python scripts/time_split.py $env --controllers discovery+planner --out "$out/time_split.md" \
    --episodes "$out/time_split.jsonl" || return 1
  for s in reference $RANDOM_N holdout holdout2 holdout3 holdout4 holdout5 holdout6 anywhere; do
    minik bench --suite "$s" --controllers planner --sensor onboard --noise 0.05 --jobs 2 $env --out "$out/$s" ||
      return 1
  done
}
run_planner_table() {  # docs/controllers.md; its per-call times need a quiet machine
  python scripts/planner_table.py --jobs 2 --controllers planner,law --json "$ROOT/planner_table.json" \
    > "$ROOT/planner_table.md"
}

STEPS=(hashes health time_split reference random_n discovery_pi6 discovery_pi3 travel_floor holdouts faults
       discovery_wide discovery_corners holdouts_law comm learned sensing noise_study planner_table ppo8
       learned_images kauto lost without_provisional)
WANTED=("$@")
for name in "${WANTED[@]}"; do  # a step not in the list is refused before anything runs
  if [[ ! " ${STEPS[*]} " =~ " $name " ]]; then echo "rerun_results.sh: no step '$name'; steps: ${STEPS[*]}" >&2; exit 2; fi
done
mkdir -p "$ROOT"
for name in "${STEPS[@]}"; do
  step "$name"
done
