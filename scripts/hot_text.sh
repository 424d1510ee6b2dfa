#!/usr/bin/env bash
# Regenerates cmake/hot_text.ld: the input sections of code that typical runs
# of the three programs execute, which the static programs' link places
# together ahead of the rest of their code
# (docs/PERFORMANCE.md, "Code layout"). Run it after changes that move much
# of the code a run executes; a stale list costs only speed (code missing
# from it is linked with the rest, names that no longer exist match nothing).
#
#   bash scripts/hot_text.sh        # a build with link maps (build-hot/),
#                                   # then the runs under valgrind (callgrind)
#
# The runs: armcal_calibrate on reference points with validation and on
# seat touches with lengths (datasets/), armcal_apply and armcal_simulate.
set -euo pipefail
ARMCAL_EXTRA_PACKAGES="valgrind binutils"
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
armcal_install_packages
build="${ARMCAL_HOT_BUILD:-$ARMCAL_ROOT/build-hot}"
cmake -S "$ARMCAL_ROOT" -B "$build" -DCMAKE_BUILD_TYPE=Release -DARMCAL_BUILD_TESTS=OFF \
  -DARMCAL_BUILD_BENCHMARKS=ON -DARMCAL_LINK_MAPS=ON > /dev/null
for t in armcal_calibrate armcal_apply armcal_simulate hot_text_layout; do
  cmake --build "$build" -j2 --target "$t" > /dev/null
done
[ -f "$build/armcal_calibrate.map" ] ||
  { echo "hot_text: no link map: the programs did not link statically" >&2; exit 1; }

work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
cd "$ARMCAL_ROOT"
# trace program args...: the input sections of the code the run executed
# (callgrind, every instruction), appended to $work/sections.
trace() {
  local program="$1"
  shift
  nm "$build/$program" > "$work/symbols"
  valgrind --tool=callgrind --dump-instr=yes --compress-pos=no --compress-strings=no \
    --demangle=no --callgrind-out-file="$work/callgrind.out" "$build/$program" "$@" \
    > /dev/null 2>&1
  "$build/bench/hot_text_layout" "$build/$program.map" "$work/symbols" "$work/callgrind.out" \
    >> "$work/sections"
}
model=config/gao2016_nominal.yaml
trace armcal_calibrate --model=$model --poses=datasets/gao2016_sim/ident_50.csv \
  --validation=datasets/gao2016_sim/valid_200.csv --out_dir="$work/points" --quiet
trace armcal_calibrate --model=$model --poses=datasets/gao2016_seats/seats_60.csv \
  --artifacts=datasets/gao2016_seats/lengths.yaml --out_dir="$work/seats" --quiet
trace armcal_apply --model="$work/points/calibrated_model.yaml" \
  --in=datasets/gao2016_sim/valid_200.csv --out="$work/applied.csv" --with_sigma
trace armcal_simulate --model=config/gao2016_table3.yaml --num_poses=50 --noise_mm=0.05 \
  --out="$work/simulated.csv"

# Code that runs on the machines but not under valgrind, which gives the
# program no vDSO: glibc's set-up of it (its object and symbol look-up).
printf '%s\n' '*libc.a:dl-object.o(.text)' '*libc.a:dl-lookup.o(.text)' >> "$work/sections"
{
  cat << EOF
/* The code typical runs of the programs execute, in the order first
   executed: linked ahead of the rest of .text by the static programs
   (cmake/StaticPrograms.cmake), so that a run touches fewer 64 KB windows
   of code (a page fault each). Made by scripts/hot_text.sh; names that do
   not exist match nothing, code missing here is linked with the rest. */
SECTIONS
{
  .text.armcal_hot :
  {
EOF
  awk '!seen[$0]++ { print "    " $0 }' "$work/sections"
  cat << EOF
  }
}
INSERT BEFORE .text;
EOF
} > "$work/hot_text.ld"
mv "$work/hot_text.ld" cmake/hot_text.ld
echo "hot_text: wrote cmake/hot_text.ld ($(grep -c '^    \*' cmake/hot_text.ld) input sections)"
