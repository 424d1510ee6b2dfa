#!/usr/bin/env bash
# Builds the whole project with AddressSanitizer and UndefinedBehaviorSanitizer
# (gcc) in build-asan/ and runs every unit test there. The install test is
# left out: an instrumented libarmcal cannot be linked into the plain example.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
armcal_install_packages
asan="$ARMCAL_ROOT/build-asan"
# Debian's Ceres is a prebuilt static library, linked into libarmcal and
# sharing Eigen's inline templates with our objects. Under ASan, Eigen stops
# assuming that malloc is 16-byte aligned and switches to its own aligned
# allocator, so an Eigen buffer allocated by Ceres's code and freed by an
# instrumented copy of the same template (or the reverse) would be a false
# "free of a pointer not from malloc". ASan's malloc is 16-byte aligned on
# x86-64, so our objects keep Ceres's setting.
flags="-fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer"
flags="$flags -DEIGEN_MALLOC_ALREADY_ALIGNED=1"
# -O1 without debug information keeps the build and the tests fast.
cmake -S "$ARMCAL_ROOT" -B "$asan" -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_FLAGS_RELEASE="-O1" \
  -DARMCAL_BUILD_TESTS=ON -DARMCAL_BUILD_BENCHMARKS=OFF \
  -DCMAKE_CXX_FLAGS="$flags" -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=address,undefined" \
  -DCMAKE_SHARED_LINKER_FLAGS="-fsanitize=address,undefined"
cmake --build "$asan" -j2
cd "$asan"
ASAN_OPTIONS="detect_leaks=1:abort_on_error=1" UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1" \
  ctest --output-on-failure -j2 -E '^install\.' "$@"
