#!/bin/bash
# Ours (one or more builds) and GTSAM on one file, interleaved tightly: each
# round runs every build, then GTSAM, each a median of 5 solves in one
# process, and prints each build's seconds over GTSAM's for the round, then
# the medians. The compare script times a file's tools a minute apart, and
# this machine's speed moves within a minute.
#
#   scripts/ab_gtsam.sh DATASET ROUNDS BINARY [BINARY ...]
#   scripts/ab_gtsam.sh 3d/sphere2500 8 target/mapbench-pre target/mapbench-new
#
# PEERS_PYTHON: the peers' virtualenv's python (see ../shared/peers/setup.sh;
# required). DATASETS: default ../shared/datasets.
set -euo pipefail
dataset=$1 rounds=$2
shift 2
python=${PEERS_PYTHON:?set PEERS_PYTHON to the python of the peers virtualenv (../shared/peers/setup.sh)}
datasets=${DATASETS:-../shared/datasets}
file="$datasets/$dataset.g2o"
seconds() { python3 -c "import json,sys; print(json.load(sys.stdin)['$1'])"; }
results=$(mktemp)
trap 'rm -f "$results"' EXIT
for _ in $(seq "$rounds"); do
  line=""
  for binary in "$@"; do
    line="$line $("$binary" solve "$file" --repeat 5 --json | seconds seconds)"
  done
  gtsam=$("$python" ../shared/peers/gtsam_solve.py "$file" --method gn --repeat 5 | seconds optimize_s)
  echo "$line $gtsam" >> "$results"
  echo "round:$line (GTSAM $gtsam)"
done
python3 - "$results" "$@" <<'PY'
import statistics, sys
rows = [[float(x) for x in line.split()] for line in open(sys.argv[1])]
for i, binary in enumerate(sys.argv[2:]):
    ratios = [r[i] / r[-1] for r in rows]
    print(f"{binary} / GTSAM: median {statistics.median(ratios):.3f} over {len(rows)} rounds ({min(ratios):.2f}-{max(ratios):.2f})")
PY
