#!/usr/bin/env bash
# Performance table (docs/PERFORMANCE.md): the whole armcal_calibrate process
# (reading, calibration, evaluation, reports, writing) on simulated data of
# the seed arm at 50, 1,000, 10,000 and 100,000 reference poses and 60,000
# seat poses, with wall time (median of ARMCAL_BENCH_RUNS runs, default 5,
# after ARMCAL_BENCH_WARMUP uncounted runs, default 2) and peak resident
# memory, plus the 50-pose run writing to /dev/shm (what the disk adds) and
# the file system the outputs went to; what starting a process costs (an
# empty one and armcal_calibrate --version); the stages of the 100,000-pose
# run; then the library benchmarks (bench/calibration_bench: end-to-end
# Calibrate, Jacobian evaluations per second, streamed QR).
#
#   bash scripts/bench.sh               # everything (under a minute once data are cached)
#   ARMCAL_BENCH_QUICK=1 bash scripts/bench.sh   # process table only
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
armcal_install_packages
armcal_build armcal_calibrate armcal_simulate calibration_bench measure_process > /dev/null
bin="$ARMCAL_BUILD"
data="$ARMCAL_BUILD/bench_data"
runs="${ARMCAL_BENCH_RUNS:-5}"
warmup="${ARMCAL_BENCH_WARMUP:-2}"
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
# A folder in RAM for one extra 50-pose row: the same run without the disk's
# syncs, so that each table shows what the disk adds (docs/PERFORMANCE.md).
ram="$(mktemp -d -p /dev/shm 2> /dev/null || true)"
trap 'rm -rf "$out" ${ram:+"$ram"}' EXIT
# run_median command...: "<median wall s> <peak RSS KiB>" over $runs runs,
# after $warmup runs that are not counted, as benchmarks do (the first runs
# after other work — the build, the previous row — find caches and memory
# cold). measure_process writes to a file that the shell reads afterwards:
# piped into `tail`, tail would start on the other core while the run is
# measured (docs/PERFORMANCE.md#reproduce).
run_median() {
  local walls=() rss=0
  for ((i = 0; i < warmup; i++)); do "$@" > /dev/null 2>&1 || true; done
  for ((i = 0; i < runs; i++)); do
    local line="" last
    "$bin/bench/measure_process" "$@" > "$out/measure.txt" 2> /dev/null || true
    while IFS= read -r last; do line="$last"; done < "$out/measure.txt"
    [[ "$line" == *"status=0"* ]] || { echo "bench: $1 failed: $line" >&2; exit 1; }
    local w="${line#wall_s=}"; w="${w%% *}"
    local r="${line#*max_rss_kib=}"; r="${r%% *}"
    walls+=("$w")
    ((r > rss)) && rss=$r
  done
  echo "$(printf '%s\n' "${walls[@]}" | sort -g | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}') $rss"
}
measure() {  # label poses args...: one table row, writing into ${run_dir:-$out/run}
  local label="$1" poses="$2"
  shift 2
  local median rss
  read -r median rss < <(run_median "$bin/armcal_calibrate" --model=config/gao2016_nominal.yaml \
    --out_dir="${run_dir:-$out/run}" --quiet --num_threads="$threads" "$@")
  # Growth per pose: above the 50-pose run's peak (the program and its
  # libraries, about 7 MB).
  [ -z "${baseline_rss:-}" ] && { baseline_rss=$rss; baseline_poses=$poses; }
  awk -v l="$label" -v n="$poses" -v w="$median" -v r="$rss" -v b="$baseline_rss" \
      -v bn="$baseline_poses" 'BEGIN {
    growth = n > bn ? sprintf("%8.2f KB", (r - b) / (n - bn)) : "       -   "
    printf "| %-18s | %7d | %9.1f ms | %7.1f MB | %s |\n", l, n, w * 1000, r / 1024, growth }'
}
start_row() {  # label command...: what starting a process costs on this machine
  local label="$1" median rss
  shift
  read -r median rss < <(run_median "$@")
  awk -v l="$label" -v w="$median" -v r="$rss" \
    'BEGIN { printf "| %-30s | %9.1f ms | %7.1f MB |\n", l, w * 1000, r / 1024 }'
}

echo "armcal_calibrate, whole process, --num_threads=$threads, median of $runs runs after $warmup uncounted ($(nproc) cores)"
echo
echo "| data               |   poses |  wall time   |  peak RSS  | growth/pose |"
echo "|--------------------|---------|--------------|------------|-------------|"
for n in 50 1000 10000 100000; do
  measure "reference points" "$n" --poses="$data/points_$n.csv"
  if [ "$n" = 50 ] && [ -n "$ram" ]; then
    run_dir="$ram/run" measure "  outputs in RAM" 50 --poses="$data/points_50.csv"
  fi
done
measure "seats + 2 lengths" 60000 --poses="$data/seats_60000.csv" \
  --artifacts="$data/lengths_60000.yaml"
echo
echo "Outputs written to $(findmnt -no SOURCE,FSTYPE,OPTIONS -T "$out" 2> /dev/null | head -1 |
  tr -s ' ')${ram:+; those of the RAM row to tmpfs}"
echo
echo "Starting a process (the floor under the 50-pose row), median of $runs:"
echo
echo "| process                        |  wall time   |  peak RSS  |"
echo "|--------------------------------|--------------|------------|"
start_row "empty process (/bin/true)" /bin/true
start_row "armcal_calibrate --version" "$bin/armcal_calibrate" --version
echo
echo "Stages of the 100,000-pose run (--timings):"
"$bin/armcal_calibrate" --model=config/gao2016_nominal.yaml --poses="$data/points_100000.csv" \
  --out_dir="$out/run" --quiet --num_threads="$threads" --timings 2>&1 |
  sed -n 's/^armcal_calibrate: timing: /  /p'

if [ -z "${ARMCAL_BENCH_QUICK:-}" ]; then
  echo
  echo "Library benchmarks (bench/calibration_bench):"
  "$bin/bench/calibration_bench" --benchmark_min_time=0.5 2>&1 | grep -v '^\*\*\*'
fi
