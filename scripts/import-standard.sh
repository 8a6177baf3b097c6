#!/usr/bin/env bash
# Imports the public datasets that have a ground truth into three suites:
#   classic-2d: Manhattan M3500 (Olson), M3500b (extra rotation noise), City10000, Ring, RingCity
#   landmarks-classic: CityTrees10000 (iSAM, poses + point landmarks)
#   classic-3d: Sphere2500
#   outliers-classic: M3500 (with its truth), Intel, CSAIL, KITTI 00 and 05 (scored
#     against their clean optima) with false loop closures: 10% and 50%, random and
#     in groups of 10, each drawn from a seed of its own that this host draws from
#     /dev/urandom and keeps nowhere (the host's secret: the inlier sets stay
#     hidden); MAPBENCH_SKIP_OUTLIERS=1 leaves this suite out (it takes minutes:
#     every dataset is prepared with four robust baselines)
# Each import computes the dataset's optimum and scores the baselines; it works
# while a server runs on the same data dir. Extra arguments (--data-dir,
# --truth-dir) go to every import.
#
#   scripts/import-standard.sh [--data-dir data] [--truth-dir hidden_truth]
set -euo pipefail
cd "$(dirname "$0")/.."
DATASETS="${MAPBENCH_DATASETS:-../shared/datasets}"
if [[ ! -d "$DATASETS" ]]; then
    echo "no datasets at $DATASETS (set MAPBENCH_DATASETS)" >&2
    exit 2
fi
cargo build --release --quiet
MB=target/release/mapbench

import() { # suite suite-name slug problem truth [flags...]
    local suite=$1 name=$2 slug=$3 problem=$4 truth=$5
    shift 5
    "$MB" dataset import --suite "$suite" --suite-name "$name" --slug "$slug" \
        --problem "$DATASETS/$problem" --truth "$DATASETS/$truth" "$@"
}

import classic-2d "2D classics" m3500 2d/m3500_olson.g2o 2d/m3500_groundtruth.g2o --description "Manhattan M3500 (Olson 2006), 5598 edges" "$@"
import classic-2d "2D classics" m3500b 2d/m3500b_carlone.g2o 2d/m3500_groundtruth.g2o --description "M3500b (Carlone): M3500 with 0.2 rad extra rotation noise" "$@"
import classic-2d "2D classics" city10000 2d/city10000.g2o 2d/city10000_groundtruth.g2o --description "City10000 (Johannsson and Kaess)" "$@"
import classic-2d "2D classics" ring 2d/ring.g2o 2d/ring_groundtruth.g2o --description "Ring (Suenderhauf)" "$@"
import classic-2d "2D classics" ringcity 2d/ringcity.g2o 2d/ringcity_groundtruth.g2o --description "RingCity (Suenderhauf)" "$@"
import landmarks-classic "2D landmark classics" citytrees10000 2d/citytrees10000_isam.txt 2d/citytrees10000_groundtruth.g2o --format isam --description "CityTrees10000: 10000 poses, 100 point landmarks" "$@"
import classic-3d "3D classics" sphere2500 3d/sphere2500.g2o 3d/sphere2500_groundtruth.g2o --description "Sphere2500 (Kaess)" "$@"

# The corrupted classics (issue 20).
if [[ "${MAPBENCH_SKIP_OUTLIERS:-}" == 1 ]]; then
    exit 0
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
corrupt() { # slug name problem truth-or-"" ratio kind [flags...]
    local slug=$1 name=$2 problem=$3 truth=$4 ratio=$5 kind=$6
    shift 6
    local seed
    seed=$(od -An -N8 -tu8 /dev/urandom | tr -d ' ')
    local with_truth=()
    [[ -n "$truth" ]] && with_truth=(--truth "$DATASETS/$truth")
    "$MB" generate outliers "$DATASETS/$problem" "${with_truth[@]}" --ratio "$ratio" --kind "$kind" \
        --group-size 10 --seed "$seed" --out "$work/$slug" --quiet > /dev/null
    local truth_out=()
    [[ -n "$truth" ]] && truth_out=(--truth "$work/$slug/truth.g2o")
    local what="random false loop closures"
    [[ "$kind" == group ]] && what="false loop closures in groups of 10"
    "$MB" dataset import --suite outliers-classic --suite-name "False loop closures: the classics" --slug "$slug" \
        --problem "$work/$slug/problem.g2o" "${truth_out[@]}" --inliers "$work/$slug/inliers.txt" \
        --outlier-ratio "$ratio" --outlier-kind "$kind" --description "$name with $what (ratio $ratio)" "$@"
    rm -rf "${work:?}/$slug"
}
for ratio in 0.1 0.5; do
    pct=$(awk "BEGIN { print $ratio * 100 }")
    for kind in random group; do
        corrupt "m3500-$kind-$pct" "Manhattan M3500 (Carlone)" 2d/m3500_carlone.g2o 2d/m3500_groundtruth.g2o "$ratio" "$kind" "$@"
        corrupt "intel-$kind-$pct" "Intel Research Lab" 2d/intel_sesync.g2o "" "$ratio" "$kind" "$@"
        corrupt "csail-$kind-$pct" "MIT CSAIL" 2d/csail.g2o "" "$ratio" "$kind" "$@"
        corrupt "kitti00-$kind-$pct" "KITTI 00" 2d/kitti_00.g2o "" "$ratio" "$kind" "$@"
        corrupt "kitti05-$kind-$pct" "KITTI 05" 2d/kitti_05.g2o "" "$ratio" "$kind" "$@"
    done
done
