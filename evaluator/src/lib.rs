//! mapbench's evaluator: a pure library (no I/O beyond the bytes it is
//! handed) that reads pose-graph problems and estimates, and computes the
//! scores of DESIGN.md section 3 (chi2 with g2o's residuals, rigid alignment,
//! MSE against a reference).

#![cfg_attr(test, allow(clippy::panic, clippy::unwrap_used))]

pub mod accuracy;
pub mod alignment;
#[cfg(feature = "solvers")]
pub mod baselines;
pub mod chi2;
pub mod error;
pub mod evaluation;
pub mod formats;
pub mod generate;
pub mod geometry;
pub mod graph;
pub mod online;
pub mod outliers;
#[cfg(feature = "solvers")]
pub mod precision;
#[cfg(feature = "solvers")]
pub mod solve;
#[cfg(feature = "solvers")]
pub mod studies;
pub mod timing;

pub use error::{EvalError, ParseError};
pub use evaluation::{
    Evaluation, EvaluationBase, Named, ProblemStats, check_estimate, evaluate, evaluate_prepared, prepare,
    problem_stats, solved, solved_clean,
};
pub use formats::{Format, read_estimate, read_estimate_of, read_problem};
pub use graph::{Dim, Estimate, PoseGraph};

/// The evaluator's version, stored with every evaluation so that a score can be traced to the code.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
