//! Scores on a problem with a hidden inlier set (DESIGN.md section 3,
//! "Outlier datasets"): chi2 over the true edges, and how well a method's
//! declared weights tell the false edges from the true ones.
//!
//! # The edge order
//!
//! An inlier set and a method's weights have one entry per edge, in the
//! evaluator's edge order: the pose-pose edges in file order, then the
//! pose-landmark edges in file order. It is the order of the problem as
//! mapbench writes and serves it (`formats::write_problem`), and of a file
//! whose landmark edges come after its pose edges.
//!
//! # Files
//!
//! - `inliers.txt`: one line per edge, `1` (true) or `0` (false).
//! - `<dataset>.weights.csv`: `edge,weight`, one row per edge, `edge` the
//!   0-based index in the order above, each once, `weight` in [0, 1] (0:
//!   rejected); a header line `edge,weight` may come first.

use serde::Serialize;

use crate::error::{EvalError, ParseError};
use crate::evaluation::{Named, match_estimate};
use crate::graph::{Estimate, Graph, PoseGraph, Space};

/// An edge is rejected when its weight is below this.
pub const REJECTED_BELOW: f64 = 0.5;

/// How many edges `problem` has (the length of its inlier set).
pub fn edge_count(problem: &PoseGraph) -> usize {
    match problem {
        PoseGraph::Planar(g) => g.edge_count(),
        PoseGraph::Spatial(g) => g.edge_count(),
    }
}

/// Reads an inlier set of `edges` entries.
pub fn read_inliers(file: &str, bytes: &[u8], edges: usize) -> Result<Vec<bool>, ParseError> {
    let text = std::str::from_utf8(bytes).map_err(|e| ParseError::new(file, 0, format!("not UTF-8 text: {e}")))?;
    let mut out = Vec::with_capacity(edges);
    for (k, line) in text.lines().enumerate() {
        let word = line.trim();
        if word.is_empty() || word.starts_with('#') {
            continue;
        }
        out.push(match word {
            "1" => true,
            "0" => false,
            w => {
                return Err(ParseError::new(
                    file,
                    k + 1,
                    format!("'{}' is not 1 (true edge) or 0 (false edge)", clip(w)),
                ));
            }
        });
    }
    if out.len() != edges {
        return Err(ParseError::new(file, 0, format!("{} entries for the problem's {edges} edges", out.len())));
    }
    Ok(out)
}

/// An inlier set as `inliers.txt`.
pub fn write_inliers(inliers: &[bool]) -> String {
    inliers.iter().map(|&t| if t { "1\n" } else { "0\n" }).collect()
}

/// Weights as `<dataset>.weights.csv` (`edge,weight`, one row per edge, full precision).
pub fn write_weights(weights: &[f64]) -> String {
    let mut out = String::from("edge,weight\n");
    for (k, w) in weights.iter().enumerate() {
        out.push_str(&format!("{k},{w}\n"));
    }
    out
}

/// Reads a method's weights, one per edge of `edges`.
pub fn read_weights(file: &str, bytes: &[u8], edges: usize) -> Result<Vec<f64>, ParseError> {
    let text = std::str::from_utf8(bytes).map_err(|e| ParseError::new(file, 0, format!("not UTF-8 text: {e}")))?;
    let mut weights = vec![f64::NAN; edges];
    let mut seen = 0usize;
    for (k, line) in text.lines().enumerate() {
        let at = k + 1;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') || (seen == 0 && line.replace(' ', "") == "edge,weight") {
            continue;
        }
        let err = |reason: String| ParseError::new(file, at, reason);
        let (edge, weight) = line.split_once(',').ok_or_else(|| err(format!("'{}' is not edge,weight", clip(line))))?;
        let edge: usize = edge.trim().parse().map_err(|_| err(format!("the edge '{}' is not an index", clip(edge))))?;
        let weight: f64 =
            weight.trim().parse().map_err(|_| err(format!("the weight '{}' is not a number", clip(weight))))?;
        if edge >= edges {
            return Err(err(format!(
                "there is no edge {edge}: the problem has {edges} (0 to {})",
                edges.saturating_sub(1)
            )));
        }
        if !(0.0..=1.0).contains(&weight) {
            return Err(err(format!("the weight {weight} of edge {edge} is not in [0, 1]")));
        }
        if !weights[edge].is_nan() {
            return Err(err(format!("edge {edge} has a weight already")));
        }
        weights[edge] = weight;
        seen += 1;
    }
    if seen != edges {
        let missing = weights.iter().position(|w| w.is_nan()).unwrap_or(0);
        return Err(ParseError::new(
            file,
            0,
            format!("{seen} weights for the problem's {edges} edges (edge {missing} has none)"),
        ));
    }
    Ok(weights)
}

fn clip(s: &str) -> String {
    s.chars().take(40).collect()
}

/// chi2 over the true edges only: what a robust method should fit.
pub fn chi2_inliers(problem: &PoseGraph, estimate: Named<'_>, inliers: &[bool]) -> Result<f64, EvalError> {
    fn sum<S: Space>(g: &Graph<S>, values: &[crate::graph::Value<S>], inliers: &[bool]) -> f64 {
        crate::chi2::edge_chi2(g, values).iter().zip(inliers).filter(|(_, t)| **t).map(|(c, _)| c).sum()
    }
    match (problem, estimate.estimate) {
        (PoseGraph::Planar(g), Estimate::Planar(e)) => {
            Ok(sum(g, &match_estimate(estimate.name, g, e).map_err(EvalError::Mismatch)?, inliers))
        }
        (PoseGraph::Spatial(g), Estimate::Spatial(e)) => {
            Ok(sum(g, &match_estimate(estimate.name, g, e).map_err(EvalError::Mismatch)?, inliers))
        }
        _ => {
            Err(EvalError::Mismatch(ParseError::new(estimate.name, 0, "the estimate's dimension is not the problem's")))
        }
    }
}

/// The problem restricted to its true edges: the clean optimum is its optimum.
pub fn clean(problem: &PoseGraph, inliers: &[bool]) -> PoseGraph {
    fn keep<S: Space>(g: &Graph<S>, inliers: &[bool]) -> Graph<S> {
        let mut out = g.clone();
        let n = g.pose_edges.len();
        out.pose_edges = g.pose_edges.iter().zip(inliers).filter(|(_, t)| **t).map(|(e, _)| *e).collect();
        out.landmark_edges = g
            .landmark_edges
            .iter()
            .zip(&inliers[n.min(inliers.len())..])
            .filter(|(_, t)| **t)
            .map(|(e, _)| *e)
            .collect();
        out
    }
    match problem {
        PoseGraph::Planar(g) => PoseGraph::Planar(keep(g, inliers)),
        PoseGraph::Spatial(g) => PoseGraph::Spatial(keep(g, inliers)),
    }
}

/// The ratio of false closures to true loop closures that `inliers` make of
/// `problem` (what `mapbench generate outliers --ratio` asks for), `None`
/// when it has no true loop closure. A false edge counts whatever it joins.
pub fn false_closure_ratio(problem: &PoseGraph, inliers: &[bool]) -> Option<f64> {
    fn true_closures<S: Space>(g: &Graph<S>, inliers: &[bool]) -> usize {
        crate::chi2::odometry_mask(g).iter().zip(inliers).filter(|(odometry, t)| !**odometry && **t).count()
    }
    let closures = match problem {
        PoseGraph::Planar(g) => true_closures(g, inliers),
        PoseGraph::Spatial(g) => true_closures(g, inliers),
    };
    let false_edges = inliers.iter().filter(|t| !**t).count();
    (closures > 0).then(|| false_edges as f64 / closures as f64)
}

/// What a map shows of one loop closure of an outlier dataset whose inlier
/// set is public (a training dataset): true or false, and whether the
/// method's weights kept it (`None` without weights).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClosureClass {
    pub true_edge: bool,
    pub kept: Option<bool>,
}

/// The class of each loop closure of `problem`, in the order of
/// [`crate::evaluation::loop_closures`] (the same rule picks them).
pub fn closure_classes(problem: &PoseGraph, inliers: &[bool], weights: Option<&[f64]>) -> Vec<ClosureClass> {
    fn classes<S: Space>(g: &Graph<S>, inliers: &[bool], weights: Option<&[f64]>) -> Vec<ClosureClass> {
        crate::chi2::odometry_mask(g)
            .iter()
            .enumerate()
            .filter(|(_, odometry)| !**odometry)
            .map(|(i, _)| ClosureClass {
                true_edge: inliers.get(i).copied().unwrap_or(true),
                kept: weights.and_then(|w| w.get(i)).map(|&w| w >= REJECTED_BELOW),
            })
            .collect()
    }
    match problem {
        PoseGraph::Planar(g) => classes(g, inliers, weights),
        PoseGraph::Spatial(g) => classes(g, inliers, weights),
    }
}

/// A posterior's scores on an outlier dataset, beside its usual ones.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OutlierScores {
    /// chi2 over the true edges.
    pub chi2_inliers: f64,
    /// chi2_inliers / chi2_inliers of the clean optimum.
    pub chi2_inliers_ratio: Option<f64>,
    /// MSE against the clean optimum (the optimum of the true edges alone), after the rigid alignment.
    pub mse_xy_clean: Option<f64>,
    pub mse_theta_clean: Option<f64>,
    /// From the method's declared weights; every key null without them.
    #[serde(flatten)]
    pub classification: Classification,
}

/// The scores of `estimate` on `problem` whose true edges are `inliers`,
/// against its `clean_optimum` when given, and classified by `weights` when given.
pub fn outlier_scores(
    problem: &PoseGraph,
    estimate: Named<'_>,
    inliers: &[bool],
    clean_optimum: Option<Named<'_>>,
    weights: Option<&[f64]>,
) -> Result<OutlierScores, EvalError> {
    let chi2 = chi2_inliers(problem, estimate, inliers)?;
    let (mut ratio, mut mse_xy, mut mse_theta) = (None, None, None);
    if let Some(optimum) = clean_optimum {
        let reference = chi2_inliers(problem, optimum, inliers)?;
        ratio = (reference > 0.0).then(|| chi2 / reference);
        // The alignment and the MSEs need the vertices only: the problem's own
        // edges serve (no copy of the clean problem per posterior).
        let against = crate::evaluate(problem, estimate, None, Some(optimum))?;
        if let Some(o) = against.optimum {
            (mse_xy, mse_theta) = (Some(o.accuracy.mse_xy), Some(o.accuracy.mse_theta));
        }
    }
    let none = Classification { outlier_precision: None, outlier_recall: None, outlier_f1: None, outlier_ap: None };
    Ok(OutlierScores {
        chi2_inliers: chi2,
        chi2_inliers_ratio: ratio,
        mse_xy_clean: mse_xy,
        mse_theta_clean: mse_theta,
        classification: weights.map_or(none, |w| classify(w, inliers)),
    })
}

/// How a method's weights classify the edges, the false edges being the
/// positive class; `None` where the ratio is 0/0 (never guessed as 0 or 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Classification {
    pub outlier_precision: Option<f64>,
    pub outlier_recall: Option<f64>,
    pub outlier_f1: Option<f64>,
    /// Average precision of the edges ranked by ascending weight (ties in edge order).
    pub outlier_ap: Option<f64>,
}

fn ratio(a: usize, b: usize) -> Option<f64> {
    (b > 0).then(|| a as f64 / b as f64)
}

/// The classification of `weights` against `inliers` (one each per edge).
pub fn classify(weights: &[f64], inliers: &[bool]) -> Classification {
    let rejected = |w: f64| w < REJECTED_BELOW;
    let pairs = || weights.iter().zip(inliers);
    let rejected_false = pairs().filter(|(w, t)| rejected(**w) && !**t).count();
    let rejected_all = pairs().filter(|(w, _)| rejected(**w)).count();
    let false_all = inliers.iter().filter(|t| !**t).count();
    let precision = ratio(rejected_false, rejected_all);
    let recall = ratio(rejected_false, false_all);
    let f1 = match (precision, recall) {
        (Some(p), Some(r)) if p + r > 0.0 => Some(2.0 * p * r / (p + r)),
        (Some(_), Some(_)) => Some(0.0),
        _ => None,
    };
    // Ranked by ascending weight (the most surely false first), ties in edge order.
    let mut order: Vec<usize> = (0..weights.len().min(inliers.len())).collect();
    order.sort_by(|&a, &b| weights[a].total_cmp(&weights[b]).then(a.cmp(&b)));
    let mut hits = 0usize;
    let mut sum = 0.0;
    for (rank, &i) in order.iter().enumerate() {
        if !inliers[i] {
            hits += 1;
            sum += hits as f64 / (rank + 1) as f64;
        }
    }
    let ap = (false_all > 0).then(|| sum / false_all as f64);
    Classification { outlier_precision: precision, outlier_recall: recall, outlier_f1: f1, outlier_ap: ap }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejecting_exactly_the_false_edges_is_perfect_and_keeping_them_all_recalls_nothing() {
        let inliers = [true, false, true, true, false];
        let exact = classify(&[1.0, 0.0, 0.9, 1.0, 0.2], &inliers);
        assert_eq!(
            exact,
            Classification {
                outlier_precision: Some(1.0),
                outlier_recall: Some(1.0),
                outlier_f1: Some(1.0),
                outlier_ap: Some(1.0)
            }
        );
        let keeps_all = classify(&[1.0; 5], &inliers);
        assert_eq!(keeps_all.outlier_recall, Some(0.0));
        assert_eq!(keeps_all.outlier_precision, None, "nothing rejected: 0/0 is no number");
        assert_eq!(keeps_all.outlier_f1, None);
        // Ranked by weight, ties in edge order: 0 1 2 3 4 all at 1.0; the false ones at ranks 2 and 5.
        assert_eq!(keeps_all.outlier_ap, Some((1.0 / 2.0 + 2.0 / 5.0) / 2.0));
        let none_false = classify(&[0.0, 1.0], &[true, true]);
        assert_eq!((none_false.outlier_recall, none_false.outlier_precision), (None, Some(0.0)));
        assert_eq!(none_false.outlier_f1, None);
        assert_eq!(none_false.outlier_ap, None);
    }

    #[test]
    fn the_ratio_and_the_closures_classes_follow_the_inlier_set() {
        // A square walk 0-1-2-3 with closures 3-0 (true), 0-2 and 1-3 (false).
        let text = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 2 1 1 0\nVERTEX_SE2 3 0 1 0\n\
                    EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 1 2 1 0 0 1 0 0 1 0 1\n\
                    EDGE_SE2 0 2 1 0 0 1 0 0 1 0 1\nEDGE_SE2 2 3 1 0 0 1 0 0 1 0 1\n\
                    EDGE_SE2 3 0 1 0 0 1 0 0 1 0 1\nEDGE_SE2 1 3 1 0 0 1 0 0 1 0 1\n";
        let p = crate::read_problem("p.g2o", text.as_bytes(), Some(crate::Format::G2o)).unwrap();
        let inliers = [true, true, false, true, true, false];
        assert_eq!(false_closure_ratio(&p, &inliers), Some(2.0));
        assert_eq!(false_closure_ratio(&p, &[true, true, false, true, false, false]), None);
        assert_eq!(crate::evaluation::loop_closures(&p), [(0, 2), (3, 0), (1, 3)]);
        let weights = [1.0, 1.0, 0.1, 1.0, 0.2, 0.9];
        let classes: Vec<(bool, Option<bool>)> =
            closure_classes(&p, &inliers, Some(&weights)).iter().map(|c| (c.true_edge, c.kept)).collect();
        assert_eq!(classes, [(false, Some(false)), (true, Some(false)), (false, Some(true))]);
        let plain: Vec<Option<bool>> = closure_classes(&p, &inliers, None).iter().map(|c| c.kept).collect();
        assert_eq!(plain, [None, None, None]);
    }

    #[test]
    fn half_right_rejections() {
        // Rejects edges 1 (false) and 2 (true); misses 4 (false).
        let c = classify(&[1.0, 0.1, 0.3, 1.0, 0.6], &[true, false, true, true, false]);
        assert_eq!((c.outlier_precision, c.outlier_recall, c.outlier_f1), (Some(0.5), Some(0.5), Some(0.5)));
        // Ranking 1 (F), 2 (T), 4 (F), ...: AP = (1/1 + 2/3) / 2.
        assert_eq!(c.outlier_ap, Some((1.0 + 2.0 / 3.0) / 2.0));
    }

    #[test]
    fn bad_weights_are_refused_naming_the_line() {
        let read = |text: &str| read_weights("w.csv", text.as_bytes(), 3);
        assert_eq!(read("edge,weight\n0,1\n1,0.25\n2,0\n").unwrap(), [1.0, 0.25, 0.0]);
        assert_eq!(read("2,1\n0,1\n1,1").unwrap(), [1.0, 1.0, 1.0], "any order");
        let e = read("0,1\n1,NaN\n2,1\n").unwrap_err();
        assert_eq!((e.line, e.reason.as_str()), (2, "the weight NaN of edge 1 is not in [0, 1]"));
        let e = read("0,1\n1,1.5\n2,1\n").unwrap_err();
        assert_eq!(e.to_string(), "w.csv:2: the weight 1.5 of edge 1 is not in [0, 1]");
        let e = read("0,1\n7,1\n2,1\n").unwrap_err();
        assert_eq!(e.to_string(), "w.csv:2: there is no edge 7: the problem has 3 (0 to 2)");
        let e = read("0,1\n1,1\n").unwrap_err();
        assert_eq!(e.to_string(), "w.csv: 2 weights for the problem's 3 edges (edge 2 has none)");
        let e = read("0,1\n0,1\n1,1\n2,1\n").unwrap_err();
        assert_eq!(e.to_string(), "w.csv:2: edge 0 has a weight already");
        let e = read("0;1\n").unwrap_err();
        assert_eq!(e.to_string(), "w.csv:1: '0;1' is not edge,weight");
        let e = read("a,1\n").unwrap_err();
        assert_eq!(e.to_string(), "w.csv:1: the edge 'a' is not an index");
    }

    #[test]
    fn inlier_sets_read_back_and_refuse_other_words() {
        let text = write_inliers(&[true, false, true]);
        assert_eq!(text, "1\n0\n1\n");
        assert_eq!(read_inliers("i.txt", text.as_bytes(), 3).unwrap(), [true, false, true]);
        assert_eq!(
            read_inliers("i.txt", b"1\n0\n", 3).unwrap_err().to_string(),
            "i.txt: 2 entries for the problem's 3 edges"
        );
        assert_eq!(
            read_inliers("i.txt", b"1\nyes\n1\n", 3).unwrap_err().to_string(),
            "i.txt:2: 'yes' is not 1 (true edge) or 0 (false edge)"
        );
    }
}
