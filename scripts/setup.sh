#!/usr/bin/env bash
# Installs the Debian packages armcal needs (only those missing; apt-get update
# only when something is missing), then configures and builds a Release build
# in build/ with -j2. Sourced by test.sh and demo.sh.
set -euo pipefail
ARMCAL_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
ARMCAL_BUILD="${ARMCAL_BUILD:-$ARMCAL_ROOT/build}"
ARMCAL_PACKAGES=(cmake g++ make libceres-dev libeigen3-dev libgoogle-glog-dev libgflags-dev
                 libgtest-dev libbenchmark-dev libyaml-cpp-dev nlohmann-json3-dev
                 zlib1g-dev chromium pkg-config clang-format
                 ${ARMCAL_EXTRA_PACKAGES:-})

armcal_install_packages() {
  local missing=()
  for p in "${ARMCAL_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" ||
      missing+=("$p")
  done
  if [ ${#missing[@]} -gt 0 ]; then
    echo "setup: installing ${missing[*]}"
    local sudo=""
    [ "$(id -u)" -ne 0 ] && sudo="sudo"
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${missing[@]}"
  fi
}

# armcal_build [target...]: configure (tests and benchmarks on) and build the
# given targets, or everything.
armcal_build() {
  cmake -S "$ARMCAL_ROOT" -B "$ARMCAL_BUILD" -DCMAKE_BUILD_TYPE=Release \
    -DARMCAL_BUILD_TESTS=ON -DARMCAL_BUILD_BENCHMARKS=ON
  if [ $# -gt 0 ]; then
    for t in "$@"; do cmake --build "$ARMCAL_BUILD" -j2 --target "$t"; done
  else
    cmake --build "$ARMCAL_BUILD" -j2
  fi
}
