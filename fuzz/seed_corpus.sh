#!/bin/sh
# Seeds the fuzz corpora (corpus/<target>/, git-ignored) with small valid
# excerpts of the shared datasets and of the golden test files: the first few
# vertices of each file and the lines among them (files without vertex lines:
# the lines among the first few ids). Datasets are never copied whole, and
# nothing here is committed.
#
# usage: fuzz/seed_corpus.sh [vertices per excerpt, default 8]
# datasets: $MAPBENCH_DATASETS, else ../shared/datasets beside the checkout.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
root=$(dirname "$here")
datasets=${MAPBENCH_DATASETS:-$(dirname "$root")/shared/datasets}
n=${1:-8}

excerpt() { # file n: a small valid piece of a pose-graph file
    awk -v n="$2" '
        NR == FNR {
            if ($1 ~ /^VERTEX/ && nv < n) { keep[$2] = 1; nv++ }
            next
        }
        FNR == 1 && nv == 0 { for (i = 0; i < n; i++) keep[i] = 1 }
        $1 ~ /^#/ || $1 == "PARAMS_SE3OFFSET" { print; next }
        $1 ~ /^VERTEX/ { if ($2 in keep) print; next }
        $1 == "FIX" { ok = 1; for (i = 2; i <= NF; i++) if (!($i in keep)) ok = 0; if (ok) print; next }
        $1 == "LANDMARK" || $1 == "POINT3" { if ($2 in keep) print; next }
        NF >= 3 { if (($2 in keep) && ($3 in keep)) print }
    ' "$1" "$1"
}

for target in parse_problem parse_estimate; do
    mkdir -p "$here/corpus/$target"
done
count=0
for f in "$datasets"/2d/* "$datasets"/3d/* "$root"/evaluator/tests/golden/*.g2o; do
    [ -f "$f" ] || continue
    case "$f" in *.md | *.dat) continue ;; esac
    name=$(basename "$f")
    for target in parse_problem parse_estimate; do
        excerpt "$f" "$n" > "$here/corpus/$target/$name"
    done
    count=$((count + 1))
done
if [ ! -d "$datasets" ]; then
    echo "no datasets at $datasets (set MAPBENCH_DATASETS): seeded from the golden files only" >&2
fi
echo "seeded $count files into $here/corpus/{parse_problem,parse_estimate}"
