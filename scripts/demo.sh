#!/usr/bin/env bash
# The demo: installs and builds like test.sh, then calibrates the shipped
# simulated dataset of the seed's arm from its nominal model and prints the
# before/after tables. Output goes to demo_out/ (or $1).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
armcal_install_packages
armcal_build armcal_calibrate > /dev/null
out="${1:-$ARMCAL_ROOT/demo_out}"
cd "$ARMCAL_ROOT"
"$ARMCAL_BUILD/armcal_calibrate" \
  --model=config/gao2016_nominal.yaml \
  --poses=datasets/gao2016_sim/ident_50.csv \
  --validation=datasets/gao2016_sim/valid_200.csv \
  --out_dir="$out"
echo
echo "demo: the calibrated model, report.json and report.html are in $out"
