//! Command-line interface. Exit codes: 0 success, 2 bad input (the message on
//! stderr is "FILE:LINE: reason"), 1 anything else.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use mapbench_evaluator::solve::{Method, Options, Report, reference_options};
use mapbench_evaluator::{
    EvalError, Evaluation, Format, Named, ParseError, ProblemStats, evaluate, formats, problem_stats, solve,
};

mod generate;
mod server;
mod study;
mod submit;

use crate::files;

#[derive(Debug, Parser)]
#[command(
    name = "mapbench",
    version,
    about = "Evaluation server and tools for map optimization (pose-graph SLAM back-ends)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print a problem's public numbers: dimension, vertices, edges, average degree, initial chi2.
    Info {
        /// The problem file (g2o, TORO or iSAM).
        file: PathBuf,
        /// The problem's format, when its tags do not tell (EDGE2/EDGE3-only files).
        #[arg(long)]
        format: Option<Format>,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Score an estimate on a problem (and against the ground truth): the same numbers the server stores.
    Score {
        /// The problem file: its edges define chi2.
        #[arg(long)]
        problem: PathBuf,
        /// The estimate (posterior) to score: vertex lines with the problem's ids; edge lines are ignored.
        #[arg(long)]
        estimate: PathBuf,
        /// The ground truth (vertex lines with the problem's ids).
        #[arg(long)]
        truth: Option<PathBuf>,
        /// The optimum (the best chi2 minimum known, e.g. from `mapbench solve`): adds the `*_optimum` scores.
        #[arg(long)]
        optimum: Option<PathBuf>,
        /// The problem's format, when its tags do not tell.
        #[arg(long)]
        format: Option<Format>,
        /// The problem's inlier set (`inliers.txt`: one line per edge, 1 true, 0 false, in the
        /// problem's edge order): adds chi2_inliers, chi2_inliers_ratio, mse_xy_clean, mse_theta_clean
        /// and the outlier_* keys (null without --weights).
        #[arg(long)]
        inliers: Option<PathBuf>,
        /// The method's weights (`<dataset>.weights.csv`: edge,weight per edge, weight in [0, 1]).
        #[arg(long, requires = "inliers")]
        weights: Option<PathBuf>,
        /// The clean optimum (the optimum of the true edges alone); computed when not given.
        #[arg(long, requires = "inliers")]
        clean_optimum: Option<PathBuf>,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Run a reference solver on a problem; prints the time and chi2.
    Solve(SolveArgs),
    /// Run one of the paper's experiments on generated problems.
    Study {
        #[command(subcommand)]
        cmd: study::StudyCommand,
    },
    /// Generate a synthetic problem and its ground truth (deterministic: the same seed gives the same bytes).
    Generate {
        #[command(subcommand)]
        cmd: generate::GenerateCommand,
    },
    /// Run the evaluation server (HTTP and an in-process worker); creates the default suites on the first start.
    Serve(server::ServeArgs),
    /// Run a worker process on the same database as a server.
    Worker(server::WorkerArgs),
    /// Manage datasets.
    Dataset {
        #[command(subcommand)]
        cmd: server::DatasetCommand,
    },
    /// Manage API tokens.
    Token {
        #[command(subcommand)]
        cmd: server::TokenCommand,
    },
    /// Manage suites: submission quotas.
    Suite {
        #[command(subcommand)]
        cmd: server::SuiteCommand,
    },
    /// Manage the admin role (admins hide, delete and re-run submissions).
    Admin {
        #[command(subcommand)]
        cmd: server::AdminCommand,
    },
    /// Submit a folder of posteriors to a server (with this machine's hardware and reference time); waits for the scores.
    Submit(submit::SubmitArgs),
    /// Fetch every problem of a suite from a server into a folder (with a manifest of their SHA-256s).
    Fetch(submit::fetch::FetchArgs),
    /// Back up the database (a consistent copy, taken while the server runs), the problems and the truth
    /// dir into one tar.gz with a manifest of SHA-256s.
    Backup(server::BackupArgs),
    /// Restore a backup into a data dir and a truth dir (empty ones, unless --force).
    Restore(server::RestoreArgs),
    /// Exit 0 when a server answers /readyz with 200 (a container's health check: no curl needed).
    Healthcheck(server::HealthcheckArgs),
    /// The sandbox's child process: serves runs of modules on stdin and stdout (started by the worker).
    #[command(hide = true)]
    SandboxProcess {
        /// The protocol the worker speaks (the two must be the same build's).
        #[arg(long)]
        protocol: u32,
    },
}

#[derive(Debug, clap::Args)]
struct SolveArgs {
    /// The problem file.
    problem: PathBuf,
    /// gn (Gauss-Newton), lm (Levenberg-Marquardt) or gauss-seidel, on the problem's
    /// chi2; or a robust method for problems with false loop closures, which
    /// down-weights loop closures and landmark edges: huber, cauchy, dcs or gnc-tls.
    #[arg(long, default_value = "gn", conflicts_with = "reference")]
    method: Method,
    /// A robust method's kernel width: the Mahalanobis distance at which it starts
    /// to down-weight an edge (default: the square root of the chi-square 0.99
    /// quantile for the edge's dimension; DCS's Phi is its square).
    #[arg(long)]
    kernel_width: Option<f64>,
    /// Write a robust method's weight per edge here, as `<dataset>.weights.csv`
    /// (edge,weight) for an archive.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Stop after this many iterations (default: 100 for gn and lm, 1000 for gauss-seidel; for huber,
    /// cauchy and dcs: accepted steps, as GTSAM counts them; for gnc-tls: the weight updates, and the
    /// factorisations of each update's solve).
    #[arg(long)]
    max_iters: Option<usize>,
    /// Stop after this many seconds of solver time.
    #[arg(long)]
    time_limit: Option<f64>,
    /// Write the posterior (vertex lines, full precision) here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// The problem's format, when its tags do not tell.
    #[arg(long)]
    format: Option<Format>,
    /// Print one JSON object instead of a summary.
    #[arg(long)]
    json: bool,
    /// Run the fixed reference configuration that submitters time on their own
    /// machines, and print the seconds to report.
    #[arg(long)]
    reference: bool,
    /// Solve this many times from the same start, in this process, and report
    /// the run of the median solver time (the result is the same each time).
    /// The first solve in a process also pays for its fresh memory; the peers'
    /// scripts time repeated runs in one process the same way.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=1000))]
    repeat: u32,
}

/// A failure, sorted by whose fault it is.
#[derive(Debug)]
pub enum Failure {
    Input(String),
    Internal(String),
}

impl From<ParseError> for Failure {
    fn from(e: ParseError) -> Self {
        Failure::Input(e.to_string())
    }
}

impl From<EvalError> for Failure {
    fn from(e: EvalError) -> Self {
        Failure::Input(e.to_string())
    }
}

pub fn run() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Info { file, format, json } => info(file, format, json),
        Command::Score { problem, estimate, truth, optimum, format, inliers, weights, clean_optimum, json } => {
            let outliers = inliers.map(|inliers| OutlierFiles { inliers, weights, clean_optimum });
            score(problem, estimate, [truth, optimum], format, outliers, json)
        }
        Command::Solve(args) => solve(args),
        Command::Study { cmd } => study::run(cmd),
        Command::Generate { cmd } => generate::run(cmd),
        Command::Serve(args) => server::serve(args),
        Command::Worker(args) => server::worker(args),
        Command::Dataset { cmd } => server::dataset(cmd),
        Command::Token { cmd } => server::token(cmd),
        Command::Admin { cmd } => server::admin(cmd),
        Command::Suite { cmd } => server::suite(cmd),
        Command::Submit(args) => submit::submit(args),
        Command::Fetch(args) => submit::fetch::fetch(args),
        Command::Backup(args) => server::backup(args),
        Command::Restore(args) => server::restore(args),
        Command::Healthcheck(args) => server::healthcheck(args),
        Command::SandboxProcess { protocol } => crate::sandbox::process::serve(protocol).map_err(Failure::Internal),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Input(msg)) => {
            eprintln!("{msg}");
            ExitCode::from(2)
        }
        Err(Failure::Internal(msg)) => {
            eprintln!("mapbench: {msg}");
            ExitCode::from(1)
        }
    }
}

pub(crate) fn print(text: &str) -> Result<(), Failure> {
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())
        .and_then(|_| out.flush())
        .map_err(|e| Failure::Internal(format!("writing output: {e}")))
}

pub(crate) fn json<T: serde::Serialize>(value: &T) -> Result<String, Failure> {
    serde_json::to_string_pretty(value).map(|s| s + "\n").map_err(|e| Failure::Internal(e.to_string()))
}

fn info(file: PathBuf, format: Option<Format>, as_json: bool) -> Result<(), Failure> {
    let problem = files::read_problem(&file, format)?;
    let stats = problem_stats(&problem);
    let text = if as_json { json(&stats)? } else { stats_table(&stats) };
    print(&text)
}

/// `mapbench score`'s files of an outlier dataset.
struct OutlierFiles {
    inliers: PathBuf,
    weights: Option<PathBuf>,
    clean_optimum: Option<PathBuf>,
}

fn read_bytes(path: &std::path::Path) -> Result<Vec<u8>, Failure> {
    std::fs::read(path).map_err(|e| Failure::Input(format!("{}: cannot read: {e}", path.display())))
}

/// The outlier scores of `estimate`: against the given clean optimum, or one
/// solved here as the server does (Gauss-Newton and Levenberg-Marquardt on
/// the true edges, from the initial estimate and from the truth).
fn outlier_scores(
    problem: &mapbench_evaluator::PoseGraph,
    estimate: Named<'_>,
    truth: Option<&mapbench_evaluator::Estimate>,
    files: &OutlierFiles,
) -> Result<mapbench_evaluator::outliers::OutlierScores, Failure> {
    use mapbench_evaluator::outliers::{edge_count, read_inliers, read_weights};
    let edges = edge_count(problem);
    let name = |p: &PathBuf| p.display().to_string();
    let inliers = read_inliers(&name(&files.inliers), &read_bytes(&files.inliers)?, edges)?;
    let weights = match &files.weights {
        Some(p) => Some(read_weights(&name(p), &read_bytes(p)?, edges)?),
        None => None,
    };
    let clean_optimum = match &files.clean_optimum {
        Some(p) => files::read_estimate(p, None)?,
        None => crate::scoring::clean_optimum(problem, &inliers, truth, None)
            .ok_or_else(|| Failure::Input("the true edges have no optimum with a finite chi2".into()))?,
    };
    let reference = Named { name: "clean optimum", estimate: &clean_optimum };
    Ok(mapbench_evaluator::outliers::outlier_scores(problem, estimate, &inliers, Some(reference), weights.as_deref())?)
}

fn score(
    problem: PathBuf,
    estimate: PathBuf,
    references: [Option<PathBuf>; 2],
    format: Option<Format>,
    outliers: Option<OutlierFiles>,
    as_json: bool,
) -> Result<(), Failure> {
    let problem_graph = files::read_problem(&problem, format)?;
    let estimate_name = estimate.display().to_string();
    let estimate = files::read_estimate(&estimate, None)?;
    let [truth, optimum] = references.map(|path| {
        path.map(|p| Ok::<_, ParseError>((p.display().to_string(), files::read_estimate(&p, None)?))).transpose()
    });
    let (truth, optimum) = (truth?, optimum?);
    fn named(r: &Option<(String, mapbench_evaluator::Estimate)>) -> Option<Named<'_>> {
        r.as_ref().map(|(name, estimate)| Named { name: name.as_str(), estimate })
    }
    let evaluation =
        evaluate(&problem_graph, Named { name: &estimate_name, estimate: &estimate }, named(&truth), named(&optimum))?;
    // The keys the server stores, precision's among them.
    let few = crate::scoring::few_digits(&problem_graph, &estimate);
    let posterior = Named { name: &estimate_name, estimate: &estimate };
    let outlier = match &outliers {
        Some(files) => Some(outlier_scores(&problem_graph, posterior, truth.as_ref().map(|t| &t.1), files)?),
        None => None,
    };
    let text = if as_json {
        let mut value = crate::scoring::scores_json(&evaluation, few);
        if let Some(o) = &outlier {
            crate::scoring::add_outlier_scores(&mut value, o);
        }
        json(&value)?
    } else {
        let mut table = evaluation_table(&evaluation, few);
        if let Some(o) = &outlier {
            outlier_table(&mut table, o);
        }
        table
    };
    print(&text)
}

fn row(out: &mut String, key: &str, value: impl std::fmt::Display) {
    out.push_str(&format!("{key:<22} {value}\n"));
}

fn stats_table(s: &ProblemStats) -> String {
    let mut out = String::new();
    row(&mut out, "dimension", format!("{}D", s.dim));
    row(&mut out, "poses", s.poses);
    row(&mut out, "landmarks", s.landmarks);
    row(&mut out, "vertices", s.vertices);
    row(&mut out, "edges", s.edges);
    row(&mut out, "  odometry", s.odometry_edges);
    row(&mut out, "  loop closures", s.loop_closure_edges);
    row(&mut out, "  landmark", s.landmark_edges);
    row(&mut out, "average node degree", format!("{:.4}", s.avg_degree));
    row(&mut out, "chi2 initial", format!("{:.6}", s.chi2_initial));
    if s.fixed > 0 {
        row(&mut out, "fixed vertices", s.fixed);
    }
    if s.equivalences > 0 {
        row(&mut out, "EQUIV pairs", s.equivalences);
    }
    if s.non_positive_definite_information > 0 {
        row(
            &mut out,
            "not positive definite",
            format!("{} edges' information matrices (chi2 may have no minimum)", s.non_positive_definite_information),
        );
    }
    if s.initial_from_edges {
        row(&mut out, "initial estimate", "composed from the edges (no vertex lines)");
    }
    out
}

fn outlier_table(out: &mut String, o: &mapbench_evaluator::outliers::OutlierScores) {
    let or_none = |v: Option<f64>, digits: usize| v.map_or_else(|| "-".to_owned(), |v| format!("{v:.digits$}"));
    out.push('\n');
    row(out, "chi2 inliers", format!("{:.6}", o.chi2_inliers));
    row(out, "chi2 inliers / clean", or_none(o.chi2_inliers_ratio, 6));
    row(out, "MSE xy vs clean", or_none(o.mse_xy_clean, 9));
    row(out, "MSE theta vs clean", or_none(o.mse_theta_clean, 9));
    let c = &o.classification;
    row(out, "outlier precision", or_none(c.outlier_precision, 6));
    row(out, "outlier recall", or_none(c.outlier_recall, 6));
    row(out, "outlier F1", or_none(c.outlier_f1, 6));
    row(out, "outlier AP", or_none(c.outlier_ap, 6));
}

fn evaluation_table(e: &Evaluation, few: Option<crate::scoring::FewDigits>) -> String {
    let mut out = stats_table(&e.problem);
    out.push('\n');
    row(&mut out, "chi2", format!("{:.6}", e.chi2.total));
    row(&mut out, "  odometry", format!("{:.6}", e.chi2.odometry));
    row(&mut out, "  loop closures", format!("{:.6}", e.chi2.loop_closure));
    row(&mut out, "  landmark", format!("{:.6}", e.chi2.landmark));
    if let Some(t) = &e.truth {
        let a = &t.accuracy;
        row(&mut out, "chi2 truth", format!("{:.6}", t.chi2_reference));
        row(&mut out, "chi2 / chi2 truth", format!("{:.6}", t.chi2_ratio));
        row(&mut out, "MSE xy (m^2)", format!("{:.9}", a.mse_xy));
        row(&mut out, "RMSE xy (m)", format!("{:.9}", a.rmse_xy));
        row(&mut out, "MSE theta (rad^2)", format!("{:.9}", a.mse_theta));
        row(&mut out, "RMSE theta (rad)", format!("{:.9}", a.rmse_theta));
        row(&mut out, "max error xy (m)", format!("{:.6} (vertex {})", a.max_error_xy, a.max_error_xy_id));
        row(&mut out, "max error theta (rad)", format!("{:.6} (pose {})", a.max_error_theta, a.max_error_theta_id));
    }
    if let Some(o) = &e.optimum {
        let a = &o.accuracy;
        row(&mut out, "chi2 optimum", format!("{:.6}", o.chi2_reference));
        row(&mut out, "chi2 / chi2 optimum", format!("{:.6}", o.chi2_ratio));
        row(&mut out, "MSE xy vs optimum", format!("{:.9}", a.mse_xy));
        row(&mut out, "MSE theta vs optimum", format!("{:.9}", a.mse_theta));
    }
    if let Some(f) = few {
        row(&mut out, "significant digits", format!("{} (few: chi2 suffers from the rounding)", f.significant_digits));
        row(&mut out, "chi2 full precision", format!("{:.6} (likely, the same map unrounded)", f.chi2_full_precision));
    }
    row(&mut out, "evaluator version", e.evaluator_version);
    out
}

fn solve(args: SolveArgs) -> Result<(), Failure> {
    let problem = files::read_problem(&args.problem, args.format)?;
    let mut options = if args.reference { reference_options() } else { Options::new(args.method) };
    if let Some(n) = args.max_iters {
        options.max_iterations = n;
    }
    if let Some(t) = args.time_limit {
        if !(t.is_finite() && t > 0.0) {
            return Err(Failure::Input(format!("--time-limit must be a positive number of seconds, not {t}")));
        }
        options.time_limit = Some(std::time::Duration::from_secs_f64(t));
    }
    if let Some(w) = args.kernel_width {
        if !options.method.is_robust() {
            return Err(Failure::Input(format!(
                "--kernel-width is for the robust methods (huber, cauchy, dcs, gnc-tls), not {}",
                options.method.name()
            )));
        }
        if !(w.is_finite() && w > 0.0) {
            return Err(Failure::Input(format!("--kernel-width must be a positive number, not {w}")));
        }
        options.kernel_width = Some(w);
    }
    if args.weights.is_some() && !options.method.is_robust() {
        return Err(Failure::Input(format!(
            "--weights is for the robust methods (huber, cauchy, dcs, gnc-tls): {} weighs every edge 1",
            options.method.name()
        )));
    }
    let mut solution = solve::solve(&problem, &options);
    if args.repeat > 1 {
        // The solvers are deterministic: every run ends at the same estimate, so
        // only the first is kept, with the report (times) of the median run.
        let mut reports = vec![solution.report];
        reports.extend((1..args.repeat).map(|_| solve::solve(&problem, &options).report));
        reports.sort_by(|a, b| a.seconds.total_cmp(&b.seconds));
        solution.report = reports.swap_remove(reports.len() / 2);
    }
    // Report the chi2 of the posterior as written: the file holds each angle and
    // quaternion as text, and reading it back can move a value by an ulp, so this
    // is the number `mapbench score` gives for the file, to the last digit.
    let written = formats::write_estimate(&solution.estimate);
    let reread = formats::read_estimate("posterior", written.as_bytes(), Some(Format::G2o))
        .map_err(|e| Failure::Internal(format!("reading back the posterior: {e}")))?;
    solution.report.chi2 = evaluate(&problem, Named { name: "posterior", estimate: &reread }, None, None)
        .map_err(|e| Failure::Internal(format!("scoring the posterior: {e}")))?
        .chi2
        .total;
    if let Some(out) = &args.out {
        std::fs::write(out, written).map_err(|e| Failure::Internal(format!("writing {}: {e}", out.display())))?;
    }
    if let (Some(path), Some(weights)) = (&args.weights, &solution.report.weights) {
        std::fs::write(path, mapbench_evaluator::outliers::write_weights(weights))
            .map_err(|e| Failure::Internal(format!("writing {}: {e}", path.display())))?;
    }
    let report = &solution.report;
    let text = if args.json {
        json(report)?
    } else if args.reference {
        format!(
            "reference seconds: {:.6}\n(the reference solver, {} for at most {} iterations, on {}; report this number as reference_seconds)\n",
            report.seconds,
            report.method.name(),
            options.max_iterations,
            args.problem.display()
        )
    } else {
        report_table(report)
    };
    print(&text)
}

fn report_table(r: &Report) -> String {
    let mut out = String::new();
    row(&mut out, "method", r.method.name());
    row(&mut out, "iterations", r.iterations);
    row(&mut out, "chi2 initial", format!("{:.6}", r.chi2_initial));
    row(&mut out, "chi2", format!("{:.6}", r.chi2));
    row(&mut out, "seconds", format!("{:.6}", r.seconds));
    row(&mut out, "stop", format!("{:?}", r.stop));
    if let Some(w) = &r.weights {
        let rejected = w.iter().filter(|&&w| w < mapbench_evaluator::outliers::REJECTED_BELOW).count();
        row(&mut out, "edges rejected", format!("{rejected} of {} (weight below 0.5)", w.len()));
    }
    out
}
