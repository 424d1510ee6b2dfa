#!/usr/bin/env bash
# Performance table (docs/PERFORMANCE.md), all ratios taken in one run: the
# whole armcal_calibrate process on simulated reference points of the seed
# arm (50 to 100,000 poses) and 60,000 seat poses, with peak resident memory
# (GNU time); ceres::Solve alone on the same problems (bench/ceres_floor: the
# engine's floor); the 50-pose calibration by scipy's least_squares
# (bench/peer_scipy.py, interpreter start included); the stages of the
# 100,000-pose run; then the library benchmarks and the pose planner. Wall
# times are medians of ARMCAL_BENCH_RUNS runs (default 5) after one uncounted
# run.
#
#   bash scripts/bench.sh                        # everything (a few minutes)
#   ARMCAL_BENCH_QUICK=1 bash scripts/bench.sh   # the table only
set -euo pipefail
ARMCAL_EXTRA_PACKAGES="time python3-scipy python3-yaml"
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
armcal_install_packages
armcal_build armcal_calibrate armcal_simulate ceres_floor calibration_bench plan_bench > /dev/null
bin="$ARMCAL_BUILD"
data="$ARMCAL_BUILD/bench_data"
runs="${ARMCAL_BENCH_RUNS:-5}"
threads="${ARMCAL_BENCH_THREADS:-2}"
mkdir -p "$data"
cd "$ARMCAL_ROOT"

# Simulated once and kept: Table 3 is the truth, σ = 0.05 mm; the seat data
# are three seats with 20,000 touches each (0.01 mm, 1″) and two lengths.
for n in 50 1000 10000 100000; do
  [ -s "$data/points_$n.csv" ] ||
    "$bin/armcal_simulate" --model=config/gao2016_table3.yaml --num_poses="$n" \
      --noise_mm=0.05 --seed=$((100 + n)) --out="$data/points_$n.csv" > /dev/null
done
[ -s "$data/seats_60000.csv" ] ||
  "$bin/armcal_simulate" --model=config/gao2016_table3.yaml --num_poses=0 \
    --seats=datasets/gao2016_seats/seats.yaml --touches_per_seat=20000 --touch_noise_mm=0.01 \
    --joint_noise_deg=0.000277778 --seed=21 --out="$data/seats_60000.csv" \
    --artifacts_out="$data/lengths_60000.yaml" --lengths=A-B,B-C --length_sigma_mm=0.001 > /dev/null

out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
# process command...: "<median wall ms> <peak RSS KiB>" of the whole process.
# The wall time is bash's own clock around the bare command (no `date` or
# GNU time processes, which added about 9 ms to a 22 ms run); the peak RSS
# comes from one more run under GNU time.
process() {
  "$@" > /dev/null 2>&1 || { echo "bench: $* failed" >&2; exit 1; }
  local walls=()
  for ((i = 0; i < runs; i++)); do
    local start=${EPOCHREALTIME/[.,]/}
    "$@" > /dev/null 2>&1
    walls+=("$((${EPOCHREALTIME/[.,]/} - start))")  # µs
  done
  /usr/bin/time -f %M -o "$out/rss" "$@" > /dev/null 2>&1
  echo "$(printf '%s\n' "${walls[@]}" | sort -n | awk '{a[NR]=$1} END {printf "%.1f", a[int((NR+1)/2)]/1000}') $(tail -1 "$out/rss")"
}
# floor args...: ceres::Solve's median wall time (ms) on the same problem.
floor() {
  "$bin/bench/ceres_floor" --num_threads="$threads" "$@" --benchmark_repetitions="$runs" \
    --benchmark_report_aggregates_only=true --benchmark_format=csv 2> /dev/null |
    awk -F, '$1 ~ /_median"?$/ {printf "%.1f", $3}'
}
calibrate=("$bin/armcal_calibrate" --model=config/gao2016_nominal.yaml --out_dir="$out/run"
           --quiet --num_threads="$threads")

echo "armcal_calibrate, whole process, --num_threads=$threads, median of $runs runs ($(nproc) cores)"
echo
echo "| data | poses | process | peak RSS | per pose | ceres::Solve alone | process / Solve |"
echo "|---|---|---|---|---|---|---|"
declare -A wall
row() {  # label poses inputs...
  local label="$1" poses="$2"
  shift 2
  local median rss solve
  read -r median rss < <(process "${calibrate[@]}" "$@")
  solve=$(floor --model=config/gao2016_nominal.yaml "$@")
  wall[$poses]=$median
  awk -v l="$label" -v n="$poses" -v w="$median" -v r="$rss" -v s="$solve" 'BEGIN {
    per_pose = n >= 10000 ? sprintf("%.2f KB", r / n) : "–"  # below, the program itself dominates
    printf "| %s | %d | %.1f ms | %.1f MB | %s | %.1f ms | %.2f× |\n",
           l, n, w, r / 1024, per_pose, s, w / s }'
}
for n in 50 1000 10000 100000; do
  row "reference points" "$n" --poses="$data/points_$n.csv"
done
row "seats + 2 lengths" 60000 --poses="$data/seats_60000.csv" \
  --artifacts="$data/lengths_60000.yaml"
echo
awk -v a="${wall[10000]}" -v b="${wall[100000]}" \
  'BEGIN { printf "10,000 → 100,000 poses: the process time grows %.1f×\n", b / a }'
if /usr/bin/python3 -c "import numpy, scipy, yaml" 2> /dev/null; then
  read -r peer peer_rss < <(process /usr/bin/python3 bench/peer_scipy.py \
    --model=config/gao2016_nominal.yaml --poses="$data/points_50.csv")
  awk -v p="$peer" -v a="${wall[50]}" -v r="$peer_rss" 'BEGIN {
    printf "50 poses: scipy least_squares (bench/peer_scipy.py) %.1f ms, %.1f MB: armcal %.1f× faster\n",
           p, r / 1024, p / a }'
else
  echo "50 poses: no python3 with numpy, scipy and yaml: the scipy peer was not run"
fi
echo
echo "Stages of the 100,000-pose run (--timings):"
"${calibrate[@]}" --poses="$data/points_100000.csv" --timings 2>&1 |
  sed -n 's/^armcal_calibrate: timing: /  /p'

if [ -z "${ARMCAL_BENCH_QUICK:-}" ]; then
  echo
  echo "Library benchmarks (bench/calibration_bench):"
  "$bin/bench/calibration_bench" --benchmark_min_time=0.5 2>&1 | grep -v '^\*\*\*'
  echo
  echo "Pose planning (bench/plan_bench: 30 poses of 5,000 and 50,000 candidates):"
  "$bin/bench/plan_bench" 2>&1 | grep -v '^\*\*\*'
fi
