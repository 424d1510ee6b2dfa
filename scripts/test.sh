#!/usr/bin/env bash
# The test command: installs what is missing, builds Release in build/ with
# -j2, runs every test with ctest. Exits non-zero on any failure.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
armcal_install_packages
armcal_build
cd "$ARMCAL_BUILD"
# A test that takes 5 minutes has hung (the slowest take seconds).
ctest --output-on-failure -j2 --timeout 300 "$@"
