//! Every problem file in the shared datasets parses, with the counts that
//! SOURCES.md lists for it; every listed ground truth fits its problem.

#![allow(clippy::panic)]

mod common;

use std::path::Path;

use mapbench_evaluator::formats::detect;
use mapbench_evaluator::{
    Format, Named, evaluate, evaluate_prepared, prepare, problem_stats, read_estimate, read_problem,
};

/// One row of a SOURCES.md file table.
#[derive(Debug)]
struct Row {
    file: String,
    format: Format,
    poses: usize,
    landmarks: usize,
    edges: usize,
    landmark_edges: usize,
    avg_degree: Option<f64>,
    truth: Option<String>,
}

fn count(cell: &str) -> usize {
    cell.trim().replace(',', "").parse().unwrap_or_else(|_| panic!("not a count: {cell:?}"))
}

fn rows(sources: &str) -> Vec<Row> {
    let mut out = Vec::new();
    for line in sources.lines() {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        // | `2d/x.g2o` | dataset | format | poses | lm | edges | lm edges | cycles | avg deg | V? | ground truth | ...
        if cells.len() < 12 || !cells[1].starts_with("`2d/") && !cells[1].starts_with("`3d/") {
            continue;
        }
        let file = cells[1].trim_matches('`').to_owned();
        let fmt = cells[3];
        let format = if fmt.contains("iSAM") {
            Format::Isam
        } else if fmt.contains("TORO") {
            Format::Toro
        } else if fmt.contains("g2o") {
            Format::G2o
        } else {
            // Plain "x y theta" lines without ids: not a pose-graph format.
            eprintln!("not a pose-graph file, left out: {file} ({fmt})");
            continue;
        };
        let truth = cells[11].trim_matches('`');
        out.push(Row {
            file,
            format,
            poses: count(cells[4]),
            landmarks: count(cells[5]),
            edges: count(cells[6]),
            landmark_edges: count(cells[7]),
            avg_degree: cells[9].parse().ok(),
            truth: truth.ends_with(".g2o").then(|| truth.to_owned()),
        });
    }
    out
}

#[test]
fn every_dataset_parses_with_the_listed_counts() {
    let Some(dir) = common::datasets_dir() else { return };
    let sources = std::fs::read_to_string(dir.join("SOURCES.md")).expect("SOURCES.md");
    let rows = rows(&sources);
    assert!(rows.len() >= 55, "SOURCES.md lists the files ({} rows found)", rows.len());
    let mut failures = Vec::new();
    for row in &rows {
        let path = dir.join(&row.file);
        let bytes = std::fs::read(&path).expect("dataset file");
        // Detection agrees with the listed format wherever the tags tell.
        match detect(&row.file, &bytes) {
            Ok(f) => assert_eq!(f, row.format, "{}: detected {f}", row.file),
            Err(e) => assert!(e.reason.contains("--format"), "{}: {e}", row.file),
        }
        let problem = match read_problem(&row.file, &bytes, Some(row.format)) {
            Ok(p) => p,
            Err(e) => {
                failures.push(format!("{e}"));
                continue;
            }
        };
        let s = problem_stats(&problem);
        let got = (s.poses, s.landmarks, s.edges - s.landmark_edges, s.landmark_edges);
        let want = (row.poses, row.landmarks, row.edges, row.landmark_edges);
        if got != want {
            failures.push(format!(
                "{}: (poses, landmarks, edges, landmark edges) = {got:?}, SOURCES.md says {want:?}",
                row.file
            ));
        }
        if let Some(d) = row.avg_degree
            && (s.avg_degree - d).abs() > 0.0051
        {
            failures.push(format!("{}: average degree {} but SOURCES.md says {d}", row.file, s.avg_degree));
        }
        assert!(s.chi2_initial.is_finite(), "{}: chi2 of the initial estimate", row.file);
        // Only cubicle carries information matrices that are not positive definite.
        let want_bad = if row.file == "3d/cubicle.g2o" { 5021 } else { 0 };
        if s.non_positive_definite_information != want_bad {
            failures.push(format!(
                "{}: {} edges with information not positive definite, expected {want_bad}",
                row.file, s.non_positive_definite_information
            ));
        }
    }
    assert!(failures.is_empty(), "{} of {} files:\n{}", failures.len(), rows.len(), failures.join("\n"));
}

#[test]
fn every_listed_ground_truth_fits_its_problem() {
    let Some(dir) = common::datasets_dir() else { return };
    let sources = std::fs::read_to_string(dir.join("SOURCES.md")).expect("SOURCES.md");
    let mut checked = 0;
    for row in rows(&sources) {
        let Some(truth_file) = &row.truth else { continue };
        let read = |p: &str| std::fs::read(dir.join(p)).expect("dataset file");
        let problem = read_problem(&row.file, &read(&row.file), Some(row.format)).expect("problem parses");
        let truth = read_estimate(truth_file, &read(truth_file), None).expect("truth parses");
        let initial = problem.initial_estimate();
        let e = evaluate(
            &problem,
            Named { name: &row.file, estimate: &initial },
            Some(Named { name: truth_file, estimate: &truth }),
            None,
        )
        .unwrap_or_else(|e| panic!("{} with {truth_file}: {e}", row.file));
        // Scoring against references prepared once (the server's worker) gives the same evaluation.
        let named = |e| Some(Named { name: truth_file, estimate: e });
        let both = evaluate(&problem, Named { name: &row.file, estimate: &initial }, named(&truth), named(&truth));
        let prepared = prepare(&problem, named(&truth), named(&truth)).expect("references fit");
        let again = evaluate_prepared(
            &problem,
            &prepared,
            Named { name: &row.file, estimate: &initial },
            named(&truth),
            named(&truth),
        );
        assert_eq!(both.expect("scores"), again.expect("prepared scores"), "{}: prepared evaluation", row.file);
        let t = e.truth.expect("truth scores");
        // The truth fits the measurements about as well as the noise allows:
        // chi2_truth is of the order of the number of measurement dimensions, far below the initial chi2.
        assert!(t.chi2_reference.is_finite() && t.chi2_reference > 0.0, "{}: chi2_truth", row.file);
        assert!(t.accuracy.mse_xy.is_finite(), "{}: mse_xy", row.file);
        checked += 1;
    }
    assert!(checked >= 10, "ground-truth pairs checked: {checked}");
}

#[test]
fn isam_landmarks_in_their_own_id_space_follow_the_poses() {
    let Some(dir) = common::datasets_dir() else { return };
    let p = Path::new("2d/citytrees10000_isam.txt");
    let bytes = std::fs::read(dir.join(p)).expect("dataset");
    let problem = read_problem("citytrees", &bytes, Some(Format::Isam)).expect("parses");
    let mapbench_evaluator::PoseGraph::Planar(g) = &problem else { panic!("2D") };
    // Landmark j of the file is vertex 10000 + j, as in citytrees10000_groundtruth.g2o.
    let lm: Vec<u64> =
        g.vertices.ids.iter().zip(&g.vertices.values).filter(|(_, v)| !v.is_pose()).map(|(id, _)| *id).collect();
    assert_eq!(lm.first(), Some(&10000));
    assert_eq!(lm.last(), Some(&10099));
    // Victoria Park's landmarks share the pose id space: ids stay as written.
    let bytes = std::fs::read(dir.join("2d/victoria_park_isam.txt")).expect("dataset");
    let problem = read_problem("victoria", &bytes, Some(Format::Isam)).expect("parses");
    let mapbench_evaluator::PoseGraph::Planar(g) = &problem else { panic!("2D") };
    let ix = g.vertices.index_of(5).expect("vertex 5");
    assert!(!g.vertices.values[ix as usize].is_pose(), "vertex 5 of Victoria Park is a landmark");
}
