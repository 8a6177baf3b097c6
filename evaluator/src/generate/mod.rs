//! Deterministic synthetic problems: the same configuration and seed give the
//! same graph (and so the same bytes once written).
//!
//! - [`manhattan`]: a 2D grid walk like M3500 (odometry and loop closures; the
//!   loop-closure density sets the average node degree).
//! - [`sphere`]: a 3D robot circling a sphere in rings like sphere2500
//!   (odometry and loop closures to the ring below).
//! - [`landmarks`]: 2D poses with point landmarks like Victoria Park
//!   (odometry and EDGE_SE2_XY observations within a sensor range).
//!
//! Noise: every edge's noise n is drawn from N(0, Omega^-1) of the
//! information matrix Omega that the edge declares (any symmetric positive
//! definite matrix, not only diagonal ones), in g2o's residual coordinates,
//! and the measurement is built so that the edge's g2o residual at the ground
//! truth is exactly n. So chi2 of the truth is a sum of chi2-distributed
//! terms, close to the number of measurement dimensions, and the measurements
//! are unbiased and Gaussian with the declared covariance (the assumption of
//! the chi2_min / chi2_truth = 1 - 2/d theory of overfitting).
//!
//! The problem's initial estimate composes the noisy odometry from the
//! truth's first pose; a landmark starts where its first observation puts it.
//!
//! The library does no I/O: the result is a [`Generated`] (problem and truth);
//! [`crate::formats::write_problem`] and [`crate::formats::write_estimate`]
//! turn it into g2o text.

mod landmarks;
mod manhattan;
pub mod outliers;
pub mod rng;
mod sphere;

#[cfg(test)]
mod tests;

use nalgebra::{Matrix2, Matrix3, Matrix6, Quaternion, SMatrix, SVector, Translation3, UnitQuaternion};
use serde::Serialize;

use crate::chi2::{chi2, edge_counts};
use crate::geometry::{Point2, Pose2, Pose3, pose2};
use crate::graph::{Estimate, Graph, LandmarkEdge, Planar, PoseEdge, PoseGraph, Space, Spatial, Value, Vertices};

#[cfg(feature = "solvers")]
pub mod robustness;

pub use landmarks::{LandmarksConfig, landmarks};
pub use manhattan::{LoopClosures, ManhattanConfig, manhattan};
pub use sphere::{SphereConfig, sphere};

/// The most poses a generator makes (a guard against typos that would exhaust memory).
pub const MAX_POSES: usize = 1_000_000;
/// The most edges a generator makes.
pub const MAX_EDGES: usize = 10_000_000;

/// A configuration that cannot give a problem, and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct GenerateError(pub String);

pub(crate) fn invalid(msg: impl Into<String>) -> GenerateError {
    GenerateError(msg.into())
}

/// A generated problem and its ground truth.
#[derive(Debug, Clone)]
pub struct Generated {
    /// Vertices with the initial estimate (dead reckoning), edges, and FIX if asked for.
    pub problem: PoseGraph,
    /// The ground truth: the same vertex ids, the true values.
    pub truth: Estimate,
    /// Sum over edges of n^T Omega n of the noise that was drawn: chi2 of the
    /// truth, up to rounding.
    pub noise_chi2: f64,
}

/// The one-line summary of a generated problem.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// 2 or 3.
    pub dim: u8,
    pub poses: usize,
    pub landmarks: usize,
    pub edges: usize,
    pub odometry_edges: usize,
    pub loop_closure_edges: usize,
    pub landmark_edges: usize,
    /// 2 * edges / vertices (landmarks count as vertices).
    pub avg_degree: f64,
    /// Measurement dimensions: the sum over edges of the residual's size
    /// (the expected value of chi2_truth).
    pub dimensions: usize,
    /// chi2 of the ground truth on the problem's edges.
    pub chi2_truth: f64,
    /// chi2 of the initial estimate.
    pub chi2_initial: f64,
}

fn summary_of<S: Space>(g: &Graph<S>, truth: &Vertices<S>) -> Summary {
    let counts = edge_counts(g);
    let poses = g.vertices.poses();
    let vertices = g.vertices.len();
    Summary {
        dim: S::DIM.as_number(),
        poses,
        landmarks: vertices - poses,
        edges: g.edge_count(),
        odometry_edges: counts.odometry,
        loop_closure_edges: counts.loop_closure,
        landmark_edges: counts.landmark,
        avg_degree: if vertices == 0 { 0.0 } else { 2.0 * g.edge_count() as f64 / vertices as f64 },
        dimensions: g.pose_edges.len() * S::POSE_DOF + g.landmark_edges.len() * S::POINT_DOF,
        chi2_truth: chi2(g, &truth.values).total,
        chi2_initial: chi2(g, &g.vertices.values).total,
    }
}

impl Generated {
    /// Counts, average degree, measurement dimensions, chi2 of the truth and of the initial estimate.
    pub fn summary(&self) -> Summary {
        match (&self.problem, &self.truth) {
            (PoseGraph::Planar(g), Estimate::Planar(t)) => summary_of(g, t),
            (PoseGraph::Spatial(g), Estimate::Spatial(t)) => summary_of(g, t),
            _ => unreachable!("a generator gives a truth of its problem's dimension"),
        }
    }
}

/// 1/sigma^2 rounded to 15 significant digits, so that sigma 0.1 declares 100
/// rather than 99.99999999999999 (the noise is drawn from the declared value
/// either way).
pub fn inverse_variance(sigma: f64) -> f64 {
    let v = 1.0 / (sigma * sigma);
    if !v.is_finite() || v == 0.0 {
        return v;
    }
    format!("{v:.14e}").parse().unwrap_or(v)
}

/// The diagonal information matrix of independent residual coordinates with
/// standard deviations `sigmas`.
pub fn diagonal_information<const N: usize>(sigmas: [f64; N]) -> SMatrix<f64, N, N> {
    SMatrix::from_diagonal(&SVector::from(sigmas.map(inverse_variance)))
}

/// EDGE_SE2 information: `sigma_xy` (metres) on x and y, `sigma_theta` (radians) on the angle.
pub fn se2_information(sigma_xy: f64, sigma_theta: f64) -> Matrix3<f64> {
    diagonal_information([sigma_xy, sigma_xy, sigma_theta])
}

/// EDGE_SE3:QUAT information: `sigma_xyz` (metres) on the translation and
/// `sigma_theta` (radians, the small rotation angle about each axis) on the
/// rotation. The residual's rotation part is the quaternion's (x, y, z),
/// about half the angle, so its information is 4 / sigma_theta^2.
pub fn se3_information(sigma_xyz: f64, sigma_theta: f64) -> Matrix6<f64> {
    let s = 0.5 * sigma_theta;
    diagonal_information([sigma_xyz, sigma_xyz, sigma_xyz, s, s, s])
}

/// EDGE_SE2_XY information: `sigma` (metres) on each coordinate.
pub fn point2_information(sigma: f64) -> Matrix2<f64> {
    diagonal_information([sigma, sigma])
}

/// A square matrix of f64 (an information matrix).
pub type Square<const N: usize> = SMatrix<f64, N, N>;

/// The symmetric matrix whose upper triangle, row by row (g2o's order), is
/// `upper`; `None` unless `upper` has N (N + 1) / 2 numbers.
pub fn symmetric_from_upper<const N: usize>(upper: &[f64]) -> Option<Square<N>> {
    if upper.len() != N * (N + 1) / 2 {
        return None;
    }
    let mut m = Square::<N>::zeros();
    let mut k = 0;
    for i in 0..N {
        for j in i..N {
            m[(i, j)] = upper[k];
            m[(j, i)] = upper[k];
            k += 1;
        }
    }
    Some(m)
}

/// A Gaussian noise model: the information matrix an edge declares and the
/// Cholesky factor of its covariance, to draw from N(0, Omega^-1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Noise<const N: usize> {
    pub information: SMatrix<f64, N, N>,
    /// Lower-triangular L with L L^T = Omega^-1.
    sqrt_covariance: SMatrix<f64, N, N>,
}

impl<const N: usize> Noise<N> {
    /// Checks that `information` is finite, symmetric and positive definite. `what` names it in errors.
    pub fn new(information: SMatrix<f64, N, N>, what: &str) -> Result<Self, GenerateError> {
        if information.iter().any(|v| !v.is_finite()) {
            return Err(invalid(format!("{what}: the information matrix has a non-finite entry (is a sigma zero?)")));
        }
        let scale = information.amax();
        if (information - information.transpose()).amax() > 1e-12 * scale {
            return Err(invalid(format!("{what}: the information matrix is not symmetric")));
        }
        let not_pd = || invalid(format!("{what}: the information matrix is not positive definite"));
        let chol = information.cholesky().ok_or_else(not_pd)?;
        let cov = chol.inverse();
        let cov = 0.5 * (cov + cov.transpose());
        if cov.iter().any(|v| !v.is_finite()) {
            return Err(not_pd());
        }
        let l = cov.cholesky().ok_or_else(not_pd)?.l();
        Ok(Noise { information, sqrt_covariance: l })
    }

    /// The covariance of one residual coordinate.
    pub fn variance(&self, k: usize) -> f64 {
        self.sqrt_covariance.row(k).norm_squared()
    }

    /// One draw n ~ N(0, Omega^-1).
    pub fn sample(&self, rng: &mut rng::SplitMix64) -> SVector<f64, N> {
        let g = SVector::<f64, N>::from_fn(|_, _| rng.normal());
        self.sqrt_covariance * g
    }

    /// n^T Omega n.
    pub fn chi2(&self, n: &SVector<f64, N>) -> f64 {
        n.dot(&(self.information * n))
    }
}

/// Checks a count against a limit.
pub(crate) fn check_poses(poses: usize, min: usize) -> Result<(), GenerateError> {
    if poses < min {
        return Err(invalid(format!("poses must be at least {min} (got {poses})")));
    }
    if poses > MAX_POSES {
        return Err(invalid(format!("poses must be at most {MAX_POSES} (got {poses})")));
    }
    Ok(())
}

pub(crate) fn check_edges(edges: usize) -> Result<(), GenerateError> {
    if edges > MAX_EDGES {
        return Err(invalid(format!("the problem would have more than {MAX_EDGES} edges; ask for fewer")));
    }
    Ok(())
}

pub(crate) fn check_probability(name: &str, p: f64) -> Result<(), GenerateError> {
    if !(0.0..=1.0).contains(&p) {
        return Err(invalid(format!("{name} must be a probability in [0, 1] (got {p})")));
    }
    Ok(())
}

pub(crate) fn check_positive(name: &str, v: f64) -> Result<(), GenerateError> {
    if !(v.is_finite() && v > 0.0) {
        return Err(invalid(format!("{name} must be a positive number (got {v})")));
    }
    Ok(())
}

/// A graph from parts: vertices with dense ids 0..n in order.
pub(crate) fn assemble<S: Space>(
    initial: Vec<Value<S>>,
    truth: Vec<Value<S>>,
    pose_edges: Vec<PoseEdge<S>>,
    pose_information: S::PoseInfo,
    landmark_edges: Vec<LandmarkEdge<S>>,
    fix_first: bool,
) -> (Graph<S>, Vertices<S>) {
    let ids: Vec<u64> = (0..initial.len() as u64).collect();
    let lines = vec![0u32; initial.len()];
    let truth = Vertices::from_columns(ids.clone(), truth, lines.clone());
    let vertices = Vertices::from_columns(ids, initial, lines);
    let graph = Graph {
        vertices,
        pose_edges,
        pose_informations: vec![pose_information],
        landmark_edges,
        fixed: if fix_first { vec![0] } else { Vec::new() },
        equivalences: Vec::new(),
        estimate_from_edges: false,
    };
    (graph, truth)
}

/// The largest standard deviation of the angle residual of a 2D pose edge:
/// the residual is wrapped to (-pi, pi], so a draw beyond pi is drawn again,
/// which must stay rare (here beyond 3 sigma).
const MAX_SIGMA_THETA_2D: f64 = 1.0;
/// The largest standard deviation of a quaternion-xyz residual coordinate of
/// a 3D pose edge (about half the angle): a draw must lie inside the unit
/// ball to be a rotation, so it must stay rare to fall outside.
const MAX_SIGMA_QUATERNION: f64 = 0.25;
/// Redraws before giving up (never reached within the limits above).
const MAX_REDRAWS: usize = 1000;

/// The noise of EDGE_SE2 edges, checked.
pub(crate) fn se2_noise(information: Matrix3<f64>, what: &str) -> Result<Noise<3>, GenerateError> {
    let noise = Noise::new(information, what)?;
    let s = noise.variance(2).sqrt();
    if s > MAX_SIGMA_THETA_2D {
        return Err(invalid(format!(
            "{what}: the angle's standard deviation is {s} rad; at most {MAX_SIGMA_THETA_2D} (the residual wraps at pi)"
        )));
    }
    Ok(noise)
}

/// The noise of EDGE_SE3:QUAT edges, checked.
pub(crate) fn se3_noise(information: Matrix6<f64>, what: &str) -> Result<Noise<6>, GenerateError> {
    let noise = Noise::new(information, what)?;
    for k in 3..6 {
        let s = noise.variance(k).sqrt();
        if s > MAX_SIGMA_QUATERNION {
            return Err(invalid(format!(
                "{what}: a rotation residual's standard deviation is {s} (quaternion x, y, z: about half the angle, \
                 so {} rad); at most {MAX_SIGMA_QUATERNION} ({} rad)",
                2.0 * s,
                2.0 * MAX_SIGMA_QUATERNION
            )));
        }
    }
    Ok(noise)
}

fn redraws_exhausted() -> GenerateError {
    invalid("the noise is too large: no admissible draw after many tries")
}

/// An EDGE_SE2 from `from` to `to` whose residual at the truth is exactly the drawn n:
/// Z = T_rel * v2t(n)^-1, so that t2v(Z^-1 T_rel) = n (|n_theta| < pi, so no wrap).
pub(crate) fn se2_edge(
    rng: &mut rng::SplitMix64,
    noise: &Noise<3>,
    (from, xi): (u32, &Pose2),
    (to, xj): (u32, &Pose2),
) -> Result<(PoseEdge<Planar>, f64), GenerateError> {
    for _ in 0..MAX_REDRAWS {
        let n = noise.sample(rng);
        if n[2].abs() >= std::f64::consts::PI {
            continue;
        }
        let t_rel = xi.inv_mul(xj);
        let measurement = t_rel * pose2(n[0], n[1], n[2]).inverse();
        // Every pose edge a generator draws has its noise's matrix: `assemble`'s one.
        let edge = PoseEdge { from, to, measurement, info: 0 };
        return Ok((edge, noise.chi2(&n)));
    }
    Err(redraws_exhausted())
}

/// An EDGE_SE3:QUAT from `from` to `to` whose residual at the truth is exactly the drawn n:
/// Z = T_rel * D^-1 with D = (n_t, q) and q the unit quaternion with xyz = n_r, w = sqrt(1 - |n_r|^2) > 0.
pub(crate) fn se3_edge(
    rng: &mut rng::SplitMix64,
    noise: &Noise<6>,
    (from, xi): (u32, &Pose3),
    (to, xj): (u32, &Pose3),
) -> Result<(PoseEdge<Spatial>, f64), GenerateError> {
    for _ in 0..MAX_REDRAWS {
        let n = noise.sample(rng);
        let r2 = n[3] * n[3] + n[4] * n[4] + n[5] * n[5];
        // Keep w well away from 0, where the quaternion's sign (and so the residual) would flip.
        if r2 >= 0.999 {
            continue;
        }
        let q = UnitQuaternion::new_unchecked(Quaternion::new((1.0 - r2).sqrt(), n[3], n[4], n[5]));
        let d = Pose3::from_parts(Translation3::new(n[0], n[1], n[2]), q);
        let measurement = xi.inv_mul(xj) * d.inverse();
        // Every pose edge a generator draws has its noise's matrix: `assemble`'s one.
        let edge = PoseEdge { from, to, measurement, info: 0 };
        return Ok((edge, noise.chi2(&n)));
    }
    Err(redraws_exhausted())
}

/// An EDGE_SE2_XY from pose `pose` to landmark `landmark` with residual exactly n at the truth:
/// e = X_i^-1 l - z = n, so z = X_i^-1 l - n.
pub(crate) fn point2_edge(
    rng: &mut rng::SplitMix64,
    noise: &Noise<2>,
    (pose, xi): (u32, &Pose2),
    (landmark, l): (u32, &Point2),
) -> (LandmarkEdge<Planar>, f64) {
    let n = noise.sample(rng);
    let local = xi.inverse_transform_vector(&(l - xi.translation.vector));
    let edge = LandmarkEdge {
        pose,
        landmark,
        measurement: local - n,
        information: noise.information,
        offset: Pose2::identity(),
    };
    (edge, noise.chi2(&n))
}
