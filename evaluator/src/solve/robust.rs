//! Robust solvers, for problems with false loop closures: the Huber and
//! Cauchy M-estimators and dynamic covariance scaling (DCS, Agarwal et al.
//! 2013) by iteratively reweighted Levenberg-Marquardt, and graduated
//! non-convexity with the truncated-least-squares cost (GNC-TLS, Yang et al. 2020).
//!
//! Each edge's cost s = e^T Omega e goes through a kernel rho(s); every
//! linearisation weighs each edge's information by rho'(s) at the current
//! estimate (so the step of the weighted problem follows the robust cost's
//! gradient), and Levenberg-Marquardt accepts a step when the robust cost
//! falls (by more than 1e-3 of the fall the model predicts, as GTSAM's loop
//! with its robust noise models does). Odometry (edges
//! between consecutive poses) is trusted, as the robust back-ends in the
//! literature trust it: only loop closures and landmark edges are
//! down-weighted, which is also where false edges are. The kernel width c is a
//! Mahalanobis distance; with c2 = c^2:
//!
//! - Huber: rho = s up to c2, then 2 c sqrt(s) - c2 (weight c / sqrt(s));
//! - Cauchy: rho = c2 ln(1 + s / c2) (weight 1 / (1 + s / c2));
//! - DCS with Phi = c2: rho = s up to Phi, then Phi (3 s - Phi) / (Phi + s),
//!   whose weight is DCS's scale squared, (2 Phi / (Phi + s))^2;
//! - GNC-TLS: the truncated cost min(s, c2), reached through GNC's surrogate
//!   with mu growing by 1.4 from c2 / (2 s_max - c2) (s_max at the
//!   least-squares solution of every edge), each weight update followed by
//!   Levenberg-Marquardt to convergence at the weights from the initial
//!   estimate, until the weights are 0 or 1 (GTSAM's `GncOptimizer` follows
//!   the same schedule). The edges of weight 0 are left out of the normal
//!   equations' pattern for that solve: they add nothing, and their
//!   couplings of far-apart poses would only fill the factor in.
//!
//! The weight each edge ends with is reported (1 for odometry).
//!
//! Every robust method works in [`Chart::Lie`]: in the plane an edge's error
//! e is the SE(2) logarithm of g2o's relative pose error, and a step moves a
//! pose by X * Exp(d), as GTSAM's Pose2 factors do (in space the chart is
//! g2o's). The two errors agree near a fit and part where the false closures
//! are, and the kernels follow the error. In this chart the methods are
//! GTSAM's, and Huber, Cauchy and DCS also take GTSAM's Levenberg-Marquardt
//! loop ([`Damping::Tenfold`]), so they take its path: the robust cost after
//! each accepted step on M3500 at 10 % is GTSAM's to the digits printed
//! (Cauchy: 55287.2, 26641.5, 18323.6, ...), and on M3500 and Intel at 10 %
//! and 50 % false closures each classifies every edge as GTSAM's does
//! (BENCHMARKS.md section 13). Where these methods fail (Huber and Cauchy on
//! M3500) the path decides which edges they keep, and a baseline that is
//! the field's reference method step for step says more than one a little
//! better or worse by its own schedule. GNC-TLS keeps this loop's own
//! schedule (see `graduated`). The chi2 reported is still g2o's.

use super::{Chart, Damping, Linearize, Normal, Objective, Run, Stop, damped};
use crate::graph::Value;

/// The chi-square distribution's 0.99 quantile for 1 to 6 degrees of
/// freedom: the default kernel width squared per edge dimension.
const WIDTH2_DEFAULT: [f64; 6] = [6.635, 9.210, 11.345, 13.277, 15.086, 16.812];

/// GNC's growth of mu per weight update, and its weights' tolerance of 0 and 1 (GTSAM's defaults).
const MU_STEP: f64 = 1.4;
const WEIGHTS_TOLERANCE: f64 = 1e-4;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Kernel {
    Huber,
    Cauchy,
    Dcs,
    /// Truncated least squares, through GNC's surrogate.
    Tls,
}

impl Kernel {
    /// rho(s) and the weight rho'(s), for c2 = the width squared.
    fn rho(self, s: f64, c2: f64) -> (f64, f64) {
        match self {
            Kernel::Huber if s > c2 => {
                let (r, c) = (s.sqrt(), c2.sqrt());
                (2.0 * c * r - c2, c / r)
            }
            Kernel::Cauchy => (c2 * (s / c2).ln_1p(), 1.0 / (1.0 + s / c2)),
            Kernel::Dcs if s > c2 => (c2 * (3.0 * s - c2) / (c2 + s), (2.0 * c2 / (c2 + s)).powi(2)),
            Kernel::Tls => (s.min(c2), if s <= c2 { 1.0 } else { 0.0 }),
            Kernel::Huber | Kernel::Dcs => (s, 1.0),
        }
    }
}

/// Per edge (pose edges, then landmark edges): whether it is down-weighted, and its width squared.
struct Edges {
    kernel: Kernel,
    robust: Vec<bool>,
    c2: Vec<f64>,
}

impl Edges {
    fn new<S: Linearize<P, L>, const P: usize, const L: usize>(
        normal: &Normal<'_, S, P, L>,
        kernel: Kernel,
        width: Option<f64>,
    ) -> Self {
        let g = normal.g;
        let odometry = crate::chi2::odometry_mask(g);
        let robust: Vec<bool> = odometry.iter().map(|&o| !o).chain(g.landmark_edges.iter().map(|_| true)).collect();
        let c2 = |dof: usize| width.map_or(WIDTH2_DEFAULT[dof - 1], |w| w * w);
        let c2 = std::iter::repeat_n(c2(P), g.pose_edges.len())
            .chain(std::iter::repeat_n(c2(L), g.landmark_edges.len()))
            .collect();
        Edges { kernel, robust, c2 }
    }

    /// The robust cost of edge costs `s`.
    fn objective(&self, s: &[f64]) -> f64 {
        s.iter()
            .zip(&self.robust)
            .zip(&self.c2)
            .map(|((&s, &r), &c2)| if r { self.kernel.rho(s, c2).0 } else { s })
            .sum()
    }

    /// The IRLS weights at edge costs `s`.
    fn weights(&self, s: &[f64], out: &mut Vec<f64>) {
        out.clear();
        out.extend(
            s.iter()
                .zip(&self.robust)
                .zip(&self.c2)
                .map(|((&s, &r), &c2)| if r { self.kernel.rho(s, c2).1 } else { 1.0 }),
        );
    }
}

/// Solves with the robust method of `run.options.method` from `start`.
pub(super) fn solve<'g, S: Linearize<P, L>, const P: usize, const L: usize>(
    normal: &mut Normal<'g, S, P, L>,
    start: Vec<Value<S>>,
    mut run: Run<'g, S>,
) -> (Vec<Value<S>>, super::Report) {
    use super::Method;
    let kernel = match run.options.method {
        Method::Huber => Kernel::Huber,
        Method::Cauchy => Kernel::Cauchy,
        Method::Dcs => Kernel::Dcs,
        _ => Kernel::Tls,
    };
    normal.chart = Chart::Lie;
    let edges = Edges::new(normal, kernel, run.options.kernel_width);
    let mut iterations = 0;
    let (values, weights, stop) = if kernel == Kernel::Tls {
        graduated(normal, &edges, start, &mut run, &mut iterations)
    } else {
        let max = run.options.max_iterations;
        let mut objective = Reweighted { edges: &edges, costs: Vec::new() };
        let (values, stop) = damped(normal, start, &mut run, &mut objective, Damping::Tenfold, &mut iterations, max);
        normal.costs(&values, &mut objective.costs);
        let mut weights = Vec::new();
        edges.weights(&objective.costs, &mut weights);
        (values, weights, stop)
    };
    normal.scale.clear();
    let mut report = run.report(&values, iterations, stop);
    report.weights = Some(weights);
    (values, report)
}

/// The robust cost, each linearisation reweighted by the kernel's derivative
/// at the current estimate (iteratively reweighted least squares).
struct Reweighted<'e> {
    edges: &'e Edges,
    costs: Vec<f64>,
}

impl<S: Linearize<P, L>, const P: usize, const L: usize> Objective<S, P, L> for Reweighted<'_> {
    fn fill(&mut self, normal: &mut Normal<'_, S, P, L>, values: &[Value<S>]) {
        normal.costs(values, &mut self.costs);
        self.edges.weights(&self.costs, &mut normal.scale);
        normal.fill(values);
    }
    fn value(&mut self, normal: &Normal<'_, S, P, L>, values: &[Value<S>]) -> f64 {
        normal.costs(values, &mut self.costs);
        self.edges.objective(&self.costs)
    }
}

/// Least squares with the weights held (GNC's inner problem): sum of w e^T Omega e.
struct Weighted {
    costs: Vec<f64>,
}

impl Weighted {
    fn total(&self, scale: &[f64]) -> f64 {
        self.costs.iter().zip(scale).map(|(s, w)| s * w).sum()
    }
}

impl<S: Linearize<P, L>, const P: usize, const L: usize> Objective<S, P, L> for Weighted {
    fn fill(&mut self, normal: &mut Normal<'_, S, P, L>, values: &[Value<S>]) {
        normal.fill(values);
    }
    fn value(&mut self, normal: &Normal<'_, S, P, L>, values: &[Value<S>]) -> f64 {
        normal.costs(values, &mut self.costs);
        self.total(&normal.scale)
    }
}

/// GNC-TLS's weight of an edge of cost `s` at `mu` (Yang et al. 2020, eq. 14).
fn tls_weight(s: f64, c2: f64, mu: f64) -> f64 {
    if s >= (mu + 1.0) / mu * c2 {
        0.0
    } else if s <= mu / (mu + 1.0) * c2 {
        1.0
    } else {
        ((c2 * mu * (mu + 1.0) / s).sqrt() - mu).clamp(0.0, 1.0)
    }
}

/// Graduated non-convexity on the truncated-least-squares cost: the weights'
/// estimate and why it stopped.
fn graduated<S: Linearize<P, L>, const P: usize, const L: usize>(
    normal: &mut Normal<'_, S, P, L>,
    edges: &Edges,
    start: Vec<Value<S>>,
    run: &mut Run<'_, S>,
    iterations: &mut usize,
) -> (Vec<Value<S>>, Vec<f64>, Stop) {
    let mut objective = Weighted { costs: Vec::new() };
    // Least squares with every edge first: mu starts from its largest cost.
    normal.scale = vec![1.0; edges.robust.len()];
    let inner = run.options.max_iterations;
    // Nielsen's damping for GNC's solves, not GTSAM's (which the M-estimators
    // take): on M3500 with half as many random false closures as true ones,
    // GTSAM's schedule here ended keeping 2 false closures and rejecting 11 true
    // ones, 470 m^2 from the clean optimum (GTSAM's own GncOptimizer: 2 and 7,
    // 21.8 m^2); Nielsen's keeps 1 and rejects none (0.12 m^2).
    let damping = Damping::Nielsen;
    let (mut values, mut stop) = damped(normal, start.clone(), run, &mut objective, damping, iterations, inner);
    normal.costs(&values, &mut objective.costs);
    let largest = objective
        .costs
        .iter()
        .zip(&edges.robust)
        .zip(&edges.c2)
        .filter(|((_, r), _)| **r)
        .map(|((s, _), c2)| s / c2)
        .fold(0.0, f64::max);
    if 2.0 * largest <= 1.0 || !matches!(stop, Stop::Converged | Stop::MaxIterations) {
        // Every edge within its width: the least-squares solution is TLS's (or the solve failed).
        let weights = std::mem::take(&mut normal.scale);
        return (values, weights, stop);
    }
    let mut mu = 1.0 / (2.0 * largest - 1.0);
    let mut previous_cost = f64::INFINITY;
    let mut updates = 0;
    loop {
        if updates >= run.options.max_iterations {
            stop = Stop::MaxIterations;
            break;
        }
        if run.out_of_time() {
            stop = Stop::TimeLimit;
            break;
        }
        updates += 1;
        for (k, w) in normal.scale.iter_mut().enumerate() {
            if edges.robust[k] {
                *w = tls_weight(objective.costs[k], edges.c2[k], mu);
            }
        }
        if normal.leave_out_weightless().is_err() {
            stop = Stop::LinearSolveFailed;
            break;
        }
        // Each solve starts from the initial estimate, as GTSAM's GncOptimizer does: from
        // the last one (cheaper) it stayed in the basin least squares with every
        // edge had bent the map into (M3500 at half as many false closures as true:
        // precision 0.98 against 0.96, but neither reached the clean optimum there).
        let (next, why) = damped(normal, start.clone(), run, &mut objective, damping, iterations, inner);
        values = next;
        if !matches!(why, Stop::Converged | Stop::MaxIterations) {
            stop = why;
            break;
        }
        normal.costs(&values, &mut objective.costs);
        let cost = objective.total(&normal.scale);
        let binary = normal.scale.iter().all(|&w| w <= WEIGHTS_TOLERANCE || w >= 1.0 - WEIGHTS_TOLERANCE);
        let settled = (previous_cost - cost).abs() <= run.options.relative_tolerance * cost;
        previous_cost = cost;
        if binary || settled {
            stop = Stop::Converged;
            break;
        }
        mu *= MU_STEP;
    }
    (values, std::mem::take(&mut normal.scale), stop)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_weight_is_the_kernels_derivative() {
        for kernel in [Kernel::Huber, Kernel::Cauchy, Kernel::Dcs] {
            for s in [0.3, 2.0, 7.5, 40.0, 1e4] {
                let c2 = 3.0;
                let h = 1e-6 * s;
                let numeric = (kernel.rho(s + h, c2).0 - kernel.rho(s - h, c2).0) / (2.0 * h);
                let (_, w) = kernel.rho(s, c2);
                assert!((numeric - w).abs() < 1e-6, "{kernel:?} at {s}: {numeric} vs {w}");
                assert!((0.0..=1.0).contains(&w));
            }
            // Continuous at the width.
            let (below, above) = (kernel.rho(3.0 - 1e-9, 3.0).0, kernel.rho(3.0 + 1e-9, 3.0).0);
            assert!((below - above).abs() < 1e-6, "{kernel:?}");
        }
        // DCS's weight is its scale squared: min(1, 2 Phi / (Phi + chi2)).
        assert!((Kernel::Dcs.rho(5.0, 1.0).1 - (2.0f64 / 6.0).powi(2)).abs() < 1e-15);
    }

    #[test]
    fn tls_weights_become_zero_or_one_by_the_width_as_mu_grows() {
        let c2 = 10.0;
        // Small mu (the convex start): every edge keeps some weight, more the smaller its cost.
        assert!(tls_weight(100.0, c2, 1e-3) > 0.0);
        assert!(tls_weight(1.0, c2, 1e-3) > tls_weight(100.0, c2, 1e-3));
        // Large mu: 1 within the width, 0 beyond.
        assert_eq!(tls_weight(9.0, c2, 1e3), 1.0);
        assert_eq!(tls_weight(11.0, c2, 1e3), 0.0);
        assert_eq!(tls_weight(100.0, c2, 1e3), 0.0);
        // Within the width an edge only gains weight as mu grows.
        for s in [0.5, 5.0, 9.9] {
            let mut last = 0.0;
            for mu in [1e-4, 1e-2, 0.1, 1.0, 10.0, 100.0] {
                let w = tls_weight(s, c2, mu);
                assert!((0.0..=1.0).contains(&w) && w >= last, "{s} at {mu}: {w} after {last}");
                last = w;
            }
        }
    }
}
