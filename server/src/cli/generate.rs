//! `mapbench generate`: deterministic synthetic problems (the same seed and
//! flags give the same bytes). Writes the problem (initial estimate, edges,
//! FIX if asked) and the ground truth (vertices only) as g2o at full
//! precision, and prints a one-line JSON summary (to stderr, or to stdout
//! with `--json`).

use std::io::Write;
use std::path::{Path, PathBuf};

use clap::{Args, Subcommand};
use mapbench_evaluator::formats::{write_estimate, write_problem};
use mapbench_evaluator::generate::{
    self, Generated, LandmarksConfig, LoopClosures, ManhattanConfig, SphereConfig, Summary,
};
use serde::Serialize;

use crate::cli::Failure;

#[derive(Debug, Subcommand)]
pub enum GenerateCommand {
    /// 2D grid walk like M3500: odometry and loop closures to earlier poses nearby.
    Manhattan(ManhattanArgs),
    /// 3D robot circling a sphere in rings like sphere2500: odometry and loop closures to the ring below.
    Sphere(SphereArgs),
    /// 2D poses with point landmarks like Victoria Park: odometry and EDGE_SE2_XY observations within range.
    Landmarks(LandmarksArgs),
    /// False loop closures added to a problem (2D or 3D, any format the readers take): DIR/problem.g2o
    /// with them mixed in, DIR/inliers.txt (the answer: one line per edge, 1 true, 0 false) and
    /// DIR/truth.g2o when --truth is given.
    Outliers(OutliersArgs),
    /// The robustness suite: noise levels x problems of a few hundred poses, each with its truth and
    /// reference optimum, and an index.json describing them.
    Robustness(RobustnessArgs),
}

#[derive(Debug, Args)]
pub struct RobustnessArgs {
    /// The folder to write the suite into (created; files in it are overwritten).
    #[arg(long, value_name = "DIR")]
    out_dir: PathBuf,
    /// Number of noise levels; level k has rotation noise k * --sigma-theta-step.
    #[arg(long, default_value_t = 10)]
    levels: usize,
    /// Problems per level.
    #[arg(long, default_value_t = 100)]
    per_level: usize,
    /// Poses per problem.
    #[arg(long, default_value_t = 300)]
    poses: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Translation noise of every edge, metres.
    #[arg(long, default_value_t = 0.1, allow_negative_numbers = true)]
    sigma_xy: f64,
    /// Rotation noise of level 1, radians.
    #[arg(long, default_value_t = 0.01, allow_negative_numbers = true)]
    sigma_theta_step: f64,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(Debug, Args)]
pub struct OutliersArgs {
    /// The problem to corrupt.
    problem: PathBuf,
    /// Its ground truth (vertex lines with the problem's ids), copied to DIR/truth.g2o.
    #[arg(long)]
    truth: Option<PathBuf>,
    /// The problem's format, when its tags do not tell.
    #[arg(long)]
    format: Option<mapbench_evaluator::Format>,
    /// False closures over the problem's true loop closures (0.1: one false for ten true).
    #[arg(long, allow_negative_numbers = true)]
    ratio: f64,
    /// random (two poses drawn uniformly), local (at most 30 poses apart) or group (--group-size
    /// mutually consistent closures between the same two places).
    #[arg(long, value_parser = ["random", "local", "group"])]
    kind: String,
    /// Closures per group (--kind group).
    #[arg(long, default_value_t = 10)]
    group_size: usize,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The folder to write into (created; its problem.g2o, inliers.txt and truth.g2o are overwritten).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Print the summary to stdout instead of stderr.
    #[arg(long)]
    json: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// What `mapbench generate outliers` made.
#[derive(Serialize)]
struct OutliersReport {
    generator: &'static str,
    kind: &'static str,
    ratio: f64,
    seed: u64,
    true_loop_closures: usize,
    false_loop_closures: usize,
    edges: usize,
    problem: String,
    inliers: String,
    truth: Option<String>,
}

/// A progress bar shows from this many false closures on.
const OUTLIERS_BAR_FROM: usize = 20_000;

fn outliers(a: &OutliersArgs) -> Result<(), Failure> {
    use mapbench_evaluator::generate::outliers::{Corruption, Kind, corrupt};
    use mapbench_evaluator::{Named, check_estimate, outliers::write_inliers};
    let kind =
        Kind::parse(&a.kind).ok_or_else(|| Failure::Input(format!("--kind {}: not random, local or group", a.kind)))?;
    let problem = crate::files::read_problem(&a.problem, a.format)?;
    let truth = match &a.truth {
        Some(p) => {
            let t = crate::files::read_estimate(p, None)?;
            let name = p.display().to_string();
            check_estimate(&problem, Named { name: &name, estimate: &t }).map_err(|e| Failure::Input(e.to_string()))?;
            Some(t)
        }
        None => None,
    };
    let c = Corruption { ratio: a.ratio, kind, group_size: a.group_size, seed: a.seed };
    let wanted = (a.ratio.max(0.0) * mapbench_evaluator::problem_stats(&problem).loop_closure_edges as f64) as u64;
    let bar = if a.quiet || (wanted as usize) < OUTLIERS_BAR_FROM {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(wanted)
    };
    let out = corrupt(&problem, &c, &mut |n| bar.set_position(n as u64)).map_err(generate_error)?;
    bar.finish_and_clear();
    std::fs::create_dir_all(&a.out)
        .map_err(|e| Failure::Input(format!("{}: cannot create the folder: {e}", a.out.display())))?;
    let (problem_path, inliers_path, truth_path) =
        (a.out.join("problem.g2o"), a.out.join("inliers.txt"), a.out.join("truth.g2o"));
    write(&problem_path, &write_problem(&out.problem))?;
    write(&inliers_path, &write_inliers(&out.inliers))?;
    if let Some(t) = &truth {
        write(&truth_path, &write_estimate(t))?;
    }
    let report = OutliersReport {
        generator: "outliers",
        kind: kind.name(),
        ratio: a.ratio,
        seed: a.seed,
        true_loop_closures: out.true_closures,
        false_loop_closures: out.added,
        edges: out.inliers.len(),
        problem: problem_path.display().to_string(),
        inliers: inliers_path.display().to_string(),
        truth: truth.as_ref().map(|_| truth_path.display().to_string()),
    };
    print_summary(&report, a.json)
}

#[derive(Serialize)]
struct RobustnessIndex<'a> {
    suite: &'static str,
    generator: &'static str,
    seed: u64,
    levels: usize,
    per_level: usize,
    poses: usize,
    sigma_xy: f64,
    sigma_theta_step: f64,
    /// How "solved" is decided against these optima.
    solved: &'static str,
    problems: &'a [generate::robustness::RobustnessEntry],
}

/// chi2 of the problem's initial estimate and of two estimates, all as written in text.
fn chi2_of_texts(problem: &str, estimates: [&str; 2]) -> Result<[f64; 3], Failure> {
    use mapbench_evaluator::{Format, Named, evaluate, problem_stats, read_estimate, read_problem};
    let internal = |e: mapbench_evaluator::ParseError| Failure::Internal(format!("reading back a written file: {e}"));
    let problem = read_problem("problem", problem.as_bytes(), Some(Format::G2o)).map_err(internal)?;
    let mut out = [problem_stats(&problem).chi2_initial, 0.0, 0.0];
    for (slot, text) in out[1..].iter_mut().zip(estimates) {
        let estimate = read_estimate("estimate", text.as_bytes(), Some(Format::G2o)).map_err(internal)?;
        *slot = evaluate(&problem, Named { name: "estimate", estimate: &estimate }, None, None)
            .map_err(|e| Failure::Internal(format!("scoring a written file: {e}")))?
            .chi2
            .total;
    }
    Ok(out)
}

fn robustness(a: &RobustnessArgs) -> Result<(), Failure> {
    use generate::robustness::{RobustnessConfig, problem_name, robustness_problem};
    let config = RobustnessConfig {
        levels: a.levels,
        per_level: a.per_level,
        poses: a.poses,
        seed: a.seed,
        sigma_xy: sigma("--sigma-xy", a.sigma_xy)?,
        sigma_theta_step: sigma("--sigma-theta-step", a.sigma_theta_step)?,
    };
    config.check().map_err(generate_error)?;
    let total = (config.levels * config.per_level) as u64;
    let bar = if a.quiet { indicatif::ProgressBar::hidden() } else { indicatif::ProgressBar::new(total) };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} problems, {elapsed} ({eta} left) {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut entries = Vec::with_capacity(total as usize);
    for level in 1..=config.levels {
        let dir = a.out_dir.join(format!("level{level:02}"));
        std::fs::create_dir_all(&dir).map_err(|e| Failure::Input(format!("{}: cannot create: {e}", dir.display())))?;
        bar.set_message(format!("level {level}, sigma_theta {:.3}", config.sigma_theta(level)));
        for index in 0..config.per_level {
            let p = robustness_problem(&config, level, index).map_err(generate_error)?;
            let name = problem_name(level, index);
            let mut entry = p.entry(&config, &name);
            let (problem, truth, optimum) =
                (write_problem(&p.generated.problem), write_estimate(&p.generated.truth), write_estimate(&p.optimum));
            // The index holds the numbers of the files as written (reading text back can move a value
            // by an ulp), so that `mapbench score` on the files reproduces them to the last digit.
            [entry.chi2_initial, entry.chi2_truth, entry.chi2_optimum] = chi2_of_texts(&problem, [&truth, &optimum])?;
            write(&a.out_dir.join(&entry.problem), &problem)?;
            write(&a.out_dir.join(&entry.truth), &truth)?;
            write(&a.out_dir.join(&entry.optimum), &optimum)?;
            entries.push(entry);
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    let index = RobustnessIndex {
        suite: "robustness-2d",
        generator: "manhattan",
        seed: config.seed,
        levels: config.levels,
        per_level: config.per_level,
        poses: config.poses,
        sigma_xy: config.sigma_xy,
        sigma_theta_step: config.sigma_theta_step,
        solved: "chi2 <= (1 + eps) * chi2_optimum, eps 0.01 unless the suite says otherwise",
        problems: &entries,
    };
    let text = serde_json::to_string_pretty(&index).map_err(|e| Failure::Internal(format!("index: {e}")))?;
    write(&a.out_dir.join("index.json"), &(text + "\n"))?;
    let line = format!(
        "{{\"suite\":\"{}\",\"problems\":{},\"index\":\"{}\"}}",
        index.suite,
        entries.len(),
        a.out_dir.join("index.json").display()
    );
    writeln!(std::io::stdout().lock(), "{line}").map_err(|e| Failure::Internal(format!("writing the summary: {e}")))
}

/// Flags every generator takes.
#[derive(Debug, Args)]
pub struct CommonArgs {
    /// Seed of the random numbers.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Where to write the problem (g2o: initial estimate and edges).
    #[arg(long, value_name = "FILE")]
    out_problem: PathBuf,
    /// Where to write the ground truth (g2o vertex lines).
    #[arg(long, value_name = "FILE")]
    out_truth: PathBuf,
    /// Hold the first pose fixed (a FIX line in the problem).
    #[arg(long)]
    fix_first: bool,
    /// Print the summary to stdout (it goes to stderr otherwise).
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
pub struct ManhattanArgs {
    /// Number of poses.
    #[arg(long, default_value_t = 3500)]
    poses: usize,
    /// Standard deviation of the x and y residuals of every edge, metres.
    #[arg(long, default_value_t = 0.1, allow_negative_numbers = true)]
    sigma_xy: f64,
    /// Standard deviation of the angle residual of every edge, radians.
    #[arg(long, default_value_t = 0.02, allow_negative_numbers = true)]
    sigma_theta: f64,
    /// A full information matrix for every edge instead of the sigmas: its
    /// upper triangle row by row, as in g2o (6 numbers: xx xy xt yy yt tt).
    #[arg(long, value_name = "NUMBERS", conflicts_with_all = ["sigma_xy", "sigma_theta"])]
    information: Option<String>,
    /// Side of the square world in cells of 1 m [default: round(0.8 sqrt(poses)), at least 8].
    #[arg(long, value_name = "CELLS")]
    world: Option<u32>,
    /// Probability of a 90 degree turn at each step.
    #[arg(long, default_value_t = 0.25, allow_negative_numbers = true)]
    turn_prob: f64,
    /// Each earlier pose within the loop-closure radius is closed with this probability.
    #[arg(long, default_value_t = 0.6, conflicts_with = "avg_degree", allow_negative_numbers = true)]
    loop_closure_prob: f64,
    /// Loop-closure search radius in cells (Chebyshev; 0: the same cell). With
    /// --avg-degree: the smallest radius to start from.
    #[arg(long, default_value_t = 0, value_name = "CELLS")]
    loop_closure_radius: u32,
    /// At most this many loop closures per pose.
    #[arg(long, default_value_t = 3, conflicts_with = "avg_degree")]
    max_loop_closures: u32,
    /// Target average node degree (2 * edges / poses): the loop closures are
    /// all earlier poses within the smallest radius that has enough,
    /// subsampled to the count needed (replaces the probability and maximum).
    #[arg(long, value_name = "D", allow_negative_numbers = true)]
    avg_degree: Option<f64>,
    /// Loop closures join pose i to poses j < i - MIN_GAP only.
    #[arg(long, default_value_t = 10)]
    min_gap: usize,
    #[command(flatten)]
    common: CommonArgs,
}

#[derive(Debug, Args)]
pub struct SphereArgs {
    /// Number of poses.
    #[arg(long, default_value_t = 2500)]
    poses: usize,
    /// Number of rings (laps) [default: round(sqrt(poses))].
    #[arg(long)]
    rings: Option<usize>,
    /// Radius of the sphere, metres.
    #[arg(long, default_value_t = 50.0, allow_negative_numbers = true)]
    radius: f64,
    /// Each pose is closed to the 2 * SPAN + 1 poses of the ring below nearest to it.
    #[arg(long, default_value_t = 1)]
    loop_closure_span: usize,
    /// Each of those loop closures is kept with this probability.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    loop_closure_prob: f64,
    /// Standard deviation of the x, y and z residuals of every edge, metres.
    #[arg(long, default_value_t = 0.1, allow_negative_numbers = true)]
    sigma_xy: f64,
    /// Standard deviation of the small rotation angle about each axis, radians
    /// (the residual is the quaternion's x, y, z, about half the angle: its
    /// information is 4 / sigma^2).
    #[arg(long, default_value_t = 0.02, allow_negative_numbers = true)]
    sigma_theta: f64,
    /// A full information matrix for every edge instead of the sigmas: its
    /// upper triangle row by row, as in g2o (21 numbers, order x y z qx qy qz).
    #[arg(long, value_name = "NUMBERS", conflicts_with_all = ["sigma_xy", "sigma_theta"])]
    information: Option<String>,
    #[command(flatten)]
    common: CommonArgs,
}

#[derive(Debug, Args)]
pub struct LandmarksArgs {
    /// Number of poses.
    #[arg(long, default_value_t = 1000)]
    poses: usize,
    /// Number of landmarks (each stands within range of a pose that observes it).
    #[arg(long, default_value_t = 100)]
    landmarks: usize,
    /// Sensor range, metres: a pose observes the landmarks within it.
    #[arg(long, default_value_t = 5.0, allow_negative_numbers = true)]
    range: f64,
    /// Each landmark within range is observed with this probability.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    detection_prob: f64,
    /// Side of the square world, metres [default: max(20, 1.6 sqrt(poses)) steps].
    #[arg(long, value_name = "METRES", allow_negative_numbers = true)]
    world: Option<f64>,
    /// Distance travelled per step, metres.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    step: f64,
    /// Standard deviation of the heading change per step, radians.
    #[arg(long, default_value_t = 0.2, allow_negative_numbers = true)]
    turn_sigma: f64,
    /// Standard deviation of the x and y residuals of the odometry, metres.
    #[arg(long, default_value_t = 0.1, allow_negative_numbers = true)]
    sigma_xy: f64,
    /// Standard deviation of the angle residual of the odometry, radians.
    #[arg(long, default_value_t = 0.02, allow_negative_numbers = true)]
    sigma_theta: f64,
    /// Standard deviation of each coordinate of a landmark observation, metres.
    #[arg(long, default_value_t = 0.1, allow_negative_numbers = true)]
    sigma_landmark: f64,
    /// A full odometry information matrix instead of the sigmas (6 numbers: xx xy xt yy yt tt).
    #[arg(long, value_name = "NUMBERS", conflicts_with_all = ["sigma_xy", "sigma_theta"])]
    information: Option<String>,
    /// A full landmark information matrix instead of --sigma-landmark (3 numbers: xx xy yy).
    #[arg(long, value_name = "NUMBERS", conflicts_with = "sigma_landmark")]
    landmark_information: Option<String>,
    #[command(flatten)]
    common: CommonArgs,
}

/// What the command prints: the generator, the seed, the problem's numbers and the files.
#[derive(Debug, Serialize)]
struct Report {
    generator: &'static str,
    seed: u64,
    #[serde(flatten)]
    summary: Summary,
    problem: String,
    truth: String,
}

fn sigma(flag: &str, v: f64) -> Result<f64, Failure> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(Failure::Input(format!("{flag} must be a positive number (got {v})")))
    }
}

/// A symmetric matrix from its upper triangle, row by row (g2o's order).
fn parse_information<const N: usize>(flag: &str, text: &str) -> Result<generate::Square<N>, Failure> {
    let want = N * (N + 1) / 2;
    let values = text
        .split(|c: char| c.is_whitespace() || c == ',')
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<f64>().map_err(|_| Failure::Input(format!("{flag}: '{s}' is not a number"))))
        .collect::<Result<Vec<f64>, Failure>>()?;
    if values.len() != want {
        return Err(Failure::Input(format!(
            "{flag}: {want} numbers expected (the upper triangle of a {N}x{N} matrix, row by row), got {}",
            values.len()
        )));
    }
    generate::symmetric_from_upper(&values).ok_or_else(|| Failure::Input(format!("{flag}: {want} numbers expected")))
}

fn generate_error(e: generate::GenerateError) -> Failure {
    Failure::Input(e.to_string())
}

fn manhattan(a: &ManhattanArgs) -> Result<Generated, Failure> {
    let information = match &a.information {
        Some(text) => parse_information::<3>("--information", text)?,
        None => generate::se2_information(sigma("--sigma-xy", a.sigma_xy)?, sigma("--sigma-theta", a.sigma_theta)?),
    };
    let loop_closures = match a.avg_degree {
        Some(avg_degree) => LoopClosures::AvgDegree { avg_degree, min_radius: a.loop_closure_radius },
        None => LoopClosures::Random {
            prob: a.loop_closure_prob,
            radius: a.loop_closure_radius,
            max_per_pose: a.max_loop_closures,
        },
    };
    let cfg = ManhattanConfig {
        poses: a.poses,
        seed: a.common.seed,
        world: a.world,
        turn_prob: a.turn_prob,
        loop_closures,
        min_gap: a.min_gap,
        information,
        fix_first: a.common.fix_first,
    };
    generate::manhattan(&cfg).map_err(generate_error)
}

fn sphere(a: &SphereArgs) -> Result<Generated, Failure> {
    let information = match &a.information {
        Some(text) => parse_information::<6>("--information", text)?,
        None => generate::se3_information(sigma("--sigma-xy", a.sigma_xy)?, sigma("--sigma-theta", a.sigma_theta)?),
    };
    let cfg = SphereConfig {
        poses: a.poses,
        seed: a.common.seed,
        rings: a.rings,
        radius: a.radius,
        span: a.loop_closure_span,
        loop_closure_prob: a.loop_closure_prob,
        information,
        fix_first: a.common.fix_first,
    };
    generate::sphere(&cfg).map_err(generate_error)
}

fn landmarks(a: &LandmarksArgs) -> Result<Generated, Failure> {
    let information = match &a.information {
        Some(text) => parse_information::<3>("--information", text)?,
        None => generate::se2_information(sigma("--sigma-xy", a.sigma_xy)?, sigma("--sigma-theta", a.sigma_theta)?),
    };
    let landmark_information = match &a.landmark_information {
        Some(text) => parse_information::<2>("--landmark-information", text)?,
        None => generate::point2_information(sigma("--sigma-landmark", a.sigma_landmark)?),
    };
    let cfg = LandmarksConfig {
        poses: a.poses,
        seed: a.common.seed,
        landmarks: a.landmarks,
        range: a.range,
        world: a.world,
        step: a.step,
        turn_sigma: a.turn_sigma,
        detection_prob: a.detection_prob,
        information,
        landmark_information,
        fix_first: a.common.fix_first,
    };
    generate::landmarks(&cfg).map_err(generate_error)
}

fn write(path: &Path, text: &str) -> Result<(), Failure> {
    std::fs::write(path, text).map_err(|e| Failure::Input(format!("{}: cannot write: {e}", path.display())))
}

/// Runs one `mapbench generate` subcommand.
pub fn run(cmd: GenerateCommand) -> Result<(), Failure> {
    let (generator, common, generated) = match &cmd {
        GenerateCommand::Robustness(a) => return robustness(a),
        GenerateCommand::Outliers(a) => return outliers(a),
        GenerateCommand::Manhattan(a) => ("manhattan", &a.common, manhattan(a)),
        GenerateCommand::Sphere(a) => ("sphere", &a.common, sphere(a)),
        GenerateCommand::Landmarks(a) => ("landmarks", &a.common, landmarks(a)),
    };
    if common.out_problem == common.out_truth {
        return Err(Failure::Input(format!(
            "{}: --out-problem and --out-truth must be different files",
            common.out_problem.display()
        )));
    }
    let generated = generated?;
    write(&common.out_problem, &write_problem(&generated.problem))?;
    write(&common.out_truth, &write_estimate(&generated.truth))?;
    let report = Report {
        generator,
        seed: common.seed,
        summary: generated.summary(),
        problem: common.out_problem.display().to_string(),
        truth: common.out_truth.display().to_string(),
    };
    print_summary(&report, common.json)
}

/// A generator's one-line JSON summary: on stdout with `--json`, else on stderr.
fn print_summary(report: &impl Serialize, json: bool) -> Result<(), Failure> {
    let line = serde_json::to_string(report).map_err(|e| Failure::Internal(format!("summary: {e}")))?;
    let written =
        if json { writeln!(std::io::stdout().lock(), "{line}") } else { writeln!(std::io::stderr().lock(), "{line}") };
    written.map_err(|e| Failure::Internal(format!("writing the summary: {e}")))
}
