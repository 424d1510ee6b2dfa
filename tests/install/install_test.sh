#!/usr/bin/env bash
# Installs armcal into a temporary prefix, builds examples/consumer against it
# with find_package(armcal) and again with pkg-config, runs both and checks the
# probe position of the seed arm's zero pose (124, 15, 223 mm).
set -euo pipefail
build="$1"; source="$2"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
cmake --install "$build" --prefix "$work/prefix" > "$work/install.log"
for f in include/armcal/armcal.h include/armcal/version.h lib/cmake/armcal/armcalConfig.cmake \
         lib/cmake/armcal/armcalConfigVersion.cmake lib/pkgconfig/armcal.pc bin/armcal_calibrate; do
  [ -e "$work/prefix/$f" ] || { echo "missing $f"; exit 1; }
done
ls "$work/prefix/lib/" | grep -q 'libarmcal.so.0.1.0' || { echo "no versioned library"; exit 1; }
cmake -S "$source/examples/consumer" -B "$work/consumer" -DCMAKE_PREFIX_PATH="$work/prefix" \
  -DCMAKE_BUILD_TYPE=Release > "$work/configure.log"
cmake --build "$work/consumer" -j2 > "$work/build.log"
out="$(echo "0 0 0 0 0 0" | "$work/consumer/armcal_consumer" "$source/config/gao2016_nominal.yaml")"
echo "cmake consumer: $out"
[ "$out" = "124 15 223" ] || { echo "unexpected output"; exit 1; }
if command -v pkg-config > /dev/null; then
  export PKG_CONFIG_PATH="$work/prefix/lib/pkgconfig"
  g++ -std=c++17 -O1 "$source/examples/consumer/main.cc" -o "$work/pc_consumer" \
    $(pkg-config --cflags --libs armcal)
  out="$(echo "0 90 0 0 0 0" | "$work/pc_consumer" "$source/config/gao2016_nominal.yaml")"
  echo "pkg-config consumer: $out"
  [ "$out" = "-153 15 252" ] || { echo "unexpected output"; exit 1; }
fi
# The installed program runs from the prefix (RPATH).
"$work/prefix/bin/armcal_calibrate" --version
