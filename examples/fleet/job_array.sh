#!/usr/bin/env bash
# A fleet of arms on a cluster: one arm per array task. The arms share
# nothing, so a scheduler's job array is all the parallelism a fleet needs;
# each task runs row $SLURM_ARRAY_TASK_ID of the same manifest that
# `armcal_calibrate --batch` reads on one machine, as a one-arm batch.
#
#   sbatch --array=1-250 examples/fleet/job_array.sh /data/fleet/arms.csv
#   # afterwards, one summary for the fleet:
#   awk 'FNR > 1 || NR == 1' /data/fleet/summary_*.csv > /data/fleet/summary.csv
#
# Runs without a scheduler too (task 1, or SLURM_ARRAY_TASK_ID=7 bash …); PBS
# (PBS_ARRAYID) and LSF (LSB_JOBINDEX) task numbers work the same way.
# Extra arguments are passed to armcal_calibrate (e.g. --loss=huber).
#
#SBATCH --job-name=armcal
#SBATCH --cpus-per-task=2
#SBATCH --mem=1G
#SBATCH --time=00:10:00
set -euo pipefail
manifest="${1:?usage: job_array.sh arms.csv [armcal_calibrate flags]}"
shift
task="${SLURM_ARRAY_TASK_ID:-${PBS_ARRAYID:-${LSB_JOBINDEX:-1}}}"
calibrate="${ARMCAL_CALIBRATE:-armcal_calibrate}"
dir="$(cd "$(dirname "$manifest")" && pwd)"
# The header and data row number $task (blank and # lines do not count),
# beside the manifest so that its relative paths still resolve.
one="$(mktemp "$dir/.armcal_task_${task}_XXXXXX.csv")"
trap 'rm -f "$one"' EXIT
awk -v n="$task" '/^[[:space:]]*(#|$)/ { next } !header { print; header = 1; next }
                  ++row == n { print; exit }' "$manifest" > "$one"
if [ "$(wc -l < "$one")" -ne 2 ]; then
  echo "job_array: $manifest has no data row $task" >&2
  exit 1
fi
status=0
"$calibrate" --batch="$one" --jobs=1 --num_threads="${SLURM_CPUS_PER_TASK:-1}" \
  --batch_summary="$dir/summary_${task}.csv" "$@" || status=$?
exit "$status"
