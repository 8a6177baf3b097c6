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

#[test]
fn tenfold_damping_stays_off_zero_and_reaches_its_bound() {
    // Without the floor, lambda is 0 after 319 accepted steps from 1e-5, and no
    // number of rejections (x10 each) moves it from there.
    let mut lambda = 1e-5;
    for _ in 0..400 {
        (lambda, _) = Damping::Tenfold.after_accepted(lambda, 0.5);
    }
    assert_eq!(lambda, Damping::TENFOLD_LEAST);
    let mut rejected = 0;
    while lambda < Damping::TENFOLD_LARGEST && rejected < 100 {
        (lambda, _) = Damping::Tenfold.after_rejected(lambda, 2.0);
        rejected += 1;
    }
    assert_eq!(rejected, 35, "1e-30 to 1e5, ten at a time");
    // Nielsen's: a third at a perfect model, and rejections that grow 2x, 4x, 8x.
    assert_eq!(Damping::Nielsen.after_accepted(3.0, 1.0), (1.0, 2.0));
    assert_eq!(Damping::Nielsen.after_rejected(1.0, 2.0), (2.0, 4.0));
    assert_eq!(Damping::Nielsen.after_rejected(2.0, 4.0), (8.0, 8.0));
}

#[test]
fn tenfold_damping_stops_at_its_bound_where_no_step_lowers_the_cost() {
    // Every measurement exact: the cost is 0, each step is 0 and lowers nothing,
    // so lambda climbs from 1e-5 to GTSAM's 1e5 (ten factorisations, none accepted).
    let exact = problem(
        "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 2 1 1 0\n\
         EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 1 2 0 1 0 1 0 0 1 0 1\nEDGE_SE2 0 2 1 1 0 1 0 0 1 0 1\n",
    );
    for method in [Method::Huber, Method::Cauchy, Method::Dcs] {
        let r = solve(&exact, &Options::new(method)).report;
        assert_eq!((r.stop, r.chi2), (Stop::Converged, 0.0), "{method:?}");
        assert_eq!(r.iterations, 10, "{method:?}: factorisations at lambda 1e-5 to 1e4");
        assert!(r.trace.iter().all(|t| t.chi2 == 0.0), "{method:?}: {:?}", r.trace);
    }
}

// ---- the robust methods, on a Manhattan world with false loop closures ----

mod robust {
    use super::*;
    use crate::generate::outliers::{Corruption, Kind, corrupt};
    use crate::generate::{ManhattanConfig, manhattan};
    use crate::outliers::{OutlierScores, clean, outlier_scores};

    struct Case {
        problem: PoseGraph,
        inliers: Vec<bool>,
        clean_optimum: Estimate,
    }

    fn case(ratio: f64, kind: Kind) -> Case {
        let g = manhattan(&ManhattanConfig { poses: 400, seed: 5, ..ManhattanConfig::default() }).expect("generates");
        let c = Corruption { ratio, kind, group_size: 5, seed: 7 };
        let out = corrupt(&g.problem, &c, &mut |_| {}).expect("corrupts");
        let clean_optimum = solve(&clean(&out.problem, &out.inliers), &Options::new(Method::GaussNewton)).estimate;
        Case { problem: out.problem, inliers: out.inliers, clean_optimum }
    }

    fn scores(c: &Case, s: &Solution) -> OutlierScores {
        let estimate = Named { name: "posterior", estimate: &s.estimate };
        let clean = Named { name: "clean optimum", estimate: &c.clean_optimum };
        outlier_scores(&c.problem, estimate, &c.inliers, Some(clean), s.report.weights.as_deref()).expect("scores")
    }

    #[test]
    fn robust_methods_survive_where_least_squares_fails() {
        let c = case(0.3, Kind::Random);
        let gn = solve(&c.problem, &Options::new(Method::GaussNewton));
        assert!(gn.report.weights.is_none(), "least squares declares no weights");
        let plain = scores(&c, &gn);
        assert!(plain.chi2_inliers_ratio.unwrap() > 10.0, "{plain:?}");
        for method in [Method::Huber, Method::Cauchy, Method::Dcs, Method::GncTls] {
            let s = solve(&c.problem, &Options::new(method));
            let w = s.report.weights.as_deref().expect("weights");
            assert_eq!(w.len(), c.inliers.len());
            assert!(w.iter().all(|w| (0.0..=1.0).contains(w)), "{method:?}");
            // Odometry is trusted: the edges between consecutive poses keep weight 1.
            let PoseGraph::Planar(g) = &c.problem else { unreachable!("2D") };
            for (e, w) in g.pose_edges.iter().zip(w) {
                if e.from.abs_diff(e.to) == 1 {
                    assert_eq!(*w, 1.0, "{method:?}");
                }
            }
            let o = scores(&c, &s);
            // The reported chi2 is the problem's own, of the estimate returned.
            assert_eq!(s.report.chi2, scored(&c.problem, &s.estimate));
            assert!(o.chi2_inliers < plain.chi2_inliers, "{method:?}: {o:?} against {plain:?}");
            if matches!(method, Method::Dcs | Method::GncTls) {
                // Every false closure found, hardly a true one lost, and the clean optimum reached.
                assert_eq!(o.classification.outlier_recall, Some(1.0), "{method:?}: {o:?}");
                assert!(o.classification.outlier_precision.unwrap() >= 0.95, "{method:?}: {o:?}");
                assert!(o.mse_xy_clean.unwrap() < 1e-3, "{method:?}: {o:?}");
            }
        }
    }

    #[test]
    fn gnc_rejects_a_group_of_mutually_consistent_closures() {
        let c = case(0.1, Kind::Group);
        let s = solve(&c.problem, &Options::new(Method::GncTls));
        let o = scores(&c, &s);
        assert_eq!(o.classification.outlier_recall, Some(1.0), "{o:?}");
        assert!(o.mse_xy_clean.unwrap() < 1e-3, "{o:?}");
    }

    /// The Gauss-Newton step of `normal` filled at `values`, in vertex order
    /// (two patterns number the blocks apart).
    fn step_in_vertex_order(
        normal: &mut Normal<'_, crate::graph::Planar, 3, 2>,
        values: &[Value<crate::graph::Planar>],
    ) -> Vec<f64> {
        normal.fill(values);
        normal.system.solve().expect("solves");
        let (layout, x) = (&normal.system.layout, normal.system.step());
        let blocks = layout.block_of.iter().filter(|&&b| b != NONE);
        blocks.flat_map(|&b| x[layout.start[b as usize]..][..layout.size[b as usize]].to_vec()).collect()
    }

    #[test]
    fn weightless_edges_leave_the_pattern_and_the_step_unchanged() {
        let c = case(0.3, Kind::Random);
        let PoseGraph::Planar(g) = &c.problem else { unreachable!("2D") };
        let fixed = fixed_vertices(g);
        let mut normal = Normal::<_, 3, 2>::new(g, &fixed, Weights::new(g)).expect("system");
        // Each false closure weightless, one true closure at half weight.
        let half = c.inliers.iter().zip(&g.pose_edges).position(|(&i, e)| i && e.from.abs_diff(e.to) > 1).unwrap();
        normal.scale = c.inliers.iter().map(|&i| if i { 1.0 } else { 0.0 }).collect();
        normal.scale[half] = 0.5;
        let step = |normal: &mut Normal<'_, _, 3, 2>| step_in_vertex_order(normal, &g.vertices.values);
        let full = step(&mut normal);
        let (entries, factor) = (normal.system.values.len(), normal.system.factor_len());
        normal.leave_out_weightless().expect("builds");
        let lean = step(&mut normal);
        assert!(normal.system.values.len() < entries && normal.system.factor_len() < factor);
        let scale = full.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        assert!(full.iter().zip(&lean).all(|(a, b)| (a - b).abs() <= 1e-9 * scale), "the same system");
        // A weight back above 0 puts its edge back in the pattern.
        let back = c.inliers.iter().position(|&i| !i).unwrap();
        normal.scale[back] = 0.25;
        normal.leave_out_weightless().expect("builds");
        let with_one = step(&mut normal);
        let mut reference = Normal::<_, 3, 2>::new(g, &fixed, Weights::new(g)).expect("system");
        reference.scale = normal.scale.clone();
        let expected = step(&mut reference);
        assert!(expected.iter().zip(&with_one).all(|(a, b)| (a - b).abs() <= 1e-9 * scale));
        assert!(expected.iter().zip(&lean).any(|(a, b)| (a - b).abs() > 1e-6 * scale), "the edge counts");
    }

    #[test]
    fn weightless_landmark_edges_leave_the_pattern_too() {
        let p = problem(PROBLEM_2D);
        let PoseGraph::Planar(g) = &p else { unreachable!("2D") };
        let fixed = fixed_vertices(g);
        let step = |normal: &mut Normal<'_, _, 3, 2>| step_in_vertex_order(normal, &g.vertices.values);
        // Every tenth landmark observation weightless.
        let poses = g.pose_edges.len();
        let scale: Vec<f64> =
            (0..poses + g.landmark_edges.len()).map(|k| if k >= poses && k % 10 == 0 { 0.0 } else { 1.0 }).collect();
        let mut full = Normal::<_, 3, 2>::new(g, &fixed, Weights::new(g)).expect("system");
        full.scale.clone_from(&scale);
        let expected = step(&mut full);
        let mut lean = Normal::<_, 3, 2>::new(g, &fixed, Weights::new(g)).expect("system");
        lean.scale = scale;
        lean.leave_out_weightless().expect("builds");
        assert!(lean.system.values.len() < full.system.values.len());
        let got = step(&mut lean);
        let size = expected.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        assert!(expected.iter().zip(&got).all(|(a, b)| (a - b).abs() <= 1e-9 * size), "the same system");
    }

    #[test]
    fn the_kernel_width_is_the_callers() {
        let c = case(0.3, Kind::Random);
        // A width beyond every residual: nothing is down-weighted, so GNC-TLS
        // and Huber are both least squares on the robust methods' error (the
        // SE(2) logarithm), and Huber's weights are all 1. Both at one
        // tolerance: Huber's default is GTSAM's (1e-5 relative), GNC's 1e-6.
        let wide = |method| Options {
            kernel_width: Some(1e9),
            relative_tolerance: 1e-6,
            absolute_tolerance: 1e-9,
            ..Options::new(method)
        };
        let tls = solve(&c.problem, &wide(Method::GncTls));
        assert!(tls.report.weights.as_deref().unwrap().iter().all(|&w| w == 1.0));
        let huber = solve(&c.problem, &wide(Method::Huber));
        assert!(huber.report.weights.as_deref().unwrap().iter().all(|&w| w == 1.0));
        let near = |a: f64, b: f64, tolerance: f64| (a - b).abs() <= tolerance * b;
        assert!(near(tls.report.chi2, huber.report.chi2, 1e-8), "{} {}", tls.report.chi2, huber.report.chi2);
        // Its minimum is g2o's (LM's) only nearly: every false closure kept at
        // full weight leaves residuals where the two errors part (5.05e-5 of
        // chi2 apart here; 2e-10 on the clean problem).
        let lm = solve(&c.problem, &Options::new(Method::LevenbergMarquardt));
        assert!(near(tls.report.chi2, lm.report.chi2, 1e-3), "{} {}", tls.report.chi2, lm.report.chi2);
        // A narrow one rejects more than the default.
        let rejected = |s: &Solution| s.report.weights.as_deref().unwrap().iter().filter(|&&w| w < 0.5).count();
        let narrow = solve(&c.problem, &Options { kernel_width: Some(0.5), ..Options::new(Method::GncTls) });
        let default = solve(&c.problem, &Options::new(Method::GncTls));
        assert!(rejected(&narrow) > rejected(&default), "{} {}", rejected(&narrow), rejected(&default));
    }
}

/// One Gauss-Seidel sweep by hand, each vertex relaxed twice from the same
/// values: with the residuals the objective kept, and with none kept (every
/// residual computed at the vertex). The two must be the same to the bit,
/// which holds only where a kept residual is taken at an edge's lower end
/// (at the upper one, the lower end has moved since it was kept).
fn kept_residuals_relax_as_computed_ones<S: Linearize<P, L>, const P: usize, const L: usize>(g: &Graph<S>) -> usize {
    let weights = Weights::new(g);
    let fixed = fixed_vertices(g);
    let incidence = g.incidence();
    let mut values = g.vertices.values.clone();
    let mut kept = Vec::new();
    for sweep in 0..3 {
        let objective = weights.objective_keeping(g, &values, &mut kept);
        assert_eq!(objective.to_bits(), weights.objective(g, &values).to_bits(), "sweep {sweep}: the same objective");
        assert_eq!(kept.len(), g.pose_edges.len(), "one kept residual per pose-pose edge");
        for v in 0..values.len() {
            if fixed[v] {
                continue;
            }
            let with = relax_vertex(g, &weights, &values, &kept, v, incidence.at(v));
            let without = relax_vertex(g, &weights, &values, &[], v, incidence.at(v));
            assert_eq!(format!("{with:?}"), format!("{without:?}"), "sweep {sweep}, vertex {v}");
            values[v] = with;
        }
    }
    // The sweeps moved the vertices (else the stale residuals would not show).
    values.iter().zip(&g.vertices.values).filter(|(a, b)| format!("{a:?}") != format!("{b:?}")).count()
}

/// A small graph with loop closures both ways (`3 1` is taken at its
/// `to` end, vertex 1, which is not fixed), an edge to itself, and, when
/// `indefinite`, an information matrix that the solvers project (the
/// objective's other path).
fn closures(indefinite: bool) -> String {
    let last = if indefinite { "EDGE_SE2 1 3 1.9 0 0 10 0 0 -1 0 10\n" } else { "" };
    format!(
        "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1.1 0.1 0.2\nVERTEX_SE2 2 2.0 0.3 0.1\nVERTEX_SE2 3 2.9 -0.2 -0.3\n\
         EDGE_SE2 0 1 1 0 0 100 0 0 100 0 400\nEDGE_SE2 1 2 1 0 0 100 0 0 100 0 400\n\
         EDGE_SE2 2 3 1 0 0 100 0 0 100 0 400\nEDGE_SE2 3 0 -3 0 0 50 0 0 50 0 200\n\
         EDGE_SE2 2 0 -2 0.1 0 50 0 0 50 0 200\nEDGE_SE2 3 1 -1.9 0.2 0.1 50 0 0 50 0 200\n\
         EDGE_SE2 3 3 0 0 0.1 10 0 0 10 0 10\n{last}"
    )
}

#[test]
fn gauss_seidel_takes_kept_residuals_only_where_they_still_hold() {
    // The golden problems (poses and landmarks), and the small graph with and without a projected matrix.
    for text in [PROBLEM_2D.to_owned(), PROBLEM_3D.to_owned(), closures(false), closures(true)] {
        let moved = match problem(&text) {
            PoseGraph::Planar(g) => kept_residuals_relax_as_computed_ones(&g),
            PoseGraph::Spatial(g) => kept_residuals_relax_as_computed_ones(&g),
        };
        assert!(moved > 2, "{moved} vertices moved");
    }
    let PoseGraph::Planar(g) = problem(&closures(true)) else { unreachable!("2D") };
    assert_eq!(Weights::new(&g).projected, 1, "the indefinite matrix is projected");
    // Projected once, counted per edge.
    let twice = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 2 2 0 0\n\
                 EDGE_SE2 0 1 1 0 0 1 0 0 -1 0 1\nEDGE_SE2 1 2 1 0 0 1 0 0 1 0 1\nEDGE_SE2 0 2 2 0 0 1 0 0 -1 0 1\n";
    let PoseGraph::Planar(g) = problem(twice) else { unreachable!("2D") };
    let w = Weights::<3, 2>::new(&g);
    assert_eq!(w.projected, 2, "two edges share the indefinite matrix");
    assert_eq!(w.pose(&g.pose_edges[0]), w.pose(&g.pose_edges[2]), "and its projection");
}

/// 25 Gauss-Seidel sweeps that compute every residual where they relax (as
/// the solver did before it kept them), keeping the lowest objective's values.
fn plain_sweeps<S: Linearize<P, L>, const P: usize, const L: usize>(g: &Graph<S>) -> String {
    let weights = Weights::new(g);
    let fixed = fixed_vertices(g);
    let incidence = g.incidence();
    let mut values = g.vertices.values.clone();
    let (mut best, mut lowest) = (values.clone(), weights.objective(g, &values));
    for _ in 0..25 {
        for v in (0..values.len()).filter(|&v| !fixed[v]) {
            values[v] = relax_vertex(g, &weights, &values, &[], v, incidence.at(v));
        }
        let objective = weights.objective(g, &values);
        if objective < lowest {
            (best, lowest) = (values.clone(), objective);
        }
    }
    format!("{best:?}")
}

/// The solver's Gauss-Seidel, which keeps residuals, gives the plain sweeps' values to the bit.
#[test]
fn gauss_seidel_with_kept_residuals_gives_its_plain_sweeps_values() {
    let mut options = Options::new(Method::GaussSeidel);
    options.max_iterations = 25;
    // Negative tolerances: no sweep stops it early.
    (options.relative_tolerance, options.absolute_tolerance) = (-1.0, -1.0);
    for text in [PROBLEM_2D.to_owned(), PROBLEM_3D.to_owned(), closures(false), closures(true)] {
        let p = problem(&text);
        let solved = solve(&p, &options);
        assert_eq!(solved.report.iterations, 25);
        let (want, got) = match (&p, &solved.estimate) {
            (PoseGraph::Planar(g), Estimate::Planar(e)) => (plain_sweeps(g), format!("{:?}", e.values)),
            (PoseGraph::Spatial(g), Estimate::Spatial(e)) => (plain_sweeps(g), format!("{:?}", e.values)),
            _ => unreachable!("one dimension"),
        };
        assert_eq!(got, want);
    }
}
