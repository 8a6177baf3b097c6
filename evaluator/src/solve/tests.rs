//! The solvers on the generated landmark problems, whose g2o Gauss-Newton
//! results are in tests/golden/peers.json, and on edge cases.

use super::*;
use crate::{Named, evaluate, read_estimate, read_problem};

const PROBLEM_2D: &str = include_str!("../../tests/golden/landmarks2d_problem.g2o");
const PROBLEM_3D: &str = include_str!("../../tests/golden/landmarks3d_problem.g2o");
/// g2o's chi2 after 30 Gauss-Newton iterations (tests/golden/peers.json).
const G2O_GN_2D: f64 = 627.798365252;
const G2O_GN_3D: f64 = 560.614499907;

fn problem(text: &str) -> PoseGraph {
    read_problem("p", text.as_bytes(), None).expect("parses")
}

/// chi2 of an estimate as the metrics compute it.
fn scored(p: &PoseGraph, e: &Estimate) -> f64 {
    evaluate(p, Named { name: "e", estimate: e }, None, None).expect("scores").chi2.total
}

#[test]
fn gauss_newton_and_levenberg_marquardt_reach_g2os_minimum() {
    for (text, g2o) in [(PROBLEM_2D, G2O_GN_2D), (PROBLEM_3D, G2O_GN_3D)] {
        let p = problem(text);
        for method in [Method::GaussNewton, Method::LevenbergMarquardt] {
            let s = solve(&p, &Options::new(method));
            let r = &s.report;
            assert!(r.converged, "{method:?}: {:?}", r.stop);
            assert!(r.chi2 <= g2o * (1.0 + 1e-9), "{method:?}: {} vs g2o {g2o}", r.chi2);
            assert!((r.chi2 - g2o).abs() < 1e-6 * g2o, "{method:?}: {} vs g2o {g2o}", r.chi2);
            // The reported chi2 is the chi2 of the returned estimate, by the metrics' definition.
            assert_eq!(r.chi2, scored(&p, &s.estimate));
            assert_eq!(r.trace[0].chi2, r.chi2_initial);
            assert_eq!(r.trace.last().map(|t| t.chi2), Some(r.chi2));
            assert!(r.trace.windows(2).all(|w| w[1].seconds >= w[0].seconds));
        }
    }
}

#[test]
fn levenberg_marquardt_never_accepts_an_increase() {
    let p = problem(PROBLEM_3D);
    let s = solve(&p, &Options::new(Method::LevenbergMarquardt));
    assert!(s.report.trace.windows(2).all(|w| w[1].chi2 <= w[0].chi2), "{:?}", s.report.trace);
}

#[test]
fn gauss_seidel_relaxes_towards_the_minimum() {
    let p = problem(PROBLEM_2D);
    let mut options = Options::new(Method::GaussSeidel);
    options.max_iterations = 200;
    let s = solve(&p, &options);
    let r = &s.report;
    assert!(r.chi2 < 0.1 * r.chi2_initial, "{} from {}", r.chi2, r.chi2_initial);
    assert!(r.chi2 >= G2O_GN_2D * (1.0 - 1e-9), "no lower than the minimum");
    assert_eq!(r.chi2, scored(&p, &s.estimate));
}

#[test]
fn limits_and_failures_are_reported() {
    let p = problem(PROBLEM_2D);
    let mut options = Options::new(Method::GaussNewton);
    options.max_iterations = 1;
    let r = solve(&p, &options).report;
    assert_eq!((r.stop, r.converged, r.iterations), (Stop::MaxIterations, false, 1));

    options.max_iterations = 100;
    options.time_limit = Some(Duration::ZERO);
    assert_eq!(solve(&p, &options).report.stop, Stop::TimeLimit);

    // Pose 2 has no edge: nothing determines it, the normal equations are singular.
    let loose = problem("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 2 5 5 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n");
    let r = solve(&loose, &Options::new(Method::GaussNewton)).report;
    assert_eq!((r.stop, r.converged), (Stop::LinearSolveFailed, false));
}

#[test]
fn the_gauge_is_held_by_fix_or_the_first_pose() {
    let text = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1.2 0.1 0.1\nVERTEX_SE2 2 2.1 0 0\n\
                EDGE_SE2 0 1 1 0 0 10 0 0 10 0 10\nEDGE_SE2 1 2 1 0 0 10 0 0 10 0 10\n";
    for (extra, held) in [("", 0u64), ("FIX 2\n", 2)] {
        let p = problem(&format!("{text}{extra}"));
        let s = solve(&p, &Options::new(Method::GaussNewton));
        let (Estimate::Planar(after), PoseGraph::Planar(g)) = (&s.estimate, &p) else { panic!("2D") };
        let ix = g.vertices.index_of(held).expect("vertex") as usize;
        assert_eq!(after.values[ix], g.vertices.values[ix], "vertex {held} held");
        assert!(s.report.chi2 < 1e-12, "{}", s.report.chi2);
    }
}

#[test]
fn solving_from_another_start_uses_it() {
    let p = problem(PROBLEM_2D);
    let truth = read_estimate("t", include_bytes!("../../tests/golden/landmarks2d_truth.g2o"), None).expect("truth");
    let s = solve_from(&p, &truth, &Options::new(Method::GaussNewton)).expect("same ids");
    assert_eq!(s.report.chi2_initial, scored(&p, &truth));
    assert!((s.report.chi2 - G2O_GN_2D).abs() < 1e-6 * G2O_GN_2D);
}
