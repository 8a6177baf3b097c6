#!/usr/bin/env python3
"""Golden reference numbers for mapbench's evaluator, computed by g2o (g2opy) and evo.

Run from the project root (the checkout, beside ../shared):

    /tmp/mapbench-peers/bin/python evaluator/tests/golden/make_golden.py \\
        --datasets ../shared/datasets --out evaluator/tests/golden/peers.json

What it does, deterministically (no clock, no unseeded randomness in the output):

1. Writes the synthetic fixtures next to this script (our own data, see
   make_fixture_2d / make_fixture_3d): a 2D pose+landmark problem
   (VERTEX_SE2, VERTEX_XY, EDGE_SE2, EDGE_SE2_XY, FIX 0) and a 3D one
   (VERTEX_SE3:QUAT, VERTEX_TRACKXYZ, PARAMS_SE3OFFSET, EDGE_SE3:QUAT,
   EDGE_SE3_TRACKXYZ), each with a truth file, a perturbed estimate and the
   solution g2o's Gauss-Newton reaches from the problem's initial values.
   --keep-fixtures uses the fixture files already present instead.
2. For every case: chi2 = g2o SparseOptimizer.chi2() of the estimate's vertex
   values on the problem's edges (written as the exact sum, math.fsum, of the
   per-edge chi2() terms g2o adds: g2o sums in its edge-set order (pointer-ordered), so its own total
   varies in the last bits between runs; the two are checked to agree to 1e-12) (all edges: every vertex is un-fixed before
   initializeOptimization, since g2o leaves edges whose vertices are all fixed
   out of the active set; no robust kernel), chi2_truth the same for the
   truth's values. The values are fed to g2o as a temporary file (estimate
   VERTEX lines + the problem's other lines) parsed by g2o's own load().
   3D: every quaternion (vertices, EDGE_SE3:QUAT measurements,
   PARAMS_SE3OFFSET) is first normalised, q / sqrt(qx^2+qy^2+qz^2+qw^2)
   (summed in file order), and written back with repr; chi2_raw_quaternions
   is g2o on the file as written.
3. MSE/RMSE with evo: pose-only files use evo's trajectory API
   (PoseTrajectory3D.align(ref, correct_scale=False), APE translation_part and
   rotation_angle_rad RMSE, mse = rmse**2); files with landmarks use
   evo.core.geometry.umeyama_alignment on the stacked 3xN positions of poses
   and landmarks (2D lifted with z = 0), mse_xy with numpy over all vertices,
   rotation angles over poses with evo.core.lie_algebra
   (so3_log_angle(relative_so3(R_ref, R_align R_est)))). 2D headings become
   yaw quaternions (cos th/2, 0, 0, sin th/2), as in ../shared/peers/evo_ape.py.
4. "checks": independent numpy re-computations (our own residuals for the four
   edge types, our own closed-form SE(2) / SVD SE(3) alignment) and their
   relative differences from g2o / evo.

All temporary files go to a tempfile.TemporaryDirectory().
"""
import argparse
import importlib.metadata
import json
import math
import os
import shlex
import sys
import tempfile

import numpy as np
import g2opy as g2o
from evo.core import geometry, metrics, trajectory
from evo.core import lie_algebra as lie
from evo.core import transformations as tr

HERE = os.path.dirname(os.path.abspath(__file__))
TWO_PI = 2.0 * math.pi

POSE_TAGS = ("VERTEX_SE2", "VERTEX_SE3:QUAT")
LANDMARK_TAGS = ("VERTEX_XY", "VERTEX_TRACKXYZ")
VERTEX_DIM = {"VERTEX_SE2": 3, "VERTEX_XY": 2, "VERTEX_SE3:QUAT": 7, "VERTEX_TRACKXYZ": 3}
# tag -> (number of parameter ids, measurement size, error dimension)
EDGE_SPEC = {"EDGE_SE2": (0, 3, 3), "EDGE_SE2_XY": (0, 2, 2),
             "EDGE_SE3:QUAT": (0, 7, 6), "EDGE_SE3_TRACKXYZ": (1, 3, 3)}


# --------------------------------------------------------------------------- numbers, RNG

def fr(x):
    """Shortest round-trip text of a float (numpy scalars converted first)."""
    return repr(float(x))


def fi(x):
    """Information matrix entries: 10 significant digits keep the fixtures small."""
    return "%.10g" % float(x)


class SplitMix64:
    """Tiny deterministic RNG (SplitMix64 + Box-Muller), independent of numpy's streams."""
    MASK = (1 << 64) - 1

    def __init__(self, seed):
        self.s = seed & self.MASK

    def u64(self):
        self.s = (self.s + 0x9E3779B97F4A7C15) & self.MASK
        z = self.s
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & self.MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & self.MASK
        return z ^ (z >> 31)

    def uniform(self):
        return ((self.u64() >> 11) + 0.5) / 9007199254740992.0  # in (0, 1)

    def normal(self):
        u1, u2 = self.uniform(), self.uniform()
        return math.sqrt(-2.0 * math.log(u1)) * math.cos(TWO_PI * u2)

    def normals(self, n):
        return np.array([self.normal() for _ in range(n)])


def random_cov(rng, sigmas, mix=0.5):
    """A full (correlated) covariance with the given marginal standard deviations."""
    n = len(sigmas)
    while True:
        a = np.eye(n) + mix * rng.normals(n * n).reshape(n, n)
        c = a @ a.T
        d = np.sqrt(np.diag(c))
        c = c / np.outer(d, d)
        if np.linalg.eigvalsh(c).min() > 0.15:
            break
    s = np.diag(np.asarray(sigmas, dtype=float))
    return s @ c @ s


def sample(rng, cov):
    return np.linalg.cholesky(cov) @ rng.normals(len(cov))


def info_upper(cov):
    """Information = cov^-1, upper triangle row-major, as written in g2o files."""
    om = np.linalg.inv(cov)
    om = 0.5 * (om + om.T)
    n = len(om)
    return [om[i, j] for i in range(n) for j in range(i, n)]


def wrap(a):
    """Angle to [-pi, pi)."""
    return a - TWO_PI * math.floor((a + math.pi) / TWO_PI)


# --------------------------------------------------------------------------- SE(2), SE(3) helpers

def se2_mul(a, b):
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2])


def se2_inv(a):
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-c * a[0] - s * a[1], s * a[0] - c * a[1], -a[2])


def se2_apply(a, p):
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * p[0] - s * p[1], a[1] + s * p[0] + c * p[1])


def se2_inv_apply(a, p):
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = p[0] - a[0], p[1] - a[1]
    return (c * dx + s * dy, -s * dx + c * dy)


def quat_to_R(q):
    """q = (x, y, z, w), assumed unit."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def R_to_quat(R):
    """Rotation matrix -> unit quaternion (x, y, z, w) with w >= 0 (Shepperd)."""
    tr_ = R[0, 0] + R[1, 1] + R[2, 2]
    if tr_ > 0:
        s = math.sqrt(tr_ + 1.0) * 2
        w, x, y, z = 0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        w, x, y, z = (R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        w, x, y, z = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        w, x, y, z = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s
    q = np.array([x, y, z, w])
    q = q / math.sqrt(x * x + y * y + z * z + w * w)
    return -q if q[3] < 0 else q


def normalise_quat(q):
    x, y, z, w = (float(v) for v in q)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    return (x / n, y / n, z / n, w / n)


def rotvec_to_R(v):
    th = float(np.linalg.norm(v))
    if th < 1e-300:
        return np.eye(3)
    k = np.asarray(v, dtype=float) / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * (K @ K)


def T_make(R, t):
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def T_inv(T):
    R, t = T[:3, :3], T[:3, 3]
    return T_make(R.T, -R.T @ t)


def Rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def Ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def Rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def quat_text(R, negate=False):
    """Unit quaternion of R as 'qx qy qz qw' (normalised, full precision)."""
    q = normalise_quat(R_to_quat(R))
    if negate:
        q = tuple(-v for v in q)
    return " ".join(fr(v) for v in q)


def se3_text(T, negate=False):
    return " ".join(fr(v) for v in T[:3, 3]) + " " + quat_text(T[:3, :3], negate)


# --------------------------------------------------------------------------- synthetic fixtures

def observations(pose_xyz, lm_xyz, max_range, per_pose, min_obs):
    """Deterministic data association: each pose sees its nearest landmarks in range;
    landmarks seen fewer than min_obs times get extra observations from the nearest poses."""
    obs = []
    for i, p in enumerate(pose_xyz):
        d = np.linalg.norm(lm_xyz - p, axis=1)
        near = [int(m) for m in np.argsort(d, kind="stable") if d[m] < max_range][:per_pose]
        obs.extend((i, m) for m in near)
    for m in range(len(lm_xyz)):
        have = {i for i, mm in obs if mm == m}
        if len(have) < min_obs:
            d = np.linalg.norm(pose_xyz - lm_xyz[m], axis=1)
            for i in np.argsort(d, kind="stable"):
                if len(have) >= min_obs:
                    break
                if int(i) not in have:
                    have.add(int(i))
                    obs.append((int(i), m))
    obs.sort()
    return obs


def make_fixture_2d(seed=20240611, n_poses=120, n_lm=24):
    rng = SplitMix64(seed)
    half = n_poses // 2
    truth = []
    for k in range(n_poses):
        lap, phi = k // half, TWO_PI * (k % half) / half
        a, b = 10.0 + lap, 6.0 + 0.6 * lap
        x, y = a * math.cos(phi) + 0.3 * math.sin(3 * phi), b * math.sin(phi)
        dx, dy = -a * math.sin(phi) + 0.9 * math.cos(3 * phi), b * math.cos(phi)
        truth.append((x, y, wrap(math.atan2(dy, dx) + 0.05 * math.sin(5 * phi))))
    lms = []
    for m in range(n_lm):
        psi = TWO_PI * (m + 0.5) / n_lm
        side = 1.0 if m % 2 == 0 else -1.0
        off = side * (2.0 + 1.5 * rng.uniform())
        lms.append(((10.5 + off) * math.cos(psi), (6.3 + 0.8 * off) * math.sin(psi)))
    lm_ids = [1000 + m for m in range(n_lm)]

    edges = []  # (tag, i, j, measurement tuple, info list), in temporal order
    odo = []
    for k in range(n_poses):
        if k > 0:
            rel = se2_mul(se2_inv(truth[k - 1]), truth[k])
            cov = random_cov(rng, [0.05, 0.03, 0.01])
            n = sample(rng, cov)
            z = se2_mul(rel, se2_inv(tuple(n)))  # z^-1 * rel = n exactly
            z = (z[0], z[1], wrap(z[2]))
            odo.append(z)
            edges.append(("EDGE_SE2", k - 1, k, z, info_upper(cov), k))
        if k >= half and k % 8 == 3:
            j = k - half
            rel = se2_mul(se2_inv(truth[j]), truth[k])
            cov = random_cov(rng, [0.10, 0.08, 0.02])
            n = sample(rng, cov)
            z = se2_mul(rel, se2_inv(tuple(n)))
            edges.append(("EDGE_SE2", j, k, (z[0], z[1], wrap(z[2])), info_upper(cov), k))
    pxy = np.array([[p[0], p[1]] for p in truth])
    obs = observations(pxy, np.array(lms), 6.0, 3, 2)
    first_obs = {}
    for i, m in obs:
        h = se2_inv_apply(truth[i], lms[m])
        cov = random_cov(rng, [0.08, 0.06])
        n = sample(rng, cov)
        z = (h[0] - n[0], h[1] - n[1])  # e = h - z = n
        edges.append(("EDGE_SE2_XY", i, lm_ids[m], z, info_upper(cov), i))
        first_obs.setdefault(m, (i, z))
    edges.sort(key=lambda e: (e[5], 0 if e[0] == "EDGE_SE2" else 1))  # stable: time order

    # initial estimate: dead reckoning (heading NOT wrapped), landmarks from first sighting
    init = [truth[0]]
    for z in odo:
        init.append(se2_mul(init[-1], z))
    init_lm = {m: se2_apply(init[i], z) for m, (i, z) in first_obs.items()}

    problem = ["# mapbench synthetic 2D pose+landmark fixture (make_golden.py, seed %d)" % seed]
    lm_by_pose = {}
    for m, (i, _) in first_obs.items():
        lm_by_pose.setdefault(i, []).append(m)
    for k in range(n_poses):
        problem.append("VERTEX_SE2 %d %s" % (k, " ".join(fr(v) for v in init[k])))
        for m in sorted(lm_by_pose.get(k, [])):
            problem.append("VERTEX_XY %d %s" % (lm_ids[m], " ".join(fr(v) for v in init_lm[m])))
    for tag, i, j, z, inf, _ in edges:
        problem.append("%s %d %d %s %s" % (tag, i, j, " ".join(fr(v) for v in z), " ".join(fi(v) for v in inf)))
    problem.append("FIX 0")

    truth_lines = ["VERTEX_SE2 %d %s" % (k, " ".join(fr(v) for v in truth[k])) for k in range(n_poses)]
    truth_lines += ["VERTEX_XY %d %s" % (lm_ids[m], " ".join(fr(v) for v in lms[m])) for m in range(n_lm)]

    # estimate: rigidly moved truth (yaw 0.7 rad, t = (5, -3)) plus noise; landmarks listed first
    G = (5.0, -3.0, 0.7)
    est_lines = []
    for m in range(n_lm):
        p = se2_apply(G, lms[m])
        est_lines.append("VERTEX_XY %d %s %s" % (lm_ids[m], fr(p[0] + 0.25 * rng.normal()),
                                                 fr(p[1] + 0.25 * rng.normal())))
    for k in range(n_poses):
        n = (0.15 * rng.normal(), 0.15 * rng.normal(), 0.04 * rng.normal())
        p = se2_mul(se2_mul(G, truth[k]), n)
        est_lines.append("VERTEX_SE2 %d %s %s %s" % (k, fr(p[0]), fr(p[1]), fr(wrap(p[2]))))
    return problem, truth_lines, est_lines


def make_fixture_3d(seed=20240612, n_poses=60, n_lm=20):
    rng = SplitMix64(seed)
    half = n_poses // 2
    truth = []
    for k in range(n_poses):
        lap, phi = k // half, TWO_PI * (k % half) / half
        r = 8.0 + 0.8 * lap
        t = np.array([r * math.cos(phi), r * math.sin(phi), 1.5 * lap + 0.8 * math.sin(2 * phi)])
        R = Rz(phi + 0.5 * math.pi) @ Ry(0.1 * math.sin(3 * phi)) @ Rx(0.15 * math.cos(2 * phi))
        truth.append(T_make(R, t))
    lms = []
    for m in range(n_lm):
        psi = TWO_PI * (m + 0.5) / n_lm
        rr = 8.4 + (1.0 if m % 2 == 0 else -1.0) * (2.0 + 1.5 * rng.uniform())
        lms.append(np.array([rr * math.cos(psi), rr * math.sin(psi), 3.0 * rng.uniform()]))
    lm_ids = [1000 + m for m in range(n_lm)]
    # parameter 0: identity offset; parameter 1: a camera-like mounting (rotated and shifted)
    offsets = {0: T_make(np.eye(3), np.zeros(3)),
               1: T_make(Rz(-0.5 * math.pi) @ Rx(-0.5 * math.pi) @ Ry(0.2), np.array([0.1, -0.05, 0.3]))}

    def se3_meas(rel, cov):
        n = sample(rng, cov)
        qv = n[3:]
        N = T_make(quat_to_R(normalise_quat((qv[0], qv[1], qv[2], math.sqrt(1.0 - qv @ qv)))), n[:3])
        return rel @ T_inv(N)  # z^-1 * rel = N, i.e. g2o's error = n

    edges = []
    odo = []
    for k in range(n_poses):
        if k > 0:
            cov = random_cov(rng, [0.05, 0.04, 0.03, 0.004, 0.004, 0.006])
            Z = se3_meas(T_inv(truth[k - 1]) @ truth[k], cov)
            odo.append(Z)
            edges.append(("EDGE_SE3:QUAT", k - 1, k, Z, info_upper(cov), k))
        if k >= half and k % 6 == 2:
            j = k - half
            cov = random_cov(rng, [0.10, 0.10, 0.08, 0.008, 0.008, 0.01])
            edges.append(("EDGE_SE3:QUAT", j, k, se3_meas(T_inv(truth[j]) @ truth[k], cov), info_upper(cov), k))
    pxyz = np.array([T[:3, 3] for T in truth])
    obs = observations(pxyz, np.array(lms), 7.0, 3, 2)
    first_obs = {}
    for c, (i, m) in enumerate(obs):
        pid = 1 if c % 3 == 1 else 0
        h = (T_inv(truth[i] @ offsets[pid]) @ np.append(lms[m], 1.0))[:3]
        cov = random_cov(rng, [0.06, 0.05, 0.10])
        z = h - sample(rng, cov)  # e = h - z = n
        edges.append(("EDGE_SE3_TRACKXYZ", i, lm_ids[m], (pid, z), info_upper(cov), i))
        first_obs.setdefault(m, (i, pid, z))
    edges.sort(key=lambda e: (e[5], 0 if e[0] == "EDGE_SE3:QUAT" else 1))

    init = [truth[0]]
    for Z in odo:
        init.append(init[-1] @ Z)
    init_lm = {m: (init[i] @ offsets[pid] @ np.append(z, 1.0))[:3] for m, (i, pid, z) in first_obs.items()}

    problem = ["# mapbench synthetic 3D pose+point fixture (make_golden.py, seed %d)" % seed]
    for pid, O in offsets.items():
        problem.append("PARAMS_SE3OFFSET %d %s" % (pid, se3_text(O)))
    lm_by_pose = {}
    for m, (i, _, _) in first_obs.items():
        lm_by_pose.setdefault(i, []).append(m)
    for k in range(n_poses):
        problem.append("VERTEX_SE3:QUAT %d %s" % (k, se3_text(init[k], negate=(k % 7 == 3))))
        for m in sorted(lm_by_pose.get(k, [])):
            problem.append("VERTEX_TRACKXYZ %d %s" % (lm_ids[m], " ".join(fr(v) for v in init_lm[m])))
    for c, (tag, i, j, z, inf, _) in enumerate(edges):
        if tag == "EDGE_SE3:QUAT":
            meas = se3_text(z, negate=(c % 5 == 2))
        else:
            meas = "%d %s" % (z[0], " ".join(fr(v) for v in z[1]))
        problem.append("%s %d %d %s %s" % (tag, i, j, meas, " ".join(fi(v) for v in inf)))
    problem.append("FIX 0")

    truth_lines = ["VERTEX_SE3:QUAT %d %s" % (k, se3_text(truth[k], negate=(k % 7 == 5))) for k in range(n_poses)]
    truth_lines += ["VERTEX_TRACKXYZ %d %s" % (lm_ids[m], " ".join(fr(v) for v in lms[m])) for m in range(n_lm)]

    G = T_make(rotvec_to_R(0.6 * np.array([1.0, 2.0, 3.0]) / math.sqrt(14.0)), np.array([2.0, -1.0, 3.0]))
    est_lines = []
    for m in range(n_lm):
        p = (G @ np.append(lms[m], 1.0))[:3] + 0.15 * rng.normals(3)
        est_lines.append("VERTEX_TRACKXYZ %d %s" % (lm_ids[m], " ".join(fr(v) for v in p)))
    for k in range(n_poses):
        Nk = T_make(rotvec_to_R(0.03 * rng.normals(3)), 0.1 * rng.normals(3))
        est_lines.append("VERTEX_SE3:QUAT %d %s" % (k, se3_text(G @ truth[k] @ Nk, negate=(k % 4 == 1))))
    return problem, truth_lines, est_lines


def write_lines(path, lines):
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def g2o_gauss_newton(problem_path, out_path, iters):
    """g2o's own GN (BlockSolverX + Eigen sparse Cholesky) from the problem's initial values,
    gauge from the file's FIX line; writes the result's VERTEX lines at full precision."""
    opt = g2o.SparseOptimizer()
    opt.set_algorithm(g2o.OptimizationAlgorithmGaussNewton(g2o.BlockSolverX(g2o.LinearSolverEigenX())))
    if not opt.load(problem_path):
        raise SystemExit("g2o could not load " + problem_path)
    opt.initialize_optimization()
    opt.optimize(iters)
    lines = []
    for vid in sorted(opt.vertices()):
        v = opt.vertex(vid)
        d = [float(x) for x in v.get_estimate_data()]
        kind = type(v).__name__
        if kind == "VertexSE2":
            lines.append("VERTEX_SE2 %d %s" % (vid, " ".join(fr(x) for x in d)))
        elif kind == "VertexPointXY":
            lines.append("VERTEX_XY %d %s" % (vid, " ".join(fr(x) for x in d)))
        elif kind == "VertexSE3":
            q = normalise_quat(d[3:7])
            lines.append("VERTEX_SE3:QUAT %d %s" % (vid, " ".join(fr(x) for x in list(d[:3]) + list(q))))
        elif kind == "VertexPointXYZ":
            lines.append("VERTEX_TRACKXYZ %d %s" % (vid, " ".join(fr(x) for x in d)))
        else:
            raise SystemExit("unexpected vertex type " + kind)
    write_lines(out_path, ["# g2o GaussNewton, %d iterations from the problem's initial values (make_golden.py)"
                           % iters] + lines)


def make_fixtures(folder, gn_iters=30):
    for name, maker in (("landmarks2d", make_fixture_2d), ("landmarks3d", make_fixture_3d)):
        problem, truth, est = maker()
        write_lines(os.path.join(folder, name + "_problem.g2o"), problem)
        write_lines(os.path.join(folder, name + "_truth.g2o"), ["# truth of %s_problem.g2o" % name] + truth)
        write_lines(os.path.join(folder, name + "_estimate.g2o"),
                    ["# rigidly moved + noisy truth of %s_problem.g2o" % name] + est)
        g2o_gauss_newton(os.path.join(folder, name + "_problem.g2o"),
                         os.path.join(folder, name + "_g2o_gn.g2o"), gn_iters)


# --------------------------------------------------------------------------- file handling

def normalised_lines(path):
    """The file's lines with every quaternion normalised (text otherwise unchanged)."""
    out = []
    with open(path) as f:
        for line in f:
            tok = line.split()
            if tok and tok[0] in ("VERTEX_SE3:QUAT", "PARAMS_SE3OFFSET", "EDGE_SE3:QUAT"):
                a = 5 if tok[0] != "EDGE_SE3:QUAT" else 6
                q = normalise_quat(tok[a:a + 4])
                tok[a:a + 4] = [fr(v) for v in q]
                out.append(" ".join(tok))
            else:
                out.append(line.rstrip("\n"))
    return out


def parse(lines):
    """Minimal g2o reader for the tags used here (our own, for counts and the numpy checks)."""
    g = {"v": {}, "tag": {}, "e": [], "params": {}, "fixed": [], "order": []}
    for line in lines:
        tok = line.split()
        if not tok or tok[0].startswith("#"):
            continue
        t = tok[0]
        if t in VERTEX_DIM:
            vid = int(tok[1])
            if vid in g["v"]:
                raise SystemExit("duplicate vertex %d" % vid)
            g["v"][vid] = np.array([float(x) for x in tok[2:2 + VERTEX_DIM[t]]])
            g["tag"][vid] = t
            g["order"].append(vid)
        elif t in EDGE_SPEC:
            npar, nm, ne = EDGE_SPEC[t]
            i, j = int(tok[1]), int(tok[2])
            par = [int(x) for x in tok[3:3 + npar]]
            meas = np.array([float(x) for x in tok[3 + npar:3 + npar + nm]])
            up = [float(x) for x in tok[3 + npar + nm:3 + npar + nm + ne * (ne + 1) // 2]]
            om = np.zeros((ne, ne))
            c = 0
            for r in range(ne):
                for s in range(r, ne):
                    om[r, s] = om[s, r] = up[c]
                    c += 1
            g["e"].append((t, i, j, par, meas, om))
        elif t == "PARAMS_SE3OFFSET":
            g["params"][int(tok[1])] = np.array([float(x) for x in tok[2:9]])
        elif t == "FIX":
            g["fixed"].extend(int(x) for x in tok[1:])
        else:
            raise SystemExit("unsupported tag " + t)
    return g


def vertex_lines(lines):
    return [l for l in lines if l.split() and l.split()[0] in VERTEX_DIM]


def other_lines(lines):
    return [l for l in lines if not (l.split() and l.split()[0] in VERTEX_DIM)]


# --------------------------------------------------------------------------- g2o chi2

def g2o_chi2(path, expect):
    """g2o's SparseOptimizer.chi2() over ALL edges of the file, at the file's vertex values."""
    opt = g2o.SparseOptimizer()
    if not opt.load(path):
        raise SystemExit("g2o could not load " + path)
    n_fixed = 0
    for v in opt.vertices().values():
        n_fixed += bool(v.fixed())
        v.set_fixed(False)
    opt.initialize_optimization()
    opt.compute_active_errors()
    n_v, n_e, n_a = len(opt.vertices()), len(opt.edges()), len(opt.active_edges())
    if expect is not None:
        if n_v != len(expect["v"]) or n_e != len(expect["e"]) or n_a != n_e:
            raise SystemExit("%s: g2o has %d vertices, %d edges (%d active); file has %d, %d"
                             % (path, n_v, n_e, n_a, len(expect["v"]), len(expect["e"])))
        # g2o holds the values we meant (SE3: position exact, rotation via its matrix)
        for vid, val in expect["v"].items():
            d = np.array([float(x) for x in opt.vertex(vid).get_estimate_data()])
            if expect["tag"][vid] == "VERTEX_SE3:QUAT":
                ok = np.array_equal(d[:3], val[:3]) and abs(abs(d[3:] @ val[3:]) - 1) < 1e-12
            else:
                ok = np.array_equal(d, val)
            if not ok:
                raise SystemExit("%s: vertex %d read by g2o as %s, expected %s" % (path, vid, d, val))
    # SparseOptimizer.chi2() adds the edges' chi2() in the order of g2o's edge set, which is
    # ordered by pointer: its last bits change from run to run (~1e-14 relative on 20k edges).
    # For a deterministic golden number we add the same per-edge terms exactly (fsum) and
    # check that g2o's own sum agrees.
    chi2_g2o_sum = float(opt.chi2())
    chi2 = math.fsum(float(e.chi2()) for e in opt.edges())
    if abs(chi2_g2o_sum - chi2) > 1e-12 * abs(chi2):
        raise SystemExit("%s: g2o chi2() %r differs from the sum of its edges %r" % (path, chi2_g2o_sum, chi2))
    return chi2, {"vertices": n_v, "edges": n_e, "active_edges": n_a, "fixed_in_file": n_fixed,
                  "chi2_sum_vs_SparseOptimizer_chi2": "rel. diff < 1e-12"}


def np_chi2(g):
    """Independent chi2 with our own residuals (the definitions in DESIGN.md sec. 3)."""
    v, terms = g["v"], []
    cache3 = {}

    def T3(vid):
        if vid not in cache3:
            x = v[vid]
            cache3[vid] = T_make(quat_to_R(x[3:7]), x[:3])
        return cache3[vid]

    for t, i, j, par, z, om in g["e"]:
        if t == "EDGE_SE2":
            d = se2_mul(se2_inv(tuple(z)), se2_mul(se2_inv(tuple(v[i])), tuple(v[j])))
            e = np.array([d[0], d[1], wrap(d[2])])
        elif t == "EDGE_SE2_XY":
            e = np.array(se2_inv_apply(tuple(v[i]), tuple(v[j]))) - z
        elif t == "EDGE_SE3:QUAT":
            D = T_inv(T_make(quat_to_R(z[3:7]), z[:3])) @ (T_inv(T3(i)) @ T3(j))
            e = np.concatenate([D[:3, 3], R_to_quat(D[:3, :3])[:3]])
        elif t == "EDGE_SE3_TRACKXYZ":
            p = g["params"][par[0]]
            O = T_make(quat_to_R(p[3:7]), p[:3])
            e = (T_inv(T3(i) @ O) @ np.append(v[j], 1.0))[:3] - z
        terms.append(float(e @ om @ e))
    return math.fsum(terms)


# --------------------------------------------------------------------------- evo metrics

def positions_rotations(g, ids, dim):
    """3xN positions (2D lifted with z=0) and, for poses, wxyz quaternions."""
    pos, quats = [], {}
    for vid in ids:
        x, tag = g["v"][vid], g["tag"][vid]
        if tag == "VERTEX_SE2":
            pos.append([x[0], x[1], 0.0])
            quats[vid] = [math.cos(0.5 * x[2]), 0.0, 0.0, math.sin(0.5 * x[2])]
        elif tag == "VERTEX_SE3:QUAT":
            pos.append(list(x[:3]))
            quats[vid] = [x[6], x[3], x[4], x[5]]  # g2o x y z w -> evo w x y z
        else:
            pos.append(list(x[:dim]) + [0.0] * (3 - dim))
    return np.array(pos, dtype=float).T, quats


def evo_metrics(est, ref, dim):
    ids = sorted(ref["v"])
    if sorted(est["v"]) != ids:
        raise SystemExit("estimate and truth have different vertex ids")
    pose_ids = [k for k in ids if ref["tag"][k] in POSE_TAGS]
    has_lm = len(pose_ids) != len(ids)
    X, qe = positions_rotations(est, ids, dim)
    Y, qr = positions_rotations(ref, ids, dim)
    out = {}
    if not has_lm:
        te = trajectory.PoseTrajectory3D(positions_xyz=X.T, orientations_quat_wxyz=np.array([qe[k] for k in ids]),
                                         timestamps=np.array(ids, dtype=float))
        trf = trajectory.PoseTrajectory3D(positions_xyz=Y.T, orientations_quat_wxyz=np.array([qr[k] for k in ids]),
                                          timestamps=np.array(ids, dtype=float))
        r, t, _ = te.align(trf, correct_scale=False)
        ape_t = metrics.APE(metrics.PoseRelation.translation_part)
        ape_t.process_data((trf, te))
        ape_r = metrics.APE(metrics.PoseRelation.rotation_angle_rad)
        ape_r.process_data((trf, te))
        rmse_xy = float(ape_t.get_statistic(metrics.StatisticsType.rmse))
        rmse_th = float(ape_r.get_statistic(metrics.StatisticsType.rmse))
        out.update(mse_xy=rmse_xy ** 2, mse_theta=rmse_th ** 2, rmse_xy=rmse_xy, rmse_theta=rmse_th)
        method = ("evo PoseTrajectory3D.align(correct_scale=False); APE translation_part / "
                  "rotation_angle_rad rmse; mse = rmse**2")
    else:
        r, t, _ = geometry.umeyama_alignment(X, Y, False)
        A = r @ X + t[:, None]
        mse_xy = float(np.mean(np.sum((A - Y) ** 2, axis=0)))
        ang = np.array([lie.so3_log_angle(lie.relative_so3(tr.quaternion_matrix(qr[k])[:3, :3],
                                                            r @ tr.quaternion_matrix(qe[k])[:3, :3]))
                        for k in pose_ids])
        mse_th = float(np.mean(ang * ang))
        out.update(mse_xy=mse_xy, mse_theta=mse_th, rmse_xy=math.sqrt(mse_xy), rmse_theta=math.sqrt(mse_th))
        method = ("evo geometry.umeyama_alignment(with_scale=False) on poses+landmarks; mse_xy numpy mean over "
                  "all vertices; angles lie_algebra.so3_log_angle(relative_so3(R_ref, R R_est)) over poses; "
                  "rmse = sqrt(mse)")
    r = np.asarray(r)
    det = float(np.linalg.det(r))
    flipped = bool(det < 0 or (dim == 2 and r[2, 2] < 0))
    out["flipped"] = flipped
    out["alignment"] = {"method": method, "R": r.tolist(), "t": np.asarray(t).tolist(), "det_R": det,
                        "vertices_used": len(ids) if has_lm else len(pose_ids)}
    return out, (X, Y, qe, qr, ids, pose_ids)


def np_alignment_check(dim, X, Y, qe, qr, ids, pose_ids, ref):
    """Independent closed-form alignment over all vertices (2D: SE(2) atan2; 3D: SVD, det=+1)."""
    mx, my = X.mean(axis=1), Y.mean(axis=1)
    A, B = X - mx[:, None], Y - my[:, None]
    if dim == 2:
        sxx = float(np.sum(A[0] * B[0] + A[1] * B[1]))
        sxy = float(np.sum(A[0] * B[1] - A[1] * B[0]))
        phi = math.atan2(sxy, sxx)
        R = Rz(phi)
    else:
        U, _, Vt = np.linalg.svd(A @ B.T)
        D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
        R = Vt.T @ D @ U.T
    t = my - R @ mx
    E = R @ X + t[:, None] - Y
    mse_xy = float(np.mean(np.sum(E * E, axis=0)))
    d2 = []
    for k in pose_ids:
        if dim == 2:
            th_e = 2 * math.atan2(qe[k][3], qe[k][0])
            th_r = ref["v"][k][2]
            d = wrap(th_e + phi - th_r)
        else:
            Re = quat_to_R([qe[k][1], qe[k][2], qe[k][3], qe[k][0]])
            Rr = quat_to_R([qr[k][1], qr[k][2], qr[k][3], qr[k][0]])
            q = R_to_quat(Rr.T @ R @ Re)
            d = 2 * math.atan2(math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2), q[3])
        d2.append(d * d)
    return mse_xy, float(np.mean(d2))


def rel(a, b):
    return abs(a - b) / abs(b) if b else abs(a - b)


# --------------------------------------------------------------------------- cases

def cases(datasets):
    D = lambda p: ("datasets:" + p, os.path.join(datasets, p))
    G = lambda p: ("golden:" + p, os.path.join(HERE, p))
    return [
        ("m3500_carlone", D("2d/m3500_carlone.g2o"), None, D("2d/m3500_groundtruth.g2o")),
        ("city10000", D("2d/city10000.g2o"), None, D("2d/city10000_groundtruth.g2o")),
        ("sphere2500", D("3d/sphere2500.g2o"), None, D("3d/sphere2500_groundtruth.g2o")),
        ("parking_garage", D("3d/parking_garage.g2o"), None, None),
        ("dlr_landmarks", D("2d/dlr_landmarks.g2o"), None, None),
        ("intel_g2o", D("2d/intel_g2o.g2o"), None, None),
        ("landmarks2d", G("landmarks2d_problem.g2o"), G("landmarks2d_estimate.g2o"), G("landmarks2d_truth.g2o")),
        ("landmarks2d_initial", G("landmarks2d_problem.g2o"), None, G("landmarks2d_truth.g2o")),
        ("landmarks2d_g2o_gn", G("landmarks2d_problem.g2o"), G("landmarks2d_g2o_gn.g2o"), G("landmarks2d_truth.g2o")),
        ("landmarks3d", G("landmarks3d_problem.g2o"), G("landmarks3d_estimate.g2o"), G("landmarks3d_truth.g2o")),
        ("landmarks3d_initial", G("landmarks3d_problem.g2o"), None, G("landmarks3d_truth.g2o")),
        ("landmarks3d_g2o_gn", G("landmarks3d_problem.g2o"), G("landmarks3d_g2o_gn.g2o"), G("landmarks3d_truth.g2o")),
    ]


def run_case(tmp, name, problem, estimate, truth):
    ppath = problem[1]
    with open(ppath) as f:
        raw = [l.rstrip("\n") for l in f]
    dim = 3 if any(l.startswith(("VERTEX_SE3", "EDGE_SE3")) for l in raw) else 2
    plines = normalised_lines(ppath) if dim == 3 else raw
    pg = parse(plines)
    rec = {"name": name, "dim": dim, "problem": problem[0],
           "estimate": (estimate or problem)[0], "truth": truth[0] if truth else None}

    def on_problem(vlines, tag):
        """g2o chi2 of the given VERTEX lines on the problem's edges (a temp file for g2o)."""
        path = os.path.join(tmp, "%s_%s.g2o" % (name, tag))
        write_lines(path, vlines + other_lines(plines))
        with open(path) as f:
            g = parse(f.read().splitlines())
        if sorted(g["v"]) != sorted(pg["v"]):
            raise SystemExit("%s: %s vertex ids differ from the problem's" % (name, tag))
        c, info = g2o_chi2(path, g)
        return c, info, g

    if estimate is None and dim == 2:
        chi2, ginfo = g2o_chi2(ppath, pg)  # the file itself, exactly as shipped
        eg = pg
    else:
        elines = plines if estimate is None else (normalised_lines(estimate[1]) if dim == 3
                                                  else open(estimate[1]).read().splitlines())
        chi2, ginfo, eg = on_problem(vertex_lines(elines), "estimate")
    rec["chi2"] = chi2
    checks = {"g2o": ginfo}
    checks["chi2_numpy"] = np_chi2(eg)
    checks["chi2_numpy_rel_diff"] = rel(checks["chi2_numpy"], chi2)
    if dim == 3:
        # for information: g2o on the quaternions as written (no normalisation)
        if estimate is None:
            rec["chi2_raw_quaternions"] = g2o_chi2(ppath, None)[0]
        else:
            p = os.path.join(tmp, name + "_raw.g2o")
            write_lines(p, vertex_lines(open(estimate[1]).read().splitlines()) + other_lines(raw))
            rec["chi2_raw_quaternions"] = g2o_chi2(p, None)[0]
    if truth:
        tlines = normalised_lines(truth[1]) if dim == 3 else open(truth[1]).read().splitlines()
        rec["chi2_truth"], tinfo, tg = on_problem(vertex_lines(tlines), "truth")
        checks["chi2_truth_numpy_rel_diff"] = rel(np_chi2(tg), rec["chi2_truth"])
        ev, arrays = evo_metrics(eg, tg, dim)
        rec.update({k: ev[k] for k in ("mse_xy", "mse_theta", "rmse_xy", "rmse_theta", "flipped")})
        mxy, mth = np_alignment_check(dim, *arrays, tg)
        checks["alignment_numpy"] = {"method": "closed-form SE(2) (atan2)" if dim == 2 else "SVD, det +1",
                                     "mse_xy": mxy, "mse_theta": mth,
                                     "mse_xy_rel_diff": rel(mxy, ev["mse_xy"]),
                                     "mse_theta_rel_diff": rel(mth, ev["mse_theta"])}
        rec["alignment"] = ev["alignment"]
    else:
        rec.update({"chi2_truth": None, "mse_xy": None, "mse_theta": None, "rmse_xy": None,
                    "rmse_theta": None, "flipped": None})
    rec["poses"] = sum(1 for t in pg["tag"].values() if t in POSE_TAGS)
    rec["landmarks"] = sum(1 for t in pg["tag"].values() if t in LANDMARK_TAGS)
    rec["edges"] = len(pg["e"])
    rec["edge_types"] = {t: sum(1 for e in pg["e"] if e[0] == t) for t in sorted({e[0] for e in pg["e"]})}
    rec["fixed_in_file"] = sorted(pg["fixed"])
    rec["quaternions_normalised"] = dim == 3
    rec["checks"] = checks
    return rec


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--datasets", required=True, help="the shared datasets folder")
    ap.add_argument("--out", required=True, help="JSON output (peers.json)")
    ap.add_argument("--keep-fixtures", action="store_true",
                    help="use the fixture files already in the golden folder instead of regenerating them")
    a = ap.parse_args(argv)

    if not a.keep_fixtures:
        make_fixtures(HERE)
    with tempfile.TemporaryDirectory(prefix="mapbench-golden-") as tmp:
        recs = []
        for name, problem, estimate, truth in cases(a.datasets):
            recs.append(run_case(tmp, name, problem, estimate, truth))
            print("%-22s chi2 %-24r mse_xy %r" % (name, recs[-1]["chi2"], recs[-1]["mse_xy"]), file=sys.stderr)
    ver = importlib.metadata.version
    doc = {
        "generated_by": shlex.join([sys.executable] + sys.argv),
        "tools": {"g2opy": ver("g2opy"), "evo": ver("evo"), "numpy": ver("numpy"),
                  "python": "%d.%d.%d" % sys.version_info[:3]},
        "conventions": {
            "paths": "datasets:<path under --datasets>, golden:<file in evaluator/tests/golden>",
            "chi2": "g2o SparseOptimizer.chi2() at the estimate's values over all problem edges "
                    "(all vertices un-fixed, initialize_optimization + compute_active_errors), no kernel; "
                    "written as math.fsum of g2o's per-edge chi2() terms, because g2o's own sum runs in "
                    "edge-set (pointer) order and its last bits vary between runs (checked to agree to 1e-12)",
            "quaternions": "3D: g2o is fed copies with every quaternion normalised, q/sqrt(qx^2+qy^2+qz^2+qw^2); "
                           "chi2_raw_quaternions = g2o on the quaternions as written",
            "mse": "rigid alignment (no scale) of estimate onto truth over all vertices; mse_xy over all "
                   "vertices, mse_theta over poses (2D wrapped angle, 3D geodesic angle)",
            "checks": "independent numpy recomputations and their relative differences",
        },
        "cases": recs,
    }
    with open(a.out, "w") as f:
        json.dump(doc, f, indent=1)
        f.write("\n")


if __name__ == "__main__":
    main()
