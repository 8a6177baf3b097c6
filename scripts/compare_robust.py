#!/usr/bin/env python3
"""Robust back-ends against GTSAM's, side by side in one run (issue 20).

For each dataset and ratio of random false loop closures: `mapbench generate
outliers` corrupts the problem (fixed seeds: these are benchmark problems, not a
host's hidden ones), the clean optimum is solved once (`mapbench solve` on the
true edges), and each method runs twice, as `mapbench solve --method M --json
--weights W` (its `seconds`: solver time, no file I/O) and as
scripts/gtsam_robust.py in the peers' virtualenv (its `seconds`:
`optimize()` alone), with the same kernel width. Both posteriors and both
weight files are scored by `mapbench score --inliers --weights
--clean-optimum`, so the two tools are measured by one definition.

  python3 scripts/compare_robust.py --peers-python "$VENV/bin/python" \\
      --datasets ../shared/datasets [--markdown] [--repeat K] [--gtsam-tolerance mapbench]

Both tools run the same method (the same kernels on the same error, the
SE(2) logarithm, with the same update), so what stops them decides how far
each gets. mapbench's Huber, Cauchy and DCS take GTSAM's Levenberg-Marquardt
loop and its default stopping rule (1e-5), so they are compared at GTSAM's
defaults either way. Its GNC-TLS settles at 1e-6: `--gtsam-tolerance
mapbench` gives GTSAM's GNC that rule in place of its defaults (1e-5 each):
inner solves stopping at a relative decrease of 1e-6 and an absolute one of
1e-9 of the cost (5e-10 on GTSAM's error, which is half of it), and the outer
loop settling at a relative change of 1e-6.

($VENV: the peers' virtualenv, ../shared/peers/setup.sh; by default the one
that script makes in the temporary directory.)
"""

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

DATASETS = [("2d/m3500_carlone.g2o", "2d/m3500_groundtruth.g2o"), ("2d/intel_sesync.g2o", None)]
RATIOS = [0.1, 0.5]
METHODS = ["huber", "cauchy", "dcs", "gnc-tls"]
# Extra rows: (dataset, ratio, method, kernel width).
EXTRA = [("2d/m3500_carlone.g2o", 0.5, "gnc-tls", 0.5), ("2d/intel_sesync.g2o", 0.5, "gnc-tls", 0.5)]
SEED = 7


def run(cmd, timeout=None):
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=timeout).stdout
    return json.loads(out[out.index("{"):])


def clean_problem(problem, inliers, out):
    keep = [line.strip() == "1" for line in Path(inliers).read_text().splitlines()]
    k, lines = 0, []
    for line in Path(problem).read_text().splitlines():
        if line.startswith("EDGE"):
            if keep[k]:
                lines.append(line)
            k += 1
        else:
            lines.append(line)
    Path(out).write_text("\n".join(lines) + "\n")


def main():
    here = Path(__file__).resolve().parent.parent
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    peers_venv = Path(tempfile.gettempdir()) / "mapbench-peers"
    ap.add_argument("--peers-python", default=str(peers_venv / "bin" / "python"))
    ap.add_argument("--datasets", default=str(here.parent / "shared" / "datasets"))
    ap.add_argument("--binary", default=str(here / "target" / "release" / "mapbench"))
    ap.add_argument("--timeout", type=float, default=1800, help="seconds for one GTSAM run")
    ap.add_argument("--markdown", action="store_true")
    ap.add_argument("--methods", default=",".join(METHODS),
                    help="comma-separated methods to run (default: all; the GNC rows take most of the time)")
    ap.add_argument("--only", default=None, help="run only the dataset whose file name contains this")
    ap.add_argument("--ratios", default=",".join(str(r) for r in RATIOS),
                    help="comma-separated ratios of false closures to true ones (default: %(default)s)")
    ap.add_argument("--gtsam-tolerance", choices=["gtsam", "mapbench"], default="gtsam",
                    help="GTSAM GNC's stopping rule: its defaults, or mapbench's (see above)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="solves per run in one process, both tools (the median's run is reported): "
                         "with more than one, neither pays for a first solve's fresh memory")
    args = ap.parse_args()
    methods = [m for m in args.methods.split(",") if m]
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        ap.error(f"--methods: unknown {', '.join(unknown)} (known: {', '.join(METHODS)})")
    b, datasets = args.binary, Path(args.datasets)
    # mapbench's Huber, Cauchy and DCS stop by GTSAM's default rule; its
    # GNC-TLS (and every least-squares solver) at 1e-6.
    gnc_tolerance = ["--rel-tol", "1e-6", "--abs-tol", "5e-10", "--gnc-cost-tol", "1e-6"] \
        if args.gtsam_tolerance == "mapbench" else []
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for problem, truth in DATASETS:
            if args.only and args.only not in problem:
                continue
            for ratio in [float(r) for r in args.ratios.split(",") if r]:
                d = tmp / f"{Path(problem).stem}_{ratio}"
                cmd = [b, "generate", "outliers", str(datasets / problem), "--ratio", str(ratio), "--kind", "random",
                       "--seed", str(SEED), "--out", str(d), "--quiet"]
                if truth:
                    cmd += ["--truth", str(datasets / truth)]
                subprocess.run(cmd, check=True)
                clean_problem(d / "problem.g2o", d / "inliers.txt", d / "clean.g2o")
                subprocess.run([b, "solve", str(d / "clean.g2o"), "--out", str(d / "clean_optimum.g2o")],
                               check=True, capture_output=True)
                runs = [(m, None) for m in methods]
                runs += [(m, w) for (p, r, m, w) in EXTRA if p == problem and r == ratio and m in methods]
                for method, width in runs:
                    wide = ["--kernel-width", str(width)] if width else []
                    row = {"dataset": problem, "ratio": ratio, "method": method, "width": width}
                    for tool in ["mapbench", "gtsam"]:
                        post, weights = d / f"{tool}_{method}_{width}.g2o", d / f"{tool}_{method}_{width}.csv"
                        try:
                            if tool == "mapbench":
                                r = run([b, "solve", str(d / "problem.g2o"), "--method", method, "--json",
                                         "--repeat", str(args.repeat),
                                         "--out", str(post), "--weights", str(weights)] + wide)
                            else:
                                r = run([args.peers_python, str(here / "scripts" / "gtsam_robust.py"),
                                         str(d / "problem.g2o"), "--method", method, "--out", str(post),
                                         "--repeat", str(args.repeat),
                                         "--weights", str(weights)] + wide
                                        + (gnc_tolerance if method == "gnc-tls" else []), timeout=args.timeout)
                        except subprocess.TimeoutExpired:
                            row[tool] = {"timeout": args.timeout}
                            continue
                        score = [b, "score", "--problem", str(d / "problem.g2o"), "--estimate", str(post),
                                 "--inliers", str(d / "inliers.txt"), "--weights", str(weights),
                                 "--clean-optimum", str(d / "clean_optimum.g2o"), "--json"]
                        if truth:
                            score += ["--truth", str(d / "truth.g2o")]
                        s = run(score)
                        row[tool] = {"seconds": r["seconds"], "precision": s["outlier_precision"],
                                     "recall": s["outlier_recall"], "mse_xy_clean": s["mse_xy_clean"],
                                     "chi2_inliers_ratio": s["chi2_inliers_ratio"]}
                    rows.append(row)
                    print(json.dumps(row), file=sys.stderr, flush=True)
    if not args.markdown:
        json.dump(rows, sys.stdout, indent=1)
        return
    print("| dataset | ratio | method (width) | mapbench P / R | GTSAM P / R | mapbench MSE_xy_clean | GTSAM MSE_xy_clean "
          "| mapbench s | GTSAM s | time ratio |")
    print("|---|---:|---|---:|---:|---:|---:|---:|---:|---:|")

    def pr(t):
        if "timeout" in t:
            return "-"
        return f"{t['precision']:.3f} / {t['recall']:.3f}" if t["precision"] is not None else f"- / {t['recall']}"

    for r in rows:
        o, g = r["mapbench"], r["gtsam"]
        width = r["width"] if r["width"] else "default"
        gs = f"> {g['timeout']:.0f} (timeout)" if "timeout" in g else f"{g['seconds']:.3f}"
        ratio = "-" if "timeout" in g else f"{o['seconds'] / g['seconds']:.2f}"
        gm = "-" if "timeout" in g else f"{g['mse_xy_clean']:.3g}"
        print(f"| {r['dataset']} | {r['ratio']} | {r['method']} ({width}) | {pr(o)} | {pr(g)} | "
              f"{o['mse_xy_clean']:.3g} | {gm} | {o['seconds']:.3f} | {gs} | {ratio} |")


if __name__ == "__main__":
    main()
