#!/bin/sh
# Link launcher of the static programs (cmake/StaticPrograms.cmake): runs the
# link command and passes its messages on, except glibc's two-line notes that
# a function "in statically linked applications requires at runtime the
# shared libraries from the glibc version used for linking". They name
# dlopen (libgomp's offloading loader, never started: the programs use no
# OpenMP target) and getpwuid_r (glog's user name when USER is unset, read
# from /etc/passwd by glibc itself); the notes would otherwise be the build's
# only warnings, three times over.
output=$("$@" 2>&1)
status=$?
[ -n "$output" ] && printf '%s\n' "$output" | awk '
  /: in function `.*.:$/ { held = $0; next }
  /warning: Using .* in statically linked applications requires at runtime the shared libraries from the glibc version used for linking/ {
    held = ""; next
  }
  { if (held != "") print held; held = ""; print }
  END { if (held != "") print held }' >&2
exit $status
