//! The scores of one estimate on one problem (DESIGN.md section 3), and the
//! public numbers of a problem. `mapbench score` prints exactly this, and the
//! server stores exactly this: local evaluation equals official evaluation.

use std::borrow::Cow;

use serde::Serialize;

use crate::accuracy::{Accuracy, accuracy2, accuracy3};
use crate::chi2::{Chi2, chi2, chi2_and_counts};
use crate::error::{EvalError, ParseError};
use crate::graph::{Estimate, Graph, PoseGraph, Space, Value, VertexKind, Vertices};

/// A problem's public numbers.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProblemStats {
    /// 2 or 3.
    pub dim: u8,
    pub poses: usize,
    pub landmarks: usize,
    /// Poses and landmarks.
    pub vertices: usize,
    /// All edges: pose-pose and pose-landmark.
    pub edges: usize,
    pub odometry_edges: usize,
    pub loop_closure_edges: usize,
    pub landmark_edges: usize,
    /// 2 * edges / vertices (landmarks count as vertices).
    pub avg_degree: f64,
    /// chi2 of the problem's own initial estimate.
    pub chi2_initial: f64,
    /// Vertices held fixed by FIX lines.
    pub fixed: usize,
    /// TORO EQUIV pairs (not part of chi2).
    pub equivalences: usize,
    /// Whether the initial estimate was composed from the edges (the file had no vertex lines).
    pub initial_from_edges: bool,
    /// Edges whose information matrix is not positive definite. With any that
    /// are indefinite chi2 is unbounded below and the problem has no minimum
    /// (cubicle has 5021); the solvers then weigh them with the nearest
    /// positive semi-definite matrix.
    pub non_positive_definite_information: usize,
}

fn stats_of<S: Space>(g: &Graph<S>) -> ProblemStats {
    let (chi2_initial, counts) = chi2_and_counts(g, &g.vertices.values);
    let poses = g.vertices.poses();
    let vertices = g.vertices.len();
    let edges = g.edge_count();
    ProblemStats {
        dim: S::DIM.as_number(),
        poses,
        landmarks: vertices - poses,
        vertices,
        edges,
        odometry_edges: counts.odometry,
        loop_closure_edges: counts.loop_closure,
        landmark_edges: counts.landmark,
        avg_degree: if vertices == 0 { 0.0 } else { 2.0 * edges as f64 / vertices as f64 },
        chi2_initial: chi2_initial.total,
        fixed: g.fixed.len(),
        equivalences: g.equivalences.len(),
        initial_from_edges: g.estimate_from_edges,
        non_positive_definite_information: crate::graph::non_positive_definite_edges(g),
    }
}

/// The public numbers of a problem.
pub fn problem_stats(problem: &PoseGraph) -> ProblemStats {
    match problem {
        PoseGraph::Planar(g) => stats_of(g),
        PoseGraph::Spatial(g) => stats_of(g),
    }
}

/// How many offending ids a mismatch message lists.
const LIST: usize = 10;

fn id_list(ids: &[u64]) -> String {
    let shown: Vec<String> = ids.iter().take(LIST).map(u64::to_string).collect();
    let more = if ids.len() > LIST { format!(", ... ({} in all)", ids.len()) } else { String::new() };
    format!("{}{more}", shown.join(", "))
}

/// The estimate's values in the problem's vertex order, or why they do not fit:
/// missing ids, extra ids, or a pose where the problem has a landmark (or the reverse).
pub fn match_estimate<'e, S: Space>(
    file: &str,
    problem: &Graph<S>,
    estimate: &'e Vertices<S>,
) -> Result<Cow<'e, [Value<S>]>, ParseError> {
    // The common case: the same ids (both are in id order), so the values are
    // already in the problem's order and need no copy.
    if estimate.ids == problem.vertices.ids {
        if let Some(k) = (0..estimate.len()).find(|&k| estimate.values[k].kind() != problem.vertices.values[k].kind()) {
            return Err(kind_mismatch(file, estimate, k, problem.vertices.values[k].kind()));
        }
        return Ok(Cow::Borrowed(&estimate.values));
    }
    let mut extra = Vec::new();
    let mut first_extra_line = 0;
    let mut values: Vec<Option<Value<S>>> = vec![None; problem.vertices.len()];
    for (k, (&id, value)) in estimate.ids.iter().zip(&estimate.values).enumerate() {
        match problem.vertices.index_of(id) {
            None => {
                if extra.is_empty() {
                    first_extra_line = estimate.lines[k] as usize;
                }
                extra.push(id);
            }
            Some(ix) => {
                let want = problem.vertices.values[ix as usize].kind();
                if value.kind() != want {
                    return Err(kind_mismatch(file, estimate, k, want));
                }
                values[ix as usize] = Some(*value);
            }
        }
    }
    if !extra.is_empty() {
        return Err(ParseError::new(
            file,
            first_extra_line,
            format!("{} vertices are not in the problem: ids {}", extra.len(), id_list(&extra)),
        ));
    }
    let missing: Vec<u64> =
        values.iter().zip(&problem.vertices.ids).filter(|(v, _)| v.is_none()).map(|(_, &id)| id).collect();
    if !missing.is_empty() {
        return Err(ParseError::new(
            file,
            0,
            format!("{} vertices of the problem are missing: ids {}", missing.len(), id_list(&missing)),
        ));
    }
    Ok(Cow::Owned(values.into_iter().flatten().collect()))
}

fn kind_mismatch<S: Space>(file: &str, estimate: &Vertices<S>, k: usize, want: VertexKind) -> ParseError {
    ParseError::new(
        file,
        estimate.lines[k] as usize,
        format!(
            "vertex {} is a {} here but a {} in the problem",
            estimate.ids[k],
            estimate.values[k].kind().name(),
            want.name()
        ),
    )
}

/// Scores against one reference map (the ground truth or the optimum).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Comparison {
    /// chi2 of the reference itself on the problem's edges.
    pub chi2_reference: f64,
    /// chi2 / chi2_reference.
    pub chi2_ratio: f64,
    pub accuracy: Accuracy,
}

/// The scores of one estimate on one problem.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    pub problem: ProblemStats,
    /// chi2 of the estimate on the problem's edges, by kind.
    pub chi2: Chi2,
    pub truth: Option<Comparison>,
    pub optimum: Option<Comparison>,
    pub evaluator_version: &'static str,
}

/// An estimate with the name of the file it came from (for messages).
#[derive(Debug, Clone, Copy)]
pub struct Named<'a> {
    pub name: &'a str,
    pub estimate: &'a Estimate,
}

fn dim_error(name: &str, estimate: &Estimate, problem: &PoseGraph) -> EvalError {
    EvalError::Mismatch(ParseError::new(
        name,
        0,
        format!("the estimate is {}D but the problem is {}D", estimate.dim().as_number(), problem.dim().as_number()),
    ))
}

/// [`accuracy2`] or [`accuracy3`].
type AccuracyFn<S> = fn(&[u64], &[Value<S>], &[Value<S>]) -> Result<Accuracy, EvalError>;

fn evaluate_in<S: Space>(
    g: &Graph<S>,
    estimate: (&str, &Vertices<S>),
    references: [Option<(&str, &Vertices<S>)>; 2],
    known_chi2: [Option<f64>; 2],
    accuracy: AccuracyFn<S>,
) -> Result<(Chi2, [Option<Comparison>; 2]), EvalError> {
    let values = match_estimate(estimate.0, g, estimate.1).map_err(EvalError::Mismatch)?;
    let c = chi2(g, &values);
    let mut out = [None, None];
    for ((slot, reference), known) in out.iter_mut().zip(references).zip(known_chi2) {
        if let Some((name, r)) = reference {
            let rv = match_estimate(name, g, r).map_err(EvalError::Mismatch)?;
            let chi2_reference = known.unwrap_or_else(|| chi2(g, &rv).total);
            *slot = Some(Comparison {
                chi2_reference,
                chi2_ratio: c.total / chi2_reference,
                accuracy: accuracy(&g.vertices.ids, &values, &rv)?,
            });
        }
    }
    Ok((c, out))
}

/// What every evaluation of one problem against the same references shares:
/// the problem's numbers and each reference's chi2 (a third of an M3500
/// evaluation's time). [`evaluate`] computes them for its one estimate; a
/// caller that scores many estimates against the same references (the
/// server's worker, for every submission) computes them once with
/// [`prepare`] and scores each estimate with [`evaluate_prepared`].
#[derive(Debug, Clone, PartialEq)]
pub struct EvaluationBase {
    pub problem: ProblemStats,
    /// chi2 of the truth and of the optimum on the problem's edges, where given.
    chi2_references: [Option<f64>; 2],
}

/// The [`EvaluationBase`] of scoring on `problem` against these references.
pub fn prepare(
    problem: &PoseGraph,
    truth: Option<Named<'_>>,
    optimum: Option<Named<'_>>,
) -> Result<EvaluationBase, EvalError> {
    fn chi2_of<S: Space>(g: &Graph<S>, name: &str, r: &Vertices<S>) -> Result<f64, EvalError> {
        Ok(chi2(g, &match_estimate(name, g, r).map_err(EvalError::Mismatch)?).total)
    }
    let mut chi2_references = [None, None];
    for (slot, r) in chi2_references.iter_mut().zip([truth, optimum]) {
        let Some(r) = r else { continue };
        *slot = Some(match (problem, r.estimate) {
            (PoseGraph::Planar(g), Estimate::Planar(v)) => chi2_of(g, r.name, v)?,
            (PoseGraph::Spatial(g), Estimate::Spatial(v)) => chi2_of(g, r.name, v)?,
            _ => return Err(dim_error(r.name, r.estimate, problem)),
        });
    }
    Ok(EvaluationBase { problem: problem_stats(problem), chi2_references })
}

/// Whether `estimate` fits `problem`: the same dimension, the same ids, each a
/// pose or a landmark as in the problem. The check a submission passes before
/// it is queued; the message names the file, the line and the first offending ids.
pub fn check_estimate(problem: &PoseGraph, estimate: Named<'_>) -> Result<(), EvalError> {
    match (problem, estimate.estimate) {
        (PoseGraph::Planar(g), Estimate::Planar(e)) => match_estimate(estimate.name, g, e).map(drop),
        (PoseGraph::Spatial(g), Estimate::Spatial(e)) => match_estimate(estimate.name, g, e).map(drop),
        _ => return Err(dim_error(estimate.name, estimate.estimate, problem)),
    }
    .map_err(EvalError::Mismatch)
}

/// `estimate` aligned onto `reference` (both matched to the problem's
/// vertices), vertex by vertex: the map a plot draws, by the alignment the
/// MSE uses.
pub fn aligned_map(
    problem: &PoseGraph,
    estimate: Named<'_>,
    reference: Named<'_>,
) -> Result<Vec<crate::accuracy::AlignedVertex>, EvalError> {
    match (problem, estimate.estimate, reference.estimate) {
        (PoseGraph::Planar(g), Estimate::Planar(e), Estimate::Planar(r)) => {
            let ev = match_estimate(estimate.name, g, e).map_err(EvalError::Mismatch)?;
            let rv = match_estimate(reference.name, g, r).map_err(EvalError::Mismatch)?;
            crate::accuracy::aligned2(&g.vertices.ids, &ev, &rv)
        }
        (PoseGraph::Spatial(g), Estimate::Spatial(e), Estimate::Spatial(r)) => {
            let ev = match_estimate(estimate.name, g, e).map_err(EvalError::Mismatch)?;
            let rv = match_estimate(reference.name, g, r).map_err(EvalError::Mismatch)?;
            crate::accuracy::aligned3(&g.vertices.ids, &ev, &rv)
        }
        _ => Err(dim_error(estimate.name, estimate.estimate, problem)),
    }
}

/// The problem's loop closures as pairs of vertex indices in the problem's
/// order (the order of [`aligned_map`]'s and [`residual_map`]'s rows).
pub fn loop_closures(problem: &PoseGraph) -> Vec<(u32, u32)> {
    match problem {
        PoseGraph::Planar(g) => crate::chi2::loop_closures(g),
        PoseGraph::Spatial(g) => crate::chi2::loop_closures(g),
    }
}

/// One vertex of an estimate as submitted, with its share of chi2 (see
/// [`crate::chi2::vertex_chi2`]): for drawing a map where no reference may be shown.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ResidualVertex {
    pub id: u64,
    pub pose: bool,
    /// The position as submitted (z = 0 in 2D).
    pub position: [f64; 3],
    pub chi2: f64,
}

/// `estimate` (matched to the problem's vertices) vertex by vertex, with each
/// vertex's share of chi2. It needs nothing but the problem.
pub fn residual_map(problem: &PoseGraph, estimate: Named<'_>) -> Result<Vec<ResidualVertex>, EvalError> {
    fn rows<S: Space>(g: &Graph<S>, values: &[Value<S>], xyz: impl Fn(&Value<S>) -> [f64; 3]) -> Vec<ResidualVertex> {
        let shares = crate::chi2::vertex_chi2(g, values);
        values
            .iter()
            .zip(&shares)
            .zip(&g.vertices.ids)
            .map(|((v, &chi2), &id)| ResidualVertex { id, pose: v.is_pose(), position: xyz(v), chi2 })
            .collect()
    }
    match (problem, estimate.estimate) {
        (PoseGraph::Planar(g), Estimate::Planar(e)) => {
            let values = match_estimate(estimate.name, g, e).map_err(EvalError::Mismatch)?;
            Ok(rows(g, &values, |v| {
                let p = v.position();
                [p.x, p.y, 0.0]
            }))
        }
        (PoseGraph::Spatial(g), Estimate::Spatial(e)) => {
            let values = match_estimate(estimate.name, g, e).map_err(EvalError::Mismatch)?;
            Ok(rows(g, &values, |v| {
                let p = v.position();
                [p.x, p.y, p.z]
            }))
        }
        _ => Err(dim_error(estimate.name, estimate.estimate, problem)),
    }
}

/// DESIGN.md section 3's "solved" (robustness suites): chi2 <= (1 + epsilon) * chi2_optimum.
pub fn solved(chi2: f64, chi2_optimum: f64, epsilon: f64) -> bool {
    chi2 <= (1.0 + epsilon) * chi2_optimum
}

/// DESIGN.md section 3's "solved" on an outlier dataset: MSE_xy against the
/// clean optimum <= epsilon (square metres), the global minimum of the true edges found.
pub fn solved_clean(mse_xy_clean: f64, epsilon: f64) -> bool {
    mse_xy_clean <= epsilon
}

/// Scores `estimate` on `problem`, against the ground truth and the optimum where given.
pub fn evaluate(
    problem: &PoseGraph,
    estimate: Named<'_>,
    truth: Option<Named<'_>>,
    optimum: Option<Named<'_>>,
) -> Result<Evaluation, EvalError> {
    let prepared = EvaluationBase { problem: problem_stats(problem), chi2_references: [None, None] };
    evaluate_prepared(problem, &prepared, estimate, truth, optimum)
}

/// [`evaluate`] with the part that depends on the problem and the references
/// only taken from `prepared`, which [`prepare`] made for this problem and
/// these same references (a reference it was not given has its chi2 computed here).
pub fn evaluate_prepared(
    problem: &PoseGraph,
    prepared: &EvaluationBase,
    estimate: Named<'_>,
    truth: Option<Named<'_>>,
    optimum: Option<Named<'_>>,
) -> Result<Evaluation, EvalError> {
    let refs = [truth, optimum];
    let known = prepared.chi2_references;
    let (chi2, [truth, optimum]) = match problem {
        PoseGraph::Planar(g) => {
            let Estimate::Planar(e) = estimate.estimate else {
                return Err(dim_error(estimate.name, estimate.estimate, problem));
            };
            let mut rs = [None, None];
            for (slot, r) in rs.iter_mut().zip(refs) {
                if let Some(r) = r {
                    let Estimate::Planar(v) = r.estimate else { return Err(dim_error(r.name, r.estimate, problem)) };
                    *slot = Some((r.name, v));
                }
            }
            evaluate_in(g, (estimate.name, e), rs, known, accuracy2)?
        }
        PoseGraph::Spatial(g) => {
            let Estimate::Spatial(e) = estimate.estimate else {
                return Err(dim_error(estimate.name, estimate.estimate, problem));
            };
            let mut rs = [None, None];
            for (slot, r) in rs.iter_mut().zip(refs) {
                if let Some(r) = r {
                    let Estimate::Spatial(v) = r.estimate else { return Err(dim_error(r.name, r.estimate, problem)) };
                    *slot = Some((r.name, v));
                }
            }
            evaluate_in(g, (estimate.name, e), rs, known, accuracy3)?
        }
    };
    Ok(Evaluation { problem: prepared.problem.clone(), chi2, truth, optimum, evaluator_version: crate::VERSION })
}

/// The flat JSON form of an evaluation: the problem's numbers, then the
/// estimate's chi2, then the comparisons (keys suffixed `_optimum` for the
/// optimum; truth keys bare, as `mapbench score` has always printed them).
#[derive(Serialize)]
struct FlatEvaluation<'a> {
    #[serde(flatten)]
    problem: &'a ProblemStats,
    chi2: f64,
    chi2_odometry: f64,
    chi2_loop_closure: f64,
    chi2_landmark: f64,
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    truth: Option<FlatComparison>,
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    optimum: Option<FlatOptimum>,
    evaluator_version: &'a str,
}

#[derive(Serialize)]
struct FlatComparison {
    chi2_truth: f64,
    chi2_ratio: f64,
    mse_xy: f64,
    mse_theta: f64,
    rmse_xy: f64,
    rmse_theta: f64,
    max_error_xy: f64,
    max_error_xy_id: u64,
    max_error_theta: f64,
    max_error_theta_id: u64,
    alignment_angle: f64,
    alignment_translation: [f64; 3],
}

#[derive(Serialize)]
struct FlatOptimum {
    chi2_optimum: f64,
    chi2_ratio_optimum: f64,
    mse_xy_optimum: f64,
    mse_theta_optimum: f64,
    rmse_xy_optimum: f64,
    rmse_theta_optimum: f64,
    max_error_xy_optimum: f64,
    max_error_theta_optimum: f64,
}

impl Serialize for Evaluation {
    fn serialize<Ser: serde::Serializer>(&self, s: Ser) -> Result<Ser::Ok, Ser::Error> {
        FlatEvaluation {
            problem: &self.problem,
            chi2: self.chi2.total,
            chi2_odometry: self.chi2.odometry,
            chi2_loop_closure: self.chi2.loop_closure,
            chi2_landmark: self.chi2.landmark,
            truth: self.truth.map(|c| {
                let a = c.accuracy;
                FlatComparison {
                    chi2_truth: c.chi2_reference,
                    chi2_ratio: c.chi2_ratio,
                    mse_xy: a.mse_xy,
                    mse_theta: a.mse_theta,
                    rmse_xy: a.rmse_xy,
                    rmse_theta: a.rmse_theta,
                    max_error_xy: a.max_error_xy,
                    max_error_xy_id: a.max_error_xy_id,
                    max_error_theta: a.max_error_theta,
                    max_error_theta_id: a.max_error_theta_id,
                    alignment_angle: a.alignment_angle,
                    alignment_translation: a.alignment_translation,
                }
            }),
            optimum: self.optimum.map(|c| {
                let a = c.accuracy;
                FlatOptimum {
                    chi2_optimum: c.chi2_reference,
                    chi2_ratio_optimum: c.chi2_ratio,
                    mse_xy_optimum: a.mse_xy,
                    mse_theta_optimum: a.mse_theta,
                    rmse_xy_optimum: a.rmse_xy,
                    rmse_theta_optimum: a.rmse_theta,
                    max_error_xy_optimum: a.max_error_xy,
                    max_error_theta_optimum: a.max_error_theta,
                }
            }),
            evaluator_version: self.evaluator_version,
        }
        .serialize(s)
    }
}
