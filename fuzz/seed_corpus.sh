#!/bin/sh
# Seeds the fuzz corpora (corpus/<target>/, git-ignored) with small valid
# excerpts of the shared datasets and of the golden test files: the first few
# vertices of each file and the lines among them (files without vertex lines:
# the lines among the first few ids). Datasets are never copied whole, and
# nothing here is committed.
#
# usage: fuzz/seed_corpus.sh [vertices per excerpt, default 8]   (needs python3 for the archives)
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

# parse_timing: steps and trace lists, well formed and a little off.
mkdir -p "$here/corpus/parse_timing"
printf 'step,seconds\n0,0.01\n1,0.02\n2,0.5\n' > "$here/corpus/parse_timing/steps.csv"
printf 'step,seconds\r\n0,1e-3\r\n1,2.5e-3\r\n' > "$here/corpus/parse_timing/steps-crlf.csv"
printf 'seconds,file\n0.0,0000.g2o\n0.5,d.trace/0001.g2o\n' > "$here/corpus/parse_timing/trace.csv"
printf 'seconds,file\n0.5,a.g2o\n0.1,b.g2o\n' > "$here/corpus/parse_timing/trace-backwards.csv"

# unpack_archive: zip and tar.gz archives of the problem excerpts (as a
# submission's posteriors), a folder around them, and a bare file.
mkdir -p "$here/corpus/unpack_archive"
python3 - "$here/corpus/parse_estimate" "$here/corpus/unpack_archive" <<'PY'
import io, os, sys, tarfile, zipfile
src, out = sys.argv[1], sys.argv[2]
names = sorted(os.listdir(src))[:12]
for k in range(0, len(names), 3):
    group = names[k:k + 3]
    files = [(n, open(os.path.join(src, n), "rb").read()) for n in group]
    for folder in ("", "results/"):
        z = io.BytesIO()
        with zipfile.ZipFile(z, "w", zipfile.ZIP_DEFLATED) as w:
            for n, b in files:
                w.writestr(folder + n, b)
        open(os.path.join(out, f"{k}-{len(folder)}.zip"), "wb").write(z.getvalue())
        t = io.BytesIO()
        with tarfile.open(fileobj=t, mode="w:gz") as w:
            for n, b in files:
                info = tarfile.TarInfo(folder + n)
                info.size = len(b)
                w.addfile(info, io.BytesIO(b))
        open(os.path.join(out, f"{k}-{len(folder)}.tar.gz"), "wb").write(t.getvalue())
    open(os.path.join(out, f"{k}.g2o"), "wb").write(files[0][1])
print(f"seeded {len(os.listdir(out))} archives into {out}")
PY
