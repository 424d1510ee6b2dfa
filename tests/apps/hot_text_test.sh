#!/usr/bin/env bash
# With cmake/hot_text.ld the static programs link the code a typical run
# executes ahead of the rest of .text (docs/PERFORMANCE.md#code-layout): the
# section must be there, of a size that holds a run's code, and must hold the
# functions every run of the program executes. A stale or broken script (no
# pattern matching any input file) fails here.
#
#   hot_text_test.sh <program> <mangled function prefix>...
set -euo pipefail
program="$1"
shift
name="$(basename "$program")"
read -r start_hex size_hex < <(readelf -SW "$program" |
  awk '$2 == ".text.armcal_hot" { print $4, $6 }')
[ -n "${start_hex:-}" ] || { echo "$name has no .text.armcal_hot section" >&2; exit 1; }
start=$((16#$start_hex))
size=$((16#$size_hex))
if ((size < 256 * 1024)); then
  echo "$name: .text.armcal_hot holds only $size bytes (the script matched little)" >&2
  exit 1
fi
symbols="$(nm "$program")"
status=0
for prefix in main "$@"; do
  found=0
  while read -r address type symbol; do
    [[ "$symbol" == "$prefix" || ("$prefix" != main && "$symbol" == "$prefix"*) ]] || continue
    [[ "$type" == [tTwW] && "$symbol" != *.cold ]] || continue  # .cold: never run
    found=1
    offset=$((16#$address))
    if ((offset < start || offset >= start + size)); then
      echo "$name: $symbol is not in .text.armcal_hot" >&2
      status=1
    fi
  done < <(grep -E " ${prefix}" <<< "$symbols")
  ((found)) || { echo "$name: no symbol $prefix" >&2; status=1; }
done
exit $status
