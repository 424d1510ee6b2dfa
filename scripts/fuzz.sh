#!/usr/bin/env bash
# Builds the libFuzzer harnesses of tests/fuzz with clang (ASan + UBSan) and
# runs each for $1 seconds (default 60) from the seed corpus in
# tests/fuzz/corpus/. Exits non-zero when a fuzzer finds a failure; the
# reproducer is left in build-fuzz/.
set -euo pipefail
seconds="${1:-60}"
ARMCAL_EXTRA_PACKAGES="clang libclang-rt-14-dev"
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
armcal_install_packages
fuzz_build="$ARMCAL_ROOT/build-fuzz"
CXX=clang++ cmake -S "$ARMCAL_ROOT/tests/fuzz" -B "$fuzz_build" > /dev/null
cmake --build "$fuzz_build" -j2
status=0
for name in csv model artifacts; do
  work="$(mktemp -d)"
  echo "fuzz: $name for ${seconds} s"
  if ! (cd "$fuzz_build" && "./${name}_fuzzer" -max_total_time="$seconds" -print_final_stats=1 \
          -max_len=4096 -timeout=10 "$work" "$ARMCAL_ROOT/tests/fuzz/corpus/$name" \
          2> "$fuzz_build/${name}.log"); then
    echo "fuzz: $name FAILED"; tail -40 "$fuzz_build/${name}.log"; status=1
  fi
  grep -E "stat::number_of_executed_units|Done [0-9]+ runs" "$fuzz_build/${name}.log" | tail -2
  rm -rf "$work"
done
exit $status
