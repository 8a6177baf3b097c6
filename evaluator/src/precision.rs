//! How precisely a posterior was written, and what that costs its chi2.
//!
//! A file written with 6 significant digits (GTSAM's `writeG2o`, C's `%g`)
//! cannot hold the optimum: rounding every coordinate moves the map off the
//! minimum, and on problems with very precise edges chi2 rises visibly (on
//! the shared ring of 434 poses, by 0.16 %). The server says so, with the
//! chi2 the same map would likely have had at full precision: the lowest chi2
//! within the rounding of each written position, found by a few Gauss-Newton
//! steps from the posterior whose positions are then held to within half a
//! unit of the last written digit (rotations, rounded as well, are left as
//! the steps put them).

use nalgebra::SVector;

use crate::EvalError;
use crate::chi2::chi2;
use crate::evaluation::match_estimate;
use crate::graph::{Estimate, Graph, PoseGraph, Space, Value, Vertices};
use crate::solve::{Method, Options, solve_from};

/// At most this many significant digits is "few": a full-precision writer
/// (Rust's shortest round trip, `%.17g`) needs 15 to 17 for almost every
/// number, a writer of floats 9, `%g` 6.
pub const FEW_DIGITS: u32 = 8;

/// How many vertices [`position_digits`] looks at: a writer writes every
/// number alike, so the first few thousand tell.
const SAMPLE: usize = 4000;

/// The significant digits that `v` needs to be read back exactly (1 to 17).
pub fn digits(v: f64) -> u32 {
    if v == 0.0 || !v.is_finite() {
        return 1;
    }
    (1..17).find(|&d| format!("{:.*e}", (d - 1) as usize, v).parse::<f64>() == Ok(v)).unwrap_or(17)
}

/// The most significant digits any position coordinate of the estimate
/// needs (of its first few thousand vertices): what its writer wrote.
/// Positions only: a rotation is normalised when it is read, which the
/// written digits do not survive.
pub fn position_digits(estimate: &Estimate) -> u32 {
    fn most<S: Space>(v: &Vertices<S>, coordinates: impl Fn(&Value<S>) -> Vec<f64>) -> u32 {
        let mut most = 1;
        for value in v.values.iter().take(SAMPLE) {
            for c in coordinates(value) {
                most = most.max(digits(c));
                if most > FEW_DIGITS {
                    return most;
                }
            }
        }
        most
    }
    match estimate {
        Estimate::Planar(v) => most(v, |x| match x {
            Value::Pose(p) => p.translation.vector.iter().copied().collect(),
            Value::Landmark(l) => l.iter().copied().collect(),
        }),
        Estimate::Spatial(v) => most(v, |x| match x {
            Value::Pose(p) => p.translation.vector.iter().copied().collect(),
            Value::Landmark(l) => l.iter().copied().collect(),
        }),
    }
}

/// Holds each coordinate of `refined` to within half a unit of the last of
/// `digits` significant digits of the `written` one.
fn hold<const D: usize>(written: &SVector<f64, D>, refined: &mut SVector<f64, D>, digits: u32) {
    for (w, r) in written.iter().zip(refined.iter_mut()) {
        let half = if *w == 0.0 { 0.0 } else { 0.5 * 10f64.powi(w.abs().log10().floor() as i32 - (digits as i32 - 1)) };
        *r = r.clamp(w - half, w + half);
    }
}

/// The chi2 that `posterior`, written with `digits` significant digits,
/// would likely have had at full precision (see the module's comment).
pub fn chi2_at_full_precision(problem: &PoseGraph, posterior: &Estimate, digits: u32) -> Result<f64, EvalError> {
    fn held<S: Space>(
        g: &Graph<S>,
        written: &Vertices<S>,
        refined: &Vertices<S>,
        hold_value: impl Fn(&Value<S>, &mut Value<S>),
    ) -> Result<f64, EvalError> {
        let written = match_estimate("posterior", g, written).map_err(EvalError::Mismatch)?;
        let mut values = refined.values.clone();
        for (w, r) in written.iter().zip(values.iter_mut()) {
            hold_value(w, r);
        }
        Ok(chi2(g, &values).total)
    }
    let options = Options { max_iterations: 3, ..Options::new(Method::GaussNewton) };
    let refined = solve_from(problem, posterior, &options)?.estimate;
    match (problem, posterior, &refined) {
        (PoseGraph::Planar(g), Estimate::Planar(w), Estimate::Planar(r)) => held(g, w, r, |w, r| match (w, r) {
            (Value::Pose(w), Value::Pose(r)) => hold(&w.translation.vector, &mut r.translation.vector, digits),
            (Value::Landmark(w), Value::Landmark(r)) => hold(w, r, digits),
            _ => {}
        }),
        (PoseGraph::Spatial(g), Estimate::Spatial(w), Estimate::Spatial(r)) => held(g, w, r, |w, r| match (w, r) {
            (Value::Pose(w), Value::Pose(r)) => hold(&w.translation.vector, &mut r.translation.vector, digits),
            (Value::Landmark(w), Value::Landmark(r)) => hold(w, r, digits),
            _ => {}
        }),
        _ => Err(EvalError::Mismatch(crate::ParseError::new("posterior", 0, "its dimension is not the problem's"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::formats::write_estimate;
    use crate::generate::{ManhattanConfig, manhattan, se2_information};
    use crate::read_estimate;
    use crate::solve::solve;

    /// Every number of a g2o estimate's vertex lines, rewritten with 6 significant digits (as `%g` does).
    fn six_digits(text: &str) -> String {
        let line = |l: &str| {
            let mut words = l.split_whitespace();
            let head: Vec<&str> = words.by_ref().take(2).collect();
            let rest: Vec<String> =
                words.map(|w| w.parse::<f64>().map_or_else(|_| w.to_owned(), |v| format!("{v:.5e}"))).collect();
            format!("{} {}", head.join(" "), rest.join(" "))
        };
        text.lines().map(line).collect::<Vec<_>>().join("\n")
    }

    #[test]
    fn a_six_digit_optimum_is_told_and_its_full_precision_chi2_found_again() {
        // Precise edges, so that 6 digits visibly raise chi2.
        let config =
            ManhattanConfig { poses: 200, seed: 11, information: se2_information(0.002, 0.001), ..Default::default() };
        let problem = manhattan(&config).unwrap().problem;
        let optimum = solve(&problem, &Options::new(Method::GaussNewton)).estimate;
        assert!(position_digits(&optimum) > FEW_DIGITS, "a solver's own numbers are full precision");
        let rounded = read_estimate("six.g2o", six_digits(&write_estimate(&optimum)).as_bytes(), None).unwrap();
        assert_eq!(position_digits(&rounded), 6);
        let chi2_of = |e: &Estimate| match (&problem, e) {
            (PoseGraph::Planar(g), Estimate::Planar(v)) => chi2(g, &match_estimate("e", g, v).unwrap()).total,
            _ => unreachable!("a planar problem"),
        };
        let (best, coarse) = (chi2_of(&optimum), chi2_of(&rounded));
        assert!(coarse > best * (1.0 + 1e-6), "6 digits cost chi2 here: {coarse} against {best}");
        let full = chi2_at_full_precision(&problem, &rounded, 6).unwrap();
        assert!(full >= best * (1.0 - 1e-9) && full < coarse, "{best} <= {full} < {coarse}");
        assert!(
            full - best < 0.1 * (coarse - best),
            "most of the rounding's cost is found again: {best} {full} {coarse}"
        );
    }

    #[test]
    fn digits_are_what_a_number_needs_to_read_back() {
        assert_eq!(digits(0.0), 1);
        assert_eq!(digits(1.5), 2);
        assert_eq!(digits(438.736), 6);
        assert_eq!(digits(-1.23456e-7), 6);
        assert_eq!(digits(0.1), 1);
        assert_eq!(digits(std::f64::consts::PI), 16);
        assert!(digits(1.0 / 3.0) >= 16);
    }
}
