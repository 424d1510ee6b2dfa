#!/usr/bin/env bash
# bench/measure_process, the launcher behind scripts/bench.sh: it reports the
# command's exit status and peak memory in both start modes, fails clearly
# when the command cannot run, and its own memory does not raise the peak it
# reports for a small command (exec counts the replaced address space).
#
#   measure_process_test.sh <measure_process>
set -euo pipefail
launcher="$1"
fail() { echo "measure_process_test: $*" >&2; exit 1; }
field() { local line="$1" name="$2"; line="${line#*"$name"=}"; echo "${line%% *}"; }

for mode in "" --fork; do
  line="$("$launcher" $mode sh -c 'exit 3' | tail -n 1)"
  [ "$(field "$line" status)" = 3 ] || fail "exit status 3 reported as: $line ($mode)"
  wall="$(field "$line" wall_s)"
  awk -v w="$wall" 'BEGIN { exit !(w > 0 && w < 10) }' || fail "wall time $wall s ($mode)"
  # A 64 MiB string: the peak must show it.
  line="$("$launcher" $mode awk 'BEGIN { s = "x"; while (length(s) < 67108864) s = s s; exit 0 }' |
    tail -n 1)"
  [ "$(field "$line" status)" = 0 ] || fail "awk child failed: $line ($mode)"
  rss="$(field "$line" max_rss_kib)"
  ((rss >= 65536)) || fail "a 64 MiB child reported $rss KiB ($mode)"
done

line="$("$launcher" /bin/true | tail -n 1)"
rss="$(field "$line" max_rss_kib)"
((rss < 2048)) || fail "/bin/true reported $rss KiB: the launcher's own memory shows through"

if "$launcher" /nonexistent/command > /dev/null 2> err.txt; then
  fail "a missing command was not an error"
fi
grep -q "cannot run /nonexistent/command" err.txt || fail "no clear message: $(cat err.txt)"
rm -f err.txt
if "$launcher" > /dev/null 2>&1; then fail "no command was not an error"; fi
echo "measure_process: statuses, peaks and errors as expected"
