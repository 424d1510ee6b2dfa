#!/usr/bin/env bash
# With ARMCAL_STATIC_PROGRAMS the programs load no shared library that has a
# static archive (Ceres's tree, glog, gflags, yaml-cpp, the C++ runtime):
# those cost ~10 ms of start-up (docs/PERFORMANCE.md#start-up). Each program
# must also still start.
set -euo pipefail
status=0
for program in "$@"; do
  loaded="$(ldd "$program")"
  for library in libstdc++ libceres libglog libgflags libyaml-cpp libcholmod libspqr \
                 libcxsparse liblapack libblas libatlas libgfortran libgomp; do
    if grep -q "$library\.so" <<< "$loaded"; then
      echo "$(basename "$program") loads $library at run time:" >&2
      grep "$library\.so" <<< "$loaded" >&2
      status=1
    fi
  done
  "$program" --version > /dev/null || { echo "$(basename "$program") --version failed" >&2; status=1; }
done
exit $status
