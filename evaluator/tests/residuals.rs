//! Each vertex's share of chi2 (`chi2::vertex_chi2`, drawn on the maps of
//! hidden datasets): the shares add up to chi2, and they sit on the vertices
//! whose measurements disagree with the map.

#![allow(clippy::panic, clippy::unwrap_used)]

use mapbench_evaluator::evaluation::residual_map;
use mapbench_evaluator::generate::{LandmarksConfig, ManhattanConfig, SphereConfig, landmarks, manhattan, sphere};
use mapbench_evaluator::{Estimate, Named, evaluate};

fn assert_shares_add_up(problem: &mapbench_evaluator::PoseGraph, estimate: &Estimate, what: &str) {
    let map = residual_map(problem, Named { name: what, estimate }).unwrap();
    let total: f64 = map.iter().map(|v| v.chi2).sum();
    let chi2 = evaluate(problem, Named { name: what, estimate }, None, None).unwrap().chi2.total;
    assert!((total - chi2).abs() <= 1e-9 * chi2.max(1.0), "{what}: shares {total} vs chi2 {chi2}");
    assert!(map.iter().all(|v| v.chi2 >= 0.0 && v.chi2.is_finite()), "{what}");
}

#[test]
fn shares_add_up_to_chi2_in_2d_3d_and_with_landmarks() {
    let m = manhattan(&ManhattanConfig { poses: 200, seed: 3, ..ManhattanConfig::default() }).unwrap();
    assert_shares_add_up(&m.problem, &m.truth, "manhattan truth");
    let initial = mapbench_evaluator::baselines::initial_estimate(&m.problem);
    assert_shares_add_up(&m.problem, &initial, "manhattan initial");
    let s = sphere(&SphereConfig { seed: 4, ..SphereConfig::default() }).unwrap();
    assert_shares_add_up(&s.problem, &s.truth, "sphere truth");
    let l = landmarks(&LandmarksConfig { seed: 5, ..LandmarksConfig::default() }).unwrap();
    assert_shares_add_up(&l.problem, &l.truth, "landmarks truth");
}

#[test]
fn a_moved_vertex_carries_the_largest_share() {
    let m = manhattan(&ManhattanConfig { poses: 200, seed: 3, ..ManhattanConfig::default() }).unwrap();
    let Estimate::Planar(mut truth) = m.truth.clone() else { panic!("a planar problem") };
    let k = 100;
    let Some(mapbench_evaluator::graph::Value::Pose(p)) = truth.values.get_mut(k) else { panic!("a pose") };
    p.translation.vector.x += 5.0;
    let moved = Estimate::Planar(truth);
    let map = residual_map(&m.problem, Named { name: "moved", estimate: &moved }).unwrap();
    let worst = map.iter().max_by(|a, b| a.chi2.total_cmp(&b.chi2)).unwrap();
    assert_eq!(worst.id, map[k].id, "the moved vertex has the largest share");
    assert_eq!(worst.position[0], map[k].position[0]);
}
