#!/usr/bin/env python3
"""Reference solvers against GTSAM, side by side in one run.

For each dataset: `mapbench solve --method gn|lm --repeat R --json` (solver
seconds, file I/O excluded) and ../shared/peers/gtsam_solve.py (optimize()
seconds), each solving --repeat times in one process, medians compared (with
--cold, ours in a process each, as before issue 22). chi2 is compared
in g2o's convention: ours is g2o's chi2 by construction, GTSAM's result is
re-scored by the peer script (chi2_g2o_convention_final).

With --g2o, the Gauss-Newton sets are also solved by g2o itself
(../shared/peers/g2o_solve.py, its optimize() seconds, median of --repeat
runs) for as many iterations as ours took (g2o has no convergence test), and
the table gets the time per iteration of each and their ratio. g2o gets the
3D files with every quaternion normalised (a copy in a temporary directory):
it builds its rotations from the quaternions as written, so on the raw files
it minimises a chi2 that is not ours by about 1e-8 relative at the start and
5e-6 at parking_garage's optimum (DESIGN.md, "Quaternions"); ours normalises
on read, and on the normalised copy the two chi2 agree to 1e-14.

  python3 scripts/compare_gtsam.py [--peers-python $VENV/bin/python] \
      --datasets ../shared/datasets --repeat 3 [--g2o] [--gn-only]
"""

import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

GN_SETS = ["2d/m3500_carlone.g2o", "2d/city10000.g2o", "2d/intel_sesync.g2o", "3d/sphere2500.g2o", "3d/parking_garage.g2o"]
LM_SETS = ["3d/cubicle.g2o", "3d/torus3d.g2o"]


def run_json(cmd):
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out[out.index("{"):])


def ours(binary, path, method, repeat, cold):
    if cold:
        # Each solve in a process of its own: each pays for its fresh memory.
        runs = [run_json([binary, "solve", "--method", method, "--json", str(path)]) for _ in range(repeat)]
    else:
        # As the peers' scripts time theirs: repeated solves in one process, the median.
        runs = [run_json([binary, "solve", "--method", method, "--repeat", str(repeat), "--json", str(path)])]
    return {
        "chi2": runs[0]["chi2"],
        "iterations": runs[0]["iterations"],
        "stop": runs[0]["stop"],
        "seconds": statistics.median(r["seconds"] for r in runs),
    }


def gtsam(python, peers, path, method, repeat):
    r = run_json([python, str(peers / "gtsam_solve.py"), str(path), "--method", method, "--repeat", str(repeat)])
    return {
        "chi2": r["chi2_g2o_convention_final"],
        "chi2_initial": r["chi2_g2o_convention_initial"],
        "iterations": r["iterations"],
        "seconds": r["optimize_s"],
    }


# Where the quaternion (x, y, z, w) of each 3D line starts.
QUATERNION_AT = {"VERTEX_SE3:QUAT": 5, "EDGE_SE3:QUAT": 6}


def normalised_copy(path, directory):
    """`path` with every VERTEX_SE3:QUAT / EDGE_SE3:QUAT quaternion divided by its norm."""
    out = Path(directory) / path.name
    with open(path) as src, open(out, "w") as dst:
        for line in src:
            fields = line.split()
            at = QUATERNION_AT.get(fields[0]) if fields else None
            if at is not None:
                q = [float(x) for x in fields[at:at + 4]]
                norm = math.sqrt(sum(x * x for x in q))
                fields[at:at + 4] = [repr(x / norm) for x in q]
                line = " ".join(fields) + "\n"
            dst.write(line)
    return out


def g2o(python, peers, path, method, iterations, repeat):
    r = run_json([python, str(peers / "g2o_solve.py"), str(path), "--method", method,
                  "--iters", str(iterations), "--repeat", str(repeat)])
    return {"chi2": r["chi2_final"], "iterations": r["iterations"], "seconds": r["optimize_s"]}


def main():
    here = Path(__file__).resolve().parent.parent
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--peers-python", default=str(Path(tempfile.gettempdir()) / "mapbench-peers" / "bin" / "python"))
    ap.add_argument("--datasets", default=str(here.parent / "shared" / "datasets"))
    ap.add_argument("--peers", default=str(here.parent / "shared" / "peers"))
    ap.add_argument("--binary", default=str(here / "target" / "release" / "mapbench"))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--markdown", action="store_true", help="(the table is always markdown)")
    ap.add_argument("--g2o", action="store_true", help="also g2o on the Gauss-Newton sets, per iteration")
    ap.add_argument("--gn-only", action="store_true", help="the Gauss-Newton sets only")
    ap.add_argument("--cold", action="store_true",
                    help="time our solves in a process each (the peers' are repeated in one process)")
    args = ap.parse_args()
    datasets, peers = Path(args.datasets), Path(args.peers)
    rows = []
    groups = (("gn", GN_SETS),) if args.gn_only else (("gn", GN_SETS), ("lm", LM_SETS))
    g2o_rows = []
    for method, sets in groups:
        for name in sets:
            path = datasets / name
            a = ours(args.binary, path, method, args.repeat, args.cold)
            b = gtsam(args.peers_python, peers, path, method, args.repeat)
            # GN for GTSAM on the LM sets, to show where plain GN fails from the same start.
            extra = gtsam(args.peers_python, peers, path, "gn", 1) if method == "lm" else None
            rows.append((method, name, a, b, extra))
            print(f"{method} {name}: ours {a}  gtsam {b}  gtsam-gn {extra}", file=sys.stderr)
            if args.g2o and method == "gn":
                with tempfile.TemporaryDirectory() as tmp:
                    g2o_path = normalised_copy(path, tmp) if name.startswith("3d/") else path
                    c = g2o(args.peers_python, peers, g2o_path, method, a["iterations"], args.repeat)
                g2o_rows.append((name, a, c))
                print(f"{method} {name}: g2o {c}", file=sys.stderr)
    print("| solver | dataset | mapbench chi2 | GTSAM chi2 (g2o convention) | chi2 rel. diff | mapbench s (iters) | GTSAM s (iters) | time ratio |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for method, name, a, b, extra in rows:
        rel = (a["chi2"] - b["chi2"]) / b["chi2"]
        ratio = a["seconds"] / b["seconds"]
        note = ""
        if extra is not None:
            note = f" (GTSAM GN: chi2 {extra['chi2']:.6g} after {extra['iterations']} iterations)"
        print(
            f"| {method} | {name}{note} | {a['chi2']:.9g} | {b['chi2']:.9g} | {rel:+.2e} | "
            f"{a['seconds']:.4f} ({a['iterations']}) | {b['seconds']:.4f} ({b['iterations']}) | {ratio:.2f} |"
        )
    if g2o_rows:
        print()
        print("| dataset | mapbench chi2 | g2o chi2 | mapbench ms / iteration | g2o ms / iteration | ratio |")
        print("|---|---:|---:|---:|---:|---:|")
        for name, a, c in g2o_rows:
            ours_ms = 1000 * a["seconds"] / a["iterations"]
            g2o_ms = 1000 * c["seconds"] / c["iterations"]
            print(f"| {name} | {a['chi2']:.9g} | {c['chi2']:.9g} | {ours_ms:.2f} | {g2o_ms:.2f} | {ours_ms / g2o_ms:.2f} |")


if __name__ == "__main__":
    main()
