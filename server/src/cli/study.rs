//! `mapbench study`: the paper's experiments on generated problems, as tables.

use mapbench_evaluator::studies::{self, LocalMinimumStudy, OverfittingStudy};
use serde::Serialize;

use crate::cli::{Failure, json, print};

#[derive(Debug, clap::Subcommand)]
pub enum StudyCommand {
    /// chi2_min / chi2_truth against the average node degree, next to the prediction 1 - 2/d (the paper's Fig. 5).
    Overfitting {
        /// Graphs averaged per degree.
        #[arg(long, default_value_t = 15)]
        graphs: usize,
        /// Poses per graph.
        #[arg(long, default_value_t = 300)]
        poses: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Degrees to study (comma-separated); default 3, 4, 5, 6, 8, ..., 20.
        #[arg(long, value_delimiter = ',')]
        degrees: Option<Vec<f64>>,
        /// Print {"rows": [...]} instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Gauss-Seidel relaxation against Gauss-Newton on one grid world (the paper's Fig. 7).
    LocalMinimum {
        #[arg(long, default_value_t = LocalMinimumStudy::default().poses)]
        poses: usize,
        #[arg(long, default_value_t = LocalMinimumStudy::default().seed)]
        seed: u64,
        #[arg(long, default_value_t = LocalMinimumStudy::default().sigma_theta)]
        sigma_theta: f64,
        /// Gauss-Seidel sweeps.
        #[arg(long, default_value_t = LocalMinimumStudy::default().sweeps)]
        sweeps: usize,
        /// Print {"rows": [...]} instead of a table.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Serialize)]
struct Rows<T> {
    rows: Vec<T>,
}

pub fn run(cmd: StudyCommand) -> Result<(), Failure> {
    match cmd {
        StudyCommand::Overfitting { graphs, poses, seed, degrees, json: as_json } => {
            if graphs == 0 || poses < 10 {
                return Err(Failure::Input("--graphs must be at least 1 and --poses at least 10".into()));
            }
            let mut study = OverfittingStudy { graphs, poses, seed, ..OverfittingStudy::default() };
            if let Some(d) = degrees {
                if d.iter().any(|&x| !(x.is_finite() && x >= 2.0)) {
                    return Err(Failure::Input("--degrees must be numbers of at least 2".into()));
                }
                study.degrees = d;
            }
            let rows = studies::overfitting(&study).map_err(|e| Failure::Input(e.to_string()))?;
            if as_json {
                return print(&json(&Rows { rows })?);
            }
            let mut out = format!("{:>8} {:>8} {:>10} {:>8} {:>10}\n", "degree", "ratio", "std", "1-2/d", "(m-n)/m");
            for r in &rows {
                out.push_str(&format!(
                    "{:>8.3} {:>8.4} {:>10.4} {:>8.4} {:>10.4}\n",
                    r.avg_degree, r.ratio, r.ratio_std, r.theory, r.theory_exact
                ));
            }
            out.push_str(&format!(
                "ratio = chi2_min / chi2_truth, mean of {graphs} Manhattan graphs of {poses} poses per row\n"
            ));
            print(&out)
        }
        StudyCommand::LocalMinimum { poses, seed, sigma_theta, sweeps, json: as_json } => {
            if !(sigma_theta.is_finite() && sigma_theta > 0.0 && sigma_theta <= 1.0) {
                return Err(Failure::Input("--sigma-theta must be in (0, 1]".into()));
            }
            let study = LocalMinimumStudy { poses, seed, sigma_theta, sweeps, ..LocalMinimumStudy::default() };
            let rows = studies::local_minimum(&study).map_err(|e| Failure::Input(e.to_string()))?;
            if as_json {
                return print(&json(&Rows { rows })?);
            }
            let mut out = format!(
                "{:<16} {:>6} {:>10} {:>14} {:>12} {:>12}\n",
                "method", "iters", "converged", "chi2", "mse_xy", "mse_theta"
            );
            for r in &rows {
                out.push_str(&format!(
                    "{:<16} {:>6} {:>10} {:>14.4} {:>12.6} {:>12.6}\n",
                    match r.start {
                        studies::Start::Initial => r.method.name().to_owned(),
                        studies::Start::Truth => format!("{} (truth)", r.method.name()),
                        studies::Start::GaussSeidel => format!("{} (gs end)", r.method.name()),
                    },
                    r.iterations,
                    r.converged,
                    r.chi2,
                    r.mse_xy,
                    r.mse_theta
                ));
            }
            if let Some(r) = rows.first() {
                out.push_str(&format!("chi2 of the ground truth: {:.4}\n", r.chi2_truth));
            }
            out.push_str(
                "(truth): started from the ground truth, the optimum; (gs end): started where Gauss-Seidel stopped\n",
            );
            print(&out)
        }
    }
}
