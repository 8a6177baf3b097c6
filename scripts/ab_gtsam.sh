#!/bin/bash
# Ours (one or more builds) and a peer on one file, interleaved tightly: each
# round runs every build, then the peer, each a median of 5 solves in one
# process, and prints each build's time over the peer's for the round, then
# the medians. The compare script times a file's tools a minute apart, and
# this machine's speed moves within a minute.
#
#   scripts/ab_gtsam.sh DATASET ROUNDS BINARY [BINARY ...]
#   scripts/ab_gtsam.sh 3d/sphere2500 8 target/mapbench-pre target/mapbench-new
#   PEER=g2o scripts/ab_gtsam.sh 2d/m3500_carlone 8 target/release/mapbench
#
# PEER: gtsam (default; the whole solve is compared) or g2o (the time per
# iteration, g2o running as many iterations as the first build took, on a
# copy with normalised quaternions for a 3D file, as scripts/compare_gtsam.py
# runs it). PEERS_PYTHON: the peers' virtualenv's python (see
# ../shared/peers/setup.sh; required). DATASETS: default ../shared/datasets.
set -euo pipefail
dataset=$1 rounds=$2
shift 2
python=${PEERS_PYTHON:?set PEERS_PYTHON to the python of the peers virtualenv (../shared/peers/setup.sh)}
peer=${PEER:-gtsam}
datasets=${DATASETS:-../shared/datasets}
file="$datasets/$dataset.g2o"
field() { python3 -c "import json,sys; d=json.load(sys.stdin); print(' '.join(str(d[k]) for k in sys.argv[1:]))" "$@"; }
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
results="$scratch/results"
peer_file=$file
if [ "$peer" = g2o ] && [[ $dataset == 3d/* ]]; then
  peer_file=$(python3 -c "import sys; sys.path.insert(0, 'scripts'); from pathlib import Path; from compare_gtsam import normalised_copy; print(normalised_copy(Path(sys.argv[1]), sys.argv[2]))" "$file" "$scratch")
fi
iterations=$("$1" solve "$file" --json | field iterations)
for _ in $(seq "$rounds"); do
  line=""
  for binary in "$@"; do
    read -r s i < <("$binary" solve "$file" --repeat 5 --json | field seconds iterations)
    line="$line $(python3 -c "print($s / $i if '$peer' == 'g2o' else $s)")"
  done
  case $peer in
    gtsam) other=$("$python" ../shared/peers/gtsam_solve.py "$file" --method gn --repeat 5 | field optimize_s) ;;
    g2o) other=$("$python" ../shared/peers/g2o_solve.py "$peer_file" --method gn --iters "$iterations" --repeat 5 \
                 | python3 -c "import json,sys; d=json.load(sys.stdin); print(d['optimize_s'] / d['iterations'])") ;;
    *) echo "PEER: gtsam or g2o, not $peer" >&2; exit 2 ;;
  esac
  echo "$line $other" >> "$results"
  echo "round:$line ($peer $other)"
done
python3 - "$results" "$peer" "$@" <<'PY'
import statistics, sys
rows = [[float(x) for x in line.split()] for line in open(sys.argv[1])]
what = "per iteration" if sys.argv[2] == "g2o" else "whole solve"
for i, binary in enumerate(sys.argv[3:]):
    ratios = [r[i] / r[-1] for r in rows]
    print(f"{binary} / {sys.argv[2]} ({what}): median {statistics.median(ratios):.3f} over {len(rows)} rounds ({min(ratios):.2f}-{max(ratios):.2f})")
PY
