#!/usr/bin/env bash
# Builds the whole project with AddressSanitizer and UndefinedBehaviorSanitizer
# (gcc) in build-asan/ and runs the unit tests there. The install test is
# left out: an instrumented libarmcal cannot be linked into the plain example;
# and so are two long Monte Carlo tests (below).
#
#   bash scripts/sanitize.sh                            # ASan + UBSan (CI)
#   ARMCAL_SANITIZER=thread bash scripts/sanitize.sh    # ThreadSanitizer, build-tsan/
#
# ThreadSanitizer covers the threads of Ceres's evaluations, the point
# uncertainty, armcal_apply's σ, the planner's inverse kinematics and
# --batch --jobs; a data race fails the test that shows it (exit code 66).
# It is not part of CI (10 minutes on 2 cores with its build, which would
# take CI near its limit): run it after changing threaded code.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
armcal_install_packages
# Debian's Ceres is a prebuilt static library, linked into libarmcal and
# sharing Eigen's inline templates with our objects. Under a sanitizer, Eigen
# stops assuming that malloc is 16-byte aligned and switches to its own
# aligned allocator, so an Eigen buffer allocated by Ceres's code and freed by
# an instrumented copy of the same template (or the reverse) would be a false
# "free of a pointer not from malloc". The sanitizers' malloc is 16-byte
# aligned on x86-64, so our objects keep Ceres's setting.
if [ "${ARMCAL_SANITIZER:-address}" = thread ]; then
  dir="$ARMCAL_ROOT/build-tsan"
  sanitizers="thread"
  flags="-fsanitize=thread"
  export TSAN_OPTIONS="exitcode=66"
else
  dir="$ARMCAL_ROOT/build-asan"
  sanitizers="address,undefined"
  flags="-fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer"
  export ASAN_OPTIONS="detect_leaks=1:abort_on_error=1"
  export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
fi
flags="$flags -DEIGEN_MALLOC_ALREADY_ALIGNED=1"
# -O1 without debug information keeps the build and the tests fast.
cmake -S "$ARMCAL_ROOT" -B "$dir" -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_FLAGS_RELEASE="-O1" \
  -DARMCAL_BUILD_TESTS=ON -DARMCAL_BUILD_BENCHMARKS=OFF \
  -DCMAKE_CXX_FLAGS="$flags" -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=$sanitizers" \
  -DCMAKE_SHARED_LINKER_FLAGS="-fsanitize=$sanitizers"
cmake --build "$dir" -j2
cd "$dir"
# A test that takes 10 minutes under a sanitizer has hung. Two Monte Carlo
# tests repeat hundreds of calibrations along paths that the rest of the
# suite runs under the sanitizer too; they took 173 s and 127 s of its 484 s
# (2026-12-25) and run in scripts/test.sh.
ctest --output-on-failure -j2 --timeout 600 \
  -E '^install\.|^CovarianceMonteCarlo\.RobustLossesStateTheScatterOfTheirEstimates$|^Beta\.WithoutATiltTheTrialOfBetaFindsNoneBeyondChance$' \
  "$@"
