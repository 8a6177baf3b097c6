//! The generators: determinism, counts after a round trip through g2o text,
//! the degree knob, and chi2 of the truth against the noise that was drawn.

use nalgebra::{Matrix2, Matrix3, Matrix6, SMatrix, SVector};

use super::*;
use crate::formats::{write_estimate, write_problem};
use crate::geometry::compact_quaternion;
use crate::graph::{Graph, Planar, Space, Spatial, Value, Vertices, se2_residual};
use crate::{Format, read_estimate, read_problem};

fn planar(g: &Generated) -> (&Graph<Planar>, &Vertices<Planar>) {
    match (&g.problem, &g.truth) {
        (PoseGraph::Planar(p), Estimate::Planar(t)) => (p, t),
        _ => unreachable!("a 2D generator"),
    }
}

fn spatial(g: &Generated) -> (&Graph<Spatial>, &Vertices<Spatial>) {
    match (&g.problem, &g.truth) {
        (PoseGraph::Spatial(p), Estimate::Spatial(t)) => (p, t),
        _ => unreachable!("a 3D generator"),
    }
}

fn pose<S: Space>(v: &Value<S>) -> S::Pose {
    match v {
        Value::Pose(x) => *x,
        Value::Landmark(_) => unreachable!("a pose"),
    }
}

fn point<S: Space>(v: &Value<S>) -> S::Point {
    match v {
        Value::Landmark(l) => *l,
        Value::Pose(_) => unreachable!("a landmark"),
    }
}

fn bytes(g: &Generated) -> (String, String) {
    (write_problem(&g.problem), write_estimate(&g.truth))
}

fn small_manhattan(seed: u64) -> ManhattanConfig {
    ManhattanConfig { poses: 400, seed, ..ManhattanConfig::default() }
}

fn small_sphere(seed: u64) -> SphereConfig {
    SphereConfig { poses: 400, seed, ..SphereConfig::default() }
}

fn small_landmarks(seed: u64) -> LandmarksConfig {
    LandmarksConfig { poses: 400, landmarks: 40, seed, ..LandmarksConfig::default() }
}

fn all_small(seed: u64) -> Vec<(&'static str, Generated)> {
    vec![
        ("manhattan", manhattan(&small_manhattan(seed)).expect("manhattan")),
        ("sphere", sphere(&small_sphere(seed)).expect("sphere")),
        ("landmarks", landmarks(&small_landmarks(seed)).expect("landmarks")),
    ]
}

#[test]
fn same_seed_same_bytes_other_seed_other_bytes() {
    for ((name, a), (_, b)) in all_small(7).iter().zip(all_small(7).iter()) {
        assert_eq!(bytes(a), bytes(b), "{name}: same seed, same bytes");
    }
    for ((name, a), (_, c)) in all_small(7).iter().zip(all_small(8).iter()) {
        let (pa, ta) = bytes(a);
        let (pc, tc) = bytes(c);
        assert_ne!(pa, pc, "{name}: another seed, another problem");
        // The sphere's truth is the same spiral for every seed; the walks differ.
        if *name != "sphere" {
            assert_ne!(ta, tc, "{name}: another seed, another truth");
        }
    }
}

#[test]
fn written_files_read_back_with_the_same_counts_and_chi2() {
    for (name, g) in all_small(3) {
        let (problem_text, truth_text) = bytes(&g);
        let problem = read_problem("p.g2o", problem_text.as_bytes(), Some(Format::G2o)).expect("problem reads");
        let truth = read_estimate("t.g2o", truth_text.as_bytes(), Some(Format::G2o)).expect("truth reads");
        let s = g.summary();
        let back = crate::problem_stats(&problem);
        assert_eq!((back.poses, back.landmarks, back.edges), (s.poses, s.landmarks, s.edges), "{name}");
        assert_eq!(back.loop_closure_edges, s.loop_closure_edges, "{name}");
        assert_eq!(truth.len(), s.poses + s.landmarks, "{name}");
        assert!(!truth_text.contains("EDGE"), "{name}: the truth file is vertices only");
        let chi2_back = match (&problem, &truth) {
            (PoseGraph::Planar(p), Estimate::Planar(t)) => chi2(p, &t.values).total,
            (PoseGraph::Spatial(p), Estimate::Spatial(t)) => chi2(p, &t.values).total,
            _ => unreachable!("same dimension"),
        };
        let rel = (chi2_back - s.chi2_truth).abs() / s.chi2_truth;
        assert!(rel < 1e-9, "{name}: chi2 truth {} in memory, {chi2_back} after writing", s.chi2_truth);
    }
}

#[test]
fn chi2_of_the_truth_is_the_drawn_noise() {
    for (name, g) in all_small(11) {
        let s = g.summary();
        let rel = (s.chi2_truth - g.noise_chi2).abs() / g.noise_chi2;
        assert!(rel < 1e-9, "{name}: chi2 truth {} but sum n^T Omega n = {}", s.chi2_truth, g.noise_chi2);
    }
}

#[test]
fn chi2_of_the_truth_is_close_to_the_dimensions_on_large_problems() {
    let big = [
        ("manhattan", manhattan(&ManhattanConfig { poses: 10_000, seed: 1, ..Default::default() })),
        ("sphere", sphere(&SphereConfig { poses: 2500, seed: 1, ..Default::default() })),
        ("landmarks", landmarks(&LandmarksConfig { poses: 5000, landmarks: 500, seed: 1, ..Default::default() })),
    ];
    for (name, g) in big {
        let g = g.expect("generates");
        let s = g.summary();
        let ratio = s.chi2_truth / s.dimensions as f64;
        // The standard deviation of the ratio is sqrt(2 / dimensions): below 1% here.
        assert!((ratio - 1.0).abs() < 0.03, "{name}: chi2_truth / dimensions = {ratio} ({s:?})");
        assert!(s.chi2_initial > s.chi2_truth, "{name}: dead reckoning is worse than the truth");
    }
}

/// Residual covariance at the truth over many edges, against the declared one.
fn check_covariance<const N: usize>(name: &str, residuals: &[SVector<f64, N>], information: &SMatrix<f64, N, N>) {
    let declared = information.try_inverse().expect("invertible");
    let mut sample = SMatrix::<f64, N, N>::zeros();
    for e in residuals {
        sample += e * e.transpose();
    }
    sample /= residuals.len() as f64;
    for i in 0..N {
        for j in 0..N {
            let scale = (declared[(i, i)] * declared[(j, j)]).sqrt();
            let diff = (sample[(i, j)] - declared[(i, j)]) / scale;
            assert!(
                diff.abs() < 0.05,
                "{name}: covariance ({i},{j}) sample {} declared {}",
                sample[(i, j)],
                declared[(i, j)]
            );
        }
    }
}

#[test]
fn full_information_matrices_give_residuals_with_their_covariance() {
    // Correlated x-y-theta noise in 2D.
    let info2 = {
        let a = Matrix3::new(10.0, 0.0, 0.0, 4.0, 8.0, 0.0, -3.0, 2.0, 30.0);
        a * a.transpose()
    };
    let cfg = ManhattanConfig {
        poses: 5000,
        seed: 5,
        information: info2,
        loop_closures: LoopClosures::AvgDegree { avg_degree: 6.0, min_radius: 0 },
        ..Default::default()
    };
    let g = manhattan(&cfg).expect("manhattan");
    let s = g.summary();
    assert!((s.chi2_truth - g.noise_chi2).abs() < 1e-9 * g.noise_chi2);
    let (p, t) = planar(&g);
    let at = |i: u32| pose(&t.values[i as usize]);
    let residuals: Vec<_> = p.pose_edges.iter().map(|e| se2_residual(&at(e.from), &at(e.to), &e.measurement)).collect();
    assert!(p.pose_edges.iter().all(|e| *p.information(e) == info2), "every edge declares the given matrix");
    check_covariance::<3>("manhattan", &residuals, &info2);

    // Correlated 6x6 in 3D.
    let info3 = {
        let mut a = Matrix6::<f64>::identity() * 20.0;
        a[(1, 0)] = 5.0;
        a[(4, 2)] = -6.0;
        a[(5, 3)] = 7.0;
        a[(3, 3)] = 40.0;
        a[(4, 4)] = 35.0;
        a[(5, 5)] = 45.0;
        a * a.transpose()
    };
    let g = sphere(&SphereConfig { poses: 3000, seed: 2, information: info3, ..Default::default() }).expect("sphere");
    let (p, t) = spatial(&g);
    let at = |i: u32| pose(&t.values[i as usize]);
    let residuals: Vec<_> = p
        .pose_edges
        .iter()
        .map(|e| {
            // g2o's EDGE_SE3:QUAT residual, written out: D = Z^-1 (X_i^-1 X_j), [t(D); q(D).xyz], w >= 0.
            let d = e.measurement.inv_mul(&at(e.from).inv_mul(&at(e.to)));
            let q = compact_quaternion(&d.rotation);
            let t = d.translation.vector;
            SVector::<f64, 6>::new(t[0], t[1], t[2], q[0], q[1], q[2])
        })
        .collect();
    check_covariance::<6>("sphere", &residuals, &info3);
    let s = g.summary();
    assert!((s.chi2_truth - g.noise_chi2).abs() < 1e-9 * g.noise_chi2);

    // Correlated landmark noise.
    let info_l = Matrix2::new(200.0, 60.0, 60.0, 100.0);
    let cfg =
        LandmarksConfig { poses: 4000, landmarks: 400, seed: 4, landmark_information: info_l, ..Default::default() };
    let g = landmarks(&cfg).expect("landmarks");
    let (p, t) = planar(&g);
    let residuals: Vec<_> = p
        .landmark_edges
        .iter()
        .map(|e| {
            let (Value::Pose(x), Value::Landmark(l)) = (t.values[e.pose as usize], t.values[e.landmark as usize])
            else {
                unreachable!("pose and landmark")
            };
            x.inverse_transform_vector(&(l - x.translation.vector)) - e.measurement
        })
        .collect();
    check_covariance::<2>("landmarks", &residuals, &info_l);
}

#[test]
fn the_degree_knob_sets_the_average_degree() {
    for (poses, degree) in [(1000, 3.0), (1000, 6.0), (1000, 12.0), (300, 20.0), (300, 3.0)] {
        let cfg = ManhattanConfig {
            poses,
            seed: 9,
            loop_closures: LoopClosures::AvgDegree { avg_degree: degree, min_radius: 0 },
            ..Default::default()
        };
        let s = manhattan(&cfg).expect("manhattan").summary();
        assert!((s.avg_degree - degree).abs() <= 2.0 / poses as f64, "asked {degree}, got {}", s.avg_degree);
        let rel = (s.avg_degree - degree).abs() / degree;
        assert!(rel < 0.1);
    }
}

#[test]
fn unreachable_or_bad_settings_are_errors() {
    let degree = |d: f64, poses: usize| ManhattanConfig {
        poses,
        loop_closures: LoopClosures::AvgDegree { avg_degree: d, min_radius: 0 },
        ..Default::default()
    };
    assert!(manhattan(&degree(1.0, 100)).is_err(), "below the odometry chain");
    assert!(manhattan(&degree(500.0, 100)).is_err(), "more than all pairs");
    assert!(manhattan(&degree(f64::NAN, 100)).is_err());
    assert!(manhattan(&ManhattanConfig { poses: 1, ..Default::default() }).is_err());
    assert!(manhattan(&ManhattanConfig { world: Some(1), ..Default::default() }).is_err());
    assert!(manhattan(&ManhattanConfig { min_gap: 0, ..Default::default() }).is_err());
    assert!(manhattan(&ManhattanConfig { information: se2_information(0.0, 0.1), ..Default::default() }).is_err());
    assert!(manhattan(&ManhattanConfig { information: se2_information(0.1, 2.0), ..Default::default() }).is_err());
    let not_pd = Matrix3::new(1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0);
    assert!(manhattan(&ManhattanConfig { information: not_pd, ..Default::default() }).is_err());
    let random = |prob: f64| ManhattanConfig {
        loop_closures: LoopClosures::Random { prob, radius: 0, max_per_pose: 3 },
        ..Default::default()
    };
    assert!(manhattan(&random(1.5)).is_err());
    assert!(sphere(&SphereConfig { information: se3_information(0.1, 1.0), ..Default::default() }).is_err());
    assert!(sphere(&SphereConfig { rings: Some(0), ..Default::default() }).is_err());
    assert!(sphere(&SphereConfig { radius: -1.0, ..Default::default() }).is_err());
    assert!(landmarks(&LandmarksConfig { landmarks: 0, ..Default::default() }).is_err());
    assert!(landmarks(&LandmarksConfig { range: 0.0, ..Default::default() }).is_err());
}

#[test]
fn the_initial_estimate_is_dead_reckoning_from_the_first_true_pose() {
    let g = landmarks(&small_landmarks(2)).expect("landmarks");
    let (p, t) = planar(&g);
    let init = &p.vertices.values;
    assert_eq!(init[0], t.values[0]);
    let mut x = pose(&init[0]);
    for e in p.pose_edges.iter() {
        assert_eq!(e.to, e.from + 1, "landmark problems have odometry only");
        x *= e.measurement;
        let xi = pose(&init[e.to as usize]);
        assert!((xi.translation.vector - x.translation.vector).norm() < 1e-9);
    }
    // Each landmark starts where its first observation puts it.
    let mut first = vec![None; init.len()];
    for e in &p.landmark_edges {
        first[e.landmark as usize].get_or_insert(*e);
    }
    let poses = p.vertices.poses();
    for (k, v) in init.iter().enumerate().skip(poses) {
        let e = first[k].expect("every landmark is observed");
        let (xi, l) = (pose(&init[e.pose as usize]), point(v));
        assert!((xi * nalgebra::Point2::from(e.measurement) - nalgebra::Point2::from(l)).norm() < 1e-12);
    }
    assert_eq!(first.iter().skip(poses).filter(|f| f.is_none()).count(), 0);
}

#[test]
fn fix_first_writes_fix() {
    let g = manhattan(&ManhattanConfig { poses: 50, fix_first: true, ..Default::default() }).expect("manhattan");
    assert!(write_problem(&g.problem).contains("\nFIX 0\n"));
    let g = sphere(&SphereConfig { poses: 50, ..Default::default() }).expect("sphere");
    assert!(!write_problem(&g.problem).contains("FIX"));
}

#[test]
fn sphere_has_three_closures_a_pose_like_sphere2500() {
    // 50 rings of 50: 2499 odometry edges and 3 closures (to i - 51, i - 50, i - 49) for each
    // pose above the first ring.
    let g = sphere(&SphereConfig { poses: 2500, rings: Some(50), ..Default::default() }).expect("sphere");
    let s = g.summary();
    assert_eq!(s.odometry_edges, 2499);
    // Pose 50 (first of ring 1) has only j = 0 and 1 (j = -1 does not exist).
    assert_eq!(s.loop_closure_edges, 3 * 2450 - 1);
    // Every true pose lies on the sphere.
    let (_, t) = spatial(&g);
    for v in &t.values {
        assert!((pose(v).translation.vector.norm() - 50.0).abs() < 1e-9);
    }
}

#[test]
fn noise_streams_leave_the_structure_alone() {
    // Another noise level: the same trajectory and the same edges, other measurements.
    let a = manhattan(&small_manhattan(4)).expect("a");
    let b = manhattan(&ManhattanConfig { information: se2_information(0.3, 0.05), ..small_manhattan(4) }).expect("b");
    assert_eq!(write_estimate(&a.truth), write_estimate(&b.truth));
    let ((pa, _), (pb, _)) = (planar(&a), planar(&b));
    let pairs = |p: &Graph<Planar>| p.pose_edges.iter().map(|e| (e.from, e.to)).collect::<Vec<_>>();
    assert_eq!(pairs(pa), pairs(pb));
}

#[test]
fn inverse_variance_is_rounded_to_15_digits() {
    assert_eq!(inverse_variance(0.1), 100.0);
    assert_eq!(inverse_variance(0.02), 2500.0);
    assert_eq!(se3_information(0.1, 0.02)[(3, 3)], 10000.0);
}

// ---- false loop closures ----

mod false_closures {
    use super::*;
    use crate::generate::outliers::{Corruption, Kind, LOCAL_SPAN, corrupt};

    fn m3500_like() -> Generated {
        manhattan(&ManhattanConfig { poses: 400, seed: 5, ..ManhattanConfig::default() }).unwrap()
    }

    fn graph(p: &PoseGraph) -> &Graph<Planar> {
        match p {
            PoseGraph::Planar(g) => g,
            PoseGraph::Spatial(_) => unreachable!("2D"),
        }
    }

    #[test]
    fn random_closures_are_counted_by_the_ratio_mixed_in_and_deterministic() {
        let g = m3500_like();
        let c = Corruption { ratio: 0.5, kind: Kind::Random, seed: 7, ..Corruption::default() };
        let out = corrupt(&g.problem, &c, &mut |_| {}).unwrap();
        let (before, after) = (graph(&g.problem), graph(&out.problem));
        let closures = edge_counts(before).loop_closure;
        assert_eq!(out.true_closures, closures);
        assert_eq!(out.added, (0.5 * closures as f64).round() as usize);
        assert_eq!(after.pose_edges.len(), before.pose_edges.len() + out.added);
        assert_eq!(out.inliers.len(), after.edge_count());
        assert_eq!(out.inliers.iter().filter(|t| !**t).count(), out.added);
        // The true edges keep their order; the false ones are among them, not after them.
        let kept: Vec<_> = after.pose_edges.iter().zip(&out.inliers).filter(|(_, t)| **t).map(|(e, _)| *e).collect();
        assert_eq!(kept, before.pose_edges);
        let first_false = out.inliers.iter().position(|t| !*t).unwrap();
        assert!(first_false < after.pose_edges.len() / 2, "mixed in: the first false edge is at {first_false}");
        // Never between consecutive poses; each information one of the true closures'.
        let infos: Vec<_> = before.pose_edges.iter().map(|e| *before.information(e)).collect();
        for (e, _) in after.pose_edges.iter().zip(&out.inliers).filter(|(_, t)| !**t) {
            assert!(e.from.abs_diff(e.to) > 1, "{} {}", e.from, e.to);
            assert!(infos.contains(after.information(e)));
        }
        // The same seed, the same bytes; another seed, others.
        let again = corrupt(&g.problem, &c, &mut |_| {}).unwrap();
        assert_eq!(write_problem(&again.problem), write_problem(&out.problem));
        assert_eq!(again.inliers, out.inliers);
        let other = corrupt(&g.problem, &Corruption { seed: 8, ..c }, &mut |_| {}).unwrap();
        assert_ne!(write_problem(&other.problem), write_problem(&out.problem));
        // Read back as the served file, the order holds.
        let text = write_problem(&out.problem);
        let back = read_problem("p.g2o", text.as_bytes(), Some(Format::G2o)).unwrap();
        assert_eq!(graph(&back).pose_edges.len(), after.pose_edges.len());
    }

    #[test]
    fn local_closures_join_poses_a_few_steps_apart() {
        let g = m3500_like();
        let c = Corruption { ratio: 0.3, kind: Kind::Local, seed: 2, ..Corruption::default() };
        let out = corrupt(&g.problem, &c, &mut |_| {}).unwrap();
        let after = graph(&out.problem);
        for (e, _) in after.pose_edges.iter().zip(&out.inliers).filter(|(_, t)| !**t) {
            let steps = e.from.abs_diff(e.to) as usize;
            assert!((2..=LOCAL_SPAN).contains(&steps), "{steps}");
        }
    }

    #[test]
    fn a_group_agrees_with_itself() {
        let g = m3500_like();
        let c = Corruption { ratio: 0.2, kind: Kind::Group, group_size: 5, seed: 3 };
        let out = corrupt(&g.problem, &c, &mut |_| {}).unwrap();
        let after = graph(&out.problem);
        let mut false_edges: Vec<_> =
            after.pose_edges.iter().zip(&out.inliers).filter(|(_, t)| !**t).map(|(e, _)| *e).collect();
        false_edges.sort_by_key(|e| (e.from, e.to));
        // Groups of consecutive pairs (a + j, b + j) ...
        let first = false_edges[0];
        let group: Vec<_> =
            false_edges.iter().filter(|e| e.to as i64 - e.from as i64 == first.to as i64 - first.from as i64).collect();
        assert!(group.len() >= 2, "{false_edges:?}");
        // ... whose measurements all place the second place at one pose from the
        // first: moving the poses after b rigidly to where the group says, each
        // of the group's residuals vanishes.
        let x = |i: u32| pose(&after.vertices.values[i as usize]);
        let (a, b) = (group[0].from, group[0].to);
        let moved_b = x(a) * group[0].measurement;
        let shift = moved_b * x(b).inverse();
        for e in &group {
            let residual = se2_residual(&x(e.from), &(shift * x(e.to)), &e.measurement);
            assert!(residual.norm() < 1e-9, "{residual:?} on {} {}", e.from, e.to);
        }
        let _ = (a, b);
    }

    #[test]
    fn what_cannot_be_corrupted_says_why() {
        let g = m3500_like();
        let bad = |c: Corruption| corrupt(&g.problem, &c, &mut |_| {}).unwrap_err().to_string();
        assert!(bad(Corruption { ratio: -1.0, ..Corruption::default() }).contains("the ratio must be"));
        assert!(bad(Corruption { ratio: f64::NAN, ..Corruption::default() }).contains("the ratio must be"));
        assert!(bad(Corruption { kind: Kind::Group, group_size: 0, ..Corruption::default() }).contains("--group-size"));
        let odometry_only = manhattan(&ManhattanConfig {
            poses: 50,
            loop_closures: LoopClosures::AvgDegree { avg_degree: 2.0, min_radius: 0 },
            ..ManhattanConfig::default()
        });
        if let Ok(o) = odometry_only
            && edge_counts(graph(&o.problem)).loop_closure == 0
        {
            let zero = corrupt(&o.problem, &Corruption::default(), &mut |_| {}).unwrap();
            assert_eq!(zero.added, 0, "0.1 of no closures is none");
        }
        // Ratio 0: the problem as it was, every edge true.
        let none = corrupt(&g.problem, &Corruption { ratio: 0.0, ..Corruption::default() }, &mut |_| {}).unwrap();
        assert_eq!(write_problem(&none.problem), write_problem(&g.problem));
        assert!(none.inliers.iter().all(|t| *t));
    }
}

mod inlier_scores {
    use super::*;
    use crate::generate::outliers::{Corruption, Kind, corrupt};
    use crate::outliers::{chi2_inliers, clean, edge_count};
    use crate::{Named, evaluate};

    #[test]
    fn chi2_over_the_true_edges_is_the_clean_problems_chi2() {
        let g = manhattan(&ManhattanConfig { poses: 200, seed: 9, ..ManhattanConfig::default() }).unwrap();
        let c = Corruption { ratio: 0.5, kind: Kind::Random, seed: 4, ..Corruption::default() };
        let out = corrupt(&g.problem, &c, &mut |_| {}).unwrap();
        let truth = Named { name: "truth", estimate: &g.truth };
        let inliers = chi2_inliers(&out.problem, truth, &out.inliers).unwrap();
        let clean = clean(&out.problem, &out.inliers);
        assert_eq!(edge_count(&clean), edge_count(&g.problem));
        let on_clean = evaluate(&clean, truth, None, None).unwrap().chi2.total;
        let on_original = evaluate(&g.problem, truth, None, None).unwrap().chi2.total;
        assert!((inliers - on_clean).abs() <= 1e-9 * on_clean, "{inliers} {on_clean}");
        assert!((inliers - on_original).abs() <= 1e-9 * on_original, "the true edges are the original's");
        let all = evaluate(&out.problem, truth, None, None).unwrap().chi2.total;
        assert!(all > 10.0 * inliers, "the false edges dominate chi2 at the truth: {all} vs {inliers}");
    }
}
