//! Writing g2o at full precision: every number is printed as the shortest
//! decimal that reads back to the same f64, so reading what was written gives
//! the same graph.

use std::fmt::Write as _;

use nalgebra::SMatrix;

use crate::geometry::{Pose2, Pose3};
use crate::graph::{Estimate, Graph, Planar, PoseGraph, Spatial, Value, Vertices};

/// Shortest round-trip text of a number (Rust's `Debug` for f64 is exactly that).
fn num(out: &mut String, v: f64) {
    // Normalise -0 so that files do not carry signs that mean nothing.
    let v = if v == 0.0 { 0.0 } else { v };
    let _ = write!(out, " {v:?}");
}

fn pose2(out: &mut String, p: &Pose2) {
    for v in crate::geometry::pose2_to_vector(p) {
        num(out, v);
    }
}

fn pose3(out: &mut String, p: &Pose3) {
    let t = p.translation.vector;
    let q = p.rotation.as_ref().coords; // x, y, z, w
    for v in [t[0], t[1], t[2], q[0], q[1], q[2], q[3]] {
        num(out, v);
    }
}

fn upper<const N: usize>(out: &mut String, m: &SMatrix<f64, N, N>) {
    for i in 0..N {
        for j in i..N {
            num(out, m[(i, j)]);
        }
    }
}

fn vertices2(out: &mut String, v: &Vertices<Planar>) {
    for (id, value) in v.ids.iter().zip(&v.values) {
        match value {
            Value::Pose(p) => {
                let _ = write!(out, "VERTEX_SE2 {id}");
                pose2(out, p);
            }
            Value::Landmark(l) => {
                let _ = write!(out, "VERTEX_XY {id}");
                num(out, l[0]);
                num(out, l[1]);
            }
        }
        out.push('\n');
    }
}

fn vertices3(out: &mut String, v: &Vertices<Spatial>) {
    for (id, value) in v.ids.iter().zip(&v.values) {
        match value {
            Value::Pose(p) => {
                let _ = write!(out, "VERTEX_SE3:QUAT {id}");
                pose3(out, p);
            }
            Value::Landmark(l) => {
                let _ = write!(out, "VERTEX_TRACKXYZ {id}");
                for k in 0..3 {
                    num(out, l[k]);
                }
            }
        }
        out.push('\n');
    }
}

/// An estimate as g2o vertex lines, in id order.
pub fn write_estimate(estimate: &Estimate) -> String {
    let mut out = String::with_capacity(estimate.len() * 64);
    match estimate {
        Estimate::Planar(v) => vertices2(&mut out, v),
        Estimate::Spatial(v) => vertices3(&mut out, v),
    }
    out
}

fn fixed_lines<S: crate::graph::Space>(out: &mut String, g: &Graph<S>) {
    // A line holds at most MAX_FIELDS fields: the tag and the ids after it.
    for ids in g.fixed.chunks(super::lines::MAX_FIELDS - 1) {
        out.push_str("FIX");
        for &f in ids {
            let _ = write!(out, " {}", g.vertices.ids[f as usize]);
        }
        out.push('\n');
    }
}

/// A whole problem as g2o: vertices (the initial estimate), FIX, edges.
///
/// TORO EQUIV pairs have no g2o form and are not written. In 3D, each
/// distinct landmark-edge offset becomes a PARAMS_SE3OFFSET line.
pub fn write_problem(problem: &PoseGraph) -> String {
    let mut out = String::new();
    match problem {
        PoseGraph::Planar(g) => {
            vertices2(&mut out, &g.vertices);
            fixed_lines(&mut out, g);
            let id = |i: u32| g.vertices.ids[i as usize];
            for e in &g.pose_edges {
                let _ = write!(out, "EDGE_SE2 {} {}", id(e.from), id(e.to));
                pose2(&mut out, &e.measurement);
                upper(&mut out, g.information(e));
                out.push('\n');
            }
            for e in &g.landmark_edges {
                let _ = write!(out, "EDGE_SE2_XY {} {}", id(e.pose), id(e.landmark));
                num(&mut out, e.measurement[0]);
                num(&mut out, e.measurement[1]);
                upper(&mut out, &e.information);
                out.push('\n');
            }
        }
        PoseGraph::Spatial(g) => {
            let mut offsets: Vec<Pose3> = Vec::new();
            for e in &g.landmark_edges {
                if !offsets.contains(&e.offset) {
                    offsets.push(e.offset);
                }
            }
            for (k, o) in offsets.iter().enumerate() {
                let _ = write!(out, "PARAMS_SE3OFFSET {k}");
                pose3(&mut out, o);
                out.push('\n');
            }
            vertices3(&mut out, &g.vertices);
            fixed_lines(&mut out, g);
            let id = |i: u32| g.vertices.ids[i as usize];
            for e in &g.pose_edges {
                let _ = write!(out, "EDGE_SE3:QUAT {} {}", id(e.from), id(e.to));
                pose3(&mut out, &e.measurement);
                upper(&mut out, g.information(e));
                out.push('\n');
            }
            for e in &g.landmark_edges {
                let param = offsets.iter().position(|o| *o == e.offset).unwrap_or(0);
                let _ = write!(out, "EDGE_SE3_TRACKXYZ {} {} {param}", id(e.pose), id(e.landmark));
                for k in 0..3 {
                    num(&mut out, e.measurement[k]);
                }
                upper(&mut out, &e.information);
                out.push('\n');
            }
        }
    }
    out
}
