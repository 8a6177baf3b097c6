#!/usr/bin/env python3
"""GTSAM's robust back-ends on a g2o problem with false loop closures: the peer
of `mapbench solve --method huber|cauchy|dcs|gnc-tls` (run it in the peers'
virtualenv, see ../shared/peers/README.md).

    python gtsam_robust.py PROBLEM.g2o --method huber|cauchy|dcs|gnc-tls \
        [--kernel-width W] [--out POSTERIOR.g2o] [--weights WEIGHTS.csv] [--repeat K] \
        [--rel-tol R] [--abs-tol A] [--gnc-cost-tol G]

The same model as mapbench's robust methods: odometry (edges between poses
consecutive in id order) is trusted, every other edge goes through the kernel,
whose width W is a Mahalanobis distance (default: the square root of the
chi-square 0.99 quantile for the edge's dimension):

- huber, cauchy: `noiseModel.Robust` with `mEstimator.Huber(W)` / `Cauchy(W)`,
  optimised by Levenberg-Marquardt (GTSAM reweights at every linearisation);
- dcs: `mEstimator.DCS(W^2)` (GTSAM's DCS parameter is Phi, on the squared distance);
- gnc-tls: `GncLMOptimizer` with the TLS loss, the odometry as known inliers,
  thresholds `setInlierCostThresholdsAtProbability(0.99)` (the same chi-square
  quantile, on GTSAM's error 0.5 r^2) unless --kernel-width is given.

The first pose is held by a tight prior (as ../shared/peers/gtsam_solve.py).
Prints one JSON object: `seconds` (median of the `optimize()` calls alone),
`iterations`, and where the posterior (full-precision vertex lines) and the
weights per edge (`edge,weight`, file order) were written.
"""
import argparse
import json
import statistics
import sys
import time

import numpy as np
import gtsam

CHI2_99 = [6.635, 9.210, 11.345, 13.277, 15.086, 16.812]


def is_3d(path):
    with open(path) as f:
        for line in f:
            tag = line.split(maxsplit=1)[0] if line.strip() else ""
            if tag.startswith(("VERTEX_SE3", "EDGE_SE3", "VERTEX3", "EDGE3")):
                return True
            if tag.startswith(("VERTEX_SE2", "EDGE_SE2", "VERTEX2", "EDGE2")):
                return False
    return False


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("problem")
    ap.add_argument("--method", required=True, choices=["huber", "cauchy", "dcs", "gnc-tls"])
    ap.add_argument("--kernel-width", type=float)
    ap.add_argument("--out")
    ap.add_argument("--weights")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--rel-tol", type=float, default=1e-5,
                    help="Levenberg-Marquardt's relativeErrorTol (GTSAM's default 1e-5, as mapbench's Huber, Cauchy and DCS; its GNC-TLS: 1e-6)")
    ap.add_argument("--abs-tol", type=float, default=1e-5,
                    help="absoluteErrorTol, on GTSAM's error: half the cost mapbench's rule is on "
                         "(the robust cost here; GTSAM's default 1e-5)")
    ap.add_argument("--gnc-cost-tol", type=float, default=1e-5,
                    help="gnc-tls: the outer loop's relativeCostTol (GTSAM's default 1e-5; mapbench's 1e-6)")
    a = ap.parse_args()

    three = is_3d(a.problem)
    graph, initial = gtsam.readG2o(a.problem, three)
    dof = 6 if three else 3
    width = a.kernel_width if a.kernel_width else CHI2_99[dof - 1] ** 0.5
    poses = sorted(initial.keys())
    rank = {k: i for i, k in enumerate(poses)}
    edges = graph.size()

    def odometry(f):
        k = f.keys()
        return len(k) == 2 and abs(rank[k[0]] - rank[k[1]]) == 1

    kernel = None
    if a.method == "huber":
        kernel = gtsam.noiseModel.mEstimator.Huber.Create(width)
    elif a.method == "cauchy":
        kernel = gtsam.noiseModel.mEstimator.Cauchy.Create(width)
    elif a.method == "dcs":
        kernel = gtsam.noiseModel.mEstimator.DCS.Create(width * width)

    between = gtsam.BetweenFactorPose3 if three else gtsam.BetweenFactorPose2
    robust = gtsam.NonlinearFactorGraph()
    inliers = []
    for i in range(edges):
        f = graph.at(i)
        if kernel is None or odometry(f):
            robust.add(f)
        else:
            k = f.keys()
            model = gtsam.noiseModel.Robust.Create(kernel, f.noiseModel())
            robust.add(between(k[0], k[1], f.measured(), model))
        if odometry(f):
            inliers.append(i)
    first = poses[0]
    at = initial.atPose3 if three else initial.atPose2
    prior = (gtsam.PriorFactorPose3 if three else gtsam.PriorFactorPose2)(
        first, at(first), gtsam.noiseModel.Diagonal.Sigmas(np.full(dof, 1e-6)))
    robust.add(prior)
    inliers.append(edges)

    times, result, iterations, weights = [], None, None, None
    for _ in range(max(1, a.repeat)):
        lm = gtsam.LevenbergMarquardtParams()
        lm.setRelativeErrorTol(a.rel_tol)
        lm.setAbsoluteErrorTol(a.abs_tol)
        if a.method == "gnc-tls":
            params = gtsam.GncLMParams(lm)
            params.setLossType(gtsam.GncLossType.TLS)
            params.setKnownInliers(inliers)
            params.setRelativeCostTol(a.gnc_cost_tol)
            opt = gtsam.GncLMOptimizer(robust, initial, params)
            if a.kernel_width:
                opt.setInlierCostThresholds(0.5 * width * width)
            else:
                opt.setInlierCostThresholdsAtProbability(0.99)
        else:
            opt = gtsam.LevenbergMarquardtOptimizer(robust, initial, lm)
        t = time.perf_counter()
        result = opt.optimize()
        times.append(time.perf_counter() - t)
        if a.method == "gnc-tls":
            weights = [float(w) for w in np.asarray(opt.getWeights())[:edges]]
        else:
            iterations = int(opt.iterations())

    if weights is None:
        weights = []
        for i in range(edges):
            f = graph.at(i)
            if odometry(f):
                weights.append(1.0)
            else:
                r = f.noiseModel().whiten(f.unwhitenedError(result))
                weights.append(float(kernel.weight(float(np.linalg.norm(r)))))

    if a.out:
        with open(a.out, "w") as out:
            for k in poses:
                if three:
                    p = result.atPose3(k)
                    t, q = p.translation(), p.rotation().toQuaternion()
                    out.write("VERTEX_SE3:QUAT %d %.17g %.17g %.17g %.17g %.17g %.17g %.17g\n"
                              % (k, t[0], t[1], t[2], q.x(), q.y(), q.z(), q.w()))
                else:
                    p = result.atPose2(k)
                    out.write("VERTEX_SE2 %d %.17g %.17g %.17g\n" % (k, p.x(), p.y(), p.theta()))
    if a.weights:
        with open(a.weights, "w") as out:
            out.write("edge,weight\n")
            for i, w in enumerate(weights):
                out.write("%d,%.17g\n" % (i, min(1.0, max(0.0, w))))
    json.dump({"tool": "gtsam", "method": a.method, "kernel_width": width, "seconds": statistics.median(times),
               "seconds_runs": times, "iterations": iterations, "edges": edges,
               "rejected": sum(1 for w in weights if w < 0.5)}, sys.stdout)
    print()


if __name__ == "__main__":
    main()
