#!/usr/bin/env bash
# Builds the whole project with ThreadSanitizer (gcc) in build-tsan/ and runs
# every unit test there: the threads of Ceres's evaluations, the point
# uncertainty, the planner's inverse kinematics and --batch --jobs. Not part
# of CI (7 minutes on 2 cores, which would take CI near its limit): run
# it after changing threaded code. A data race fails the test that shows it
# (exit code 66 from the program or test binary).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
armcal_install_packages
tsan="$ARMCAL_ROOT/build-tsan"
# Eigen's allocator as in scripts/sanitize.sh: Ceres's prebuilt code and ours
# share Eigen's templates, so both must assume malloc is 16-byte aligned.
flags="-fsanitize=thread -DEIGEN_MALLOC_ALREADY_ALIGNED=1"
cmake -S "$ARMCAL_ROOT" -B "$tsan" -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_FLAGS_RELEASE="-O1" \
  -DARMCAL_BUILD_TESTS=ON -DARMCAL_BUILD_BENCHMARKS=OFF \
  -DCMAKE_CXX_FLAGS="$flags" -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=thread" \
  -DCMAKE_SHARED_LINKER_FLAGS="-fsanitize=thread"
cmake --build "$tsan" -j2
cd "$tsan"
# The install test links the plain example against an instrumented library.
TSAN_OPTIONS="exitcode=66" ctest --output-on-failure -j2 -E '^install\.' "$@"
