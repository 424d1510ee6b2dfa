#!/usr/bin/env bash
# Fails when a C++ file of the project differs from what clang-format makes of
# it with the repository's .clang-format (Google style, 100 columns). Skips
# (exit 77) where clang-format is not installed; scripts/test.sh installs it.
#   bash tests/style/clang_format_test.sh <source dir>
set -euo pipefail
root="$1"
command -v clang-format > /dev/null || { echo "clang-format not installed: skipped"; exit 77; }
cd "$root"
mapfile -t files < <(find apps bench examples include src tests -name '*.cc' -o -name '*.h' | sort)
[ ${#files[@]} -gt 50 ] || { echo "only ${#files[@]} C++ files found under $root"; exit 1; }
bad=()
for f in "${files[@]}"; do
  clang-format --dry-run --Werror "$f" > /dev/null 2>&1 || bad+=("$f")
done
if [ ${#bad[@]} -gt 0 ]; then
  echo "not formatted (run: clang-format -i <file>):"
  printf '  %s\n' "${bad[@]}"
  exit 1
fi
echo "${#files[@]} files formatted"
