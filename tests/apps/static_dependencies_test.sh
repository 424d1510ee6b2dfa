#!/usr/bin/env bash
# With ARMCAL_STATIC_PROGRAMS the programs are static position-independent
# executables: no program interpreter, no shared library, no run path (the
# loader was ~20% of a 50-pose run; docs/PERFORMANCE.md#start-up), and still
# position-independent (type DYN: address-space randomisation). Each must
# also still start.
set -euo pipefail
status=0
for program in "$@"; do
  name="$(basename "$program")"
  headers="$(readelf -lhd "$program")"
  if grep -q "INTERP" <<< "$headers"; then
    echo "$name has a program interpreter (it is linked dynamically)" >&2
    status=1
  fi
  if grep -qE "\((NEEDED|RPATH|RUNPATH)\)" <<< "$headers"; then
    echo "$name names shared libraries or a run path:" >&2
    grep -E "\((NEEDED|RPATH|RUNPATH)\)" <<< "$headers" >&2
    status=1
  fi
  if ! grep -qE "Type: +DYN" <<< "$headers"; then
    echo "$name is not position-independent:" >&2
    grep -E "Type:" <<< "$headers" >&2
    status=1
  fi
  "$program" --version > /dev/null || { echo "$name --version failed" >&2; status=1; }
done
exit $status
