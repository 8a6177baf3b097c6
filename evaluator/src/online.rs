//! The online protocol (ONLINE.md): a problem fed to a method one vertex at a
//! time, as a robot would see it, so that the server can time every step
//! itself. This module is the protocol's text, both ways, with nothing of
//! processes or clocks: the steps a problem makes, when to ask for an
//! estimate, and what a reply must be.
//!
//! The stream: a header line `MAPBENCH-ONLINE 1 <dim> <vertices> <edges>`,
//! in 3D the problem's `PARAMS_SE3OFFSET` lines, then for each vertex k of
//! the problem in id order (k = 0, 1, ...) one step: its vertex line (the
//! initial guess the problem gives it), a `FIX` line if the problem fixes it,
//! the edges it completes (every edge whose later endpoint, in id order, is
//! this vertex, in the problem's edge order), and the line `STEP k`. Every
//! line is canonical g2o, as `formats::write_problem` writes the problem.
//! The method answers each step with the line `DONE k`; between steps the
//! server may send `ESTIMATE`, answered by the current estimate as g2o vertex
//! lines and the line `END`. The end of the input is the end of the problem.

use std::collections::{HashMap, HashSet};

use crate::ParseError;
use crate::formats::{Format, read_problem, write_problem};
use crate::graph::{Estimate, PoseGraph, Vertices};

/// The protocol's version, the header's second field.
pub const VERSION: u32 = 1;

/// The line that ends an estimate.
pub const END: &str = "END";

/// The line that asks for an estimate.
pub const ESTIMATE: &str = "ESTIMATE";

/// A problem as the online protocol feeds it.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Stream {
    /// The header line and, in 3D, the offset lines: sent before step 0.
    pub header: String,
    /// Each step's lines, `STEP k` last, every line ended by a newline.
    pub steps: Vec<String>,
}

/// The stream of `problem`'s steps.
pub fn stream(problem: &PoseGraph) -> Stream {
    let text = write_problem(problem);
    let mut params = String::new();
    let mut vertices: Vec<(&str, &str)> = Vec::new();
    let mut fixed: HashSet<&str> = HashSet::new();
    let mut edges: Vec<(&str, &str, &str)> = Vec::new();
    for line in text.lines() {
        let mut fields = line.split_ascii_whitespace();
        let tag = fields.next().unwrap_or_default();
        if tag.starts_with("VERTEX") {
            vertices.push((fields.next().unwrap_or_default(), line));
        } else if tag == "FIX" {
            fixed.extend(fields);
        } else if tag.starts_with("EDGE") {
            let (a, b) = (fields.next().unwrap_or_default(), fields.next().unwrap_or_default());
            edges.push((a, b, line));
        } else if tag.starts_with("PARAMS") {
            params.push_str(line);
            params.push('\n');
        }
    }
    // The vertices are written in id order: a vertex's step is its place there.
    let place: HashMap<&str, usize> = vertices.iter().enumerate().map(|(k, (id, _))| (*id, k)).collect();
    let mut completes: Vec<Vec<&str>> = vec![Vec::new(); vertices.len()];
    for (a, b, line) in &edges {
        if let (Some(&pa), Some(&pb)) = (place.get(a), place.get(b)) {
            completes[pa.max(pb)].push(line);
        }
    }
    let dim = match problem {
        PoseGraph::Planar(_) => 2,
        PoseGraph::Spatial(_) => 3,
    };
    let header = format!("MAPBENCH-ONLINE {VERSION} {dim} {} {}\n{params}", vertices.len(), edges.len());
    let steps = vertices
        .iter()
        .zip(&completes)
        .enumerate()
        .map(|(k, ((id, vertex), edges))| {
            let mut step =
                String::with_capacity(vertex.len() + 1 + edges.iter().map(|e| e.len() + 1).sum::<usize>() + 16);
            step.push_str(vertex);
            step.push('\n');
            if fixed.contains(id) {
                step.push_str(&format!("FIX {id}\n"));
            }
            for e in edges {
                step.push_str(e);
                step.push('\n');
            }
            step.push_str(&format!("STEP {k}\n"));
            step
        })
        .collect();
    Stream { header, steps }
}

/// What a method has been sent once step `k` is: the problem of the first
/// k + 1 vertices (in id order, with their `FIX` lines and, in 3D, the
/// offsets) and the edges they complete. An estimate asked for after step k
/// is a posterior of this problem.
pub fn prefix(stream: &Stream, k: usize) -> Result<PoseGraph, ParseError> {
    let mut text = String::new();
    let sent = stream.header.lines().skip(1).chain(stream.steps.iter().take(k + 1).flat_map(|s| s.lines()));
    for line in sent.filter(|l| !l.starts_with("STEP ")) {
        text.push_str(line);
        text.push('\n');
    }
    read_problem(&format!("the problem after step {k}"), text.as_bytes(), Some(Format::G2o))
}

/// The first `n` vertices of `estimate` in id order: a reference (truth,
/// optimum) cut to what a [`prefix`] of `n` vertices holds.
pub fn first_vertices(estimate: &Estimate, n: usize) -> Estimate {
    fn cut<S: crate::graph::Space>(v: &Vertices<S>, n: usize) -> Vertices<S> {
        let n = n.min(v.len());
        Vertices::from_columns(v.ids[..n].to_vec(), v.values[..n].to_vec(), v.lines[..n].to_vec())
    }
    match estimate {
        Estimate::Planar(v) => Estimate::Planar(cut(v, n)),
        Estimate::Spatial(v) => Estimate::Spatial(cut(v, n)),
    }
}

/// After which steps the server asks for an estimate: about ten, spaced
/// evenly on a log scale of the step count, and always after the last.
pub fn checkpoints(steps: usize) -> Vec<usize> {
    if steps == 0 {
        return Vec::new();
    }
    let mut out: Vec<usize> =
        (1..=10).map(|i| ((steps as f64).powf(f64::from(i) / 10.0).round() as usize).clamp(1, steps) - 1).collect();
    out.push(steps - 1);
    out.sort_unstable();
    out.dedup();
    out
}

/// A reply that breaks the protocol.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ProtocolError {
    /// Not the `DONE k` of the step just sent.
    #[error("after step {expected}, expected the line 'DONE {expected}', read {read}")]
    NotDone { expected: usize, read: String },
    /// The output ended where a reply was due.
    #[error("the module's output ended where {0} was due")]
    Ended(String),
}

/// Checks `line` (without its newline) answers step `k`. `quote`: whether the
/// error may quote what the module wrote (only where the problems are public).
pub fn check_done(line: &str, k: usize, quote: bool) -> Result<(), ProtocolError> {
    let mut fields = line.split_ascii_whitespace();
    let done = fields.next() == Some("DONE") && fields.next().and_then(|f| f.parse::<usize>().ok()) == Some(k);
    if done && fields.next().is_none() {
        return Ok(());
    }
    let read = if quote {
        format!("'{}'", line.chars().take(80).collect::<String>())
    } else {
        format!("a line of {} bytes", line.len())
    };
    Err(ProtocolError::NotDone { expected: k, read })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Format, read_estimate, read_problem};

    const SQUARE: &str = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 2 1 1 1.5\nVERTEX_SE2 3 0 1 3\nFIX 0\n\
                          EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 1 2 1 0 0 1 0 0 1 0 1\n\
                          EDGE_SE2 3 0 1 0 0 1 0 0 1 0 1\nEDGE_SE2 2 3 1 0 0 1 0 0 1 0 1\n\
                          EDGE_SE2 1 3 1 0 0 1 0 0 1 0 1\n";

    #[test]
    fn a_prefix_is_the_vertices_sent_and_the_edges_they_complete() {
        let p = read_problem("p.g2o", SQUARE.as_bytes(), Some(Format::G2o)).unwrap();
        let s = stream(&p);
        let after = |k: usize| match prefix(&s, k).unwrap() {
            PoseGraph::Planar(g) => (g.vertices.ids.clone(), g.pose_edges.len()),
            PoseGraph::Spatial(_) => panic!("2D"),
        };
        assert_eq!(after(0), (vec![0], 0));
        assert_eq!(after(2), (vec![0, 1, 2], 2));
        assert_eq!(after(3), (vec![0, 1, 2, 3], 5));
        let truth =
            read_estimate("t.g2o", "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 2 1 1 0\n".as_bytes(), None)
                .unwrap();
        assert_eq!(first_vertices(&truth, 2).len(), 2);
        assert_eq!(first_vertices(&truth, 9).len(), 3);
    }

    #[test]
    fn each_step_is_a_vertex_and_the_edges_it_completes_in_file_order() {
        let p = read_problem("p.g2o", SQUARE.as_bytes(), Some(Format::G2o)).unwrap();
        let s = stream(&p);
        assert_eq!(s.header, "MAPBENCH-ONLINE 1 2 4 5\n");
        assert_eq!(s.steps.len(), 4);
        assert!(s.steps[0].starts_with("VERTEX_SE2 0 ") && s.steps[0].ends_with("\nFIX 0\nSTEP 0\n"), "{}", s.steps[0]);
        let tags = |k: usize| -> Vec<String> {
            s.steps[k].lines().map(|l| l.split(' ').take(3).collect::<Vec<_>>().join(" ")).collect()
        };
        assert_eq!(tags(1), ["VERTEX_SE2 1 1.0", "EDGE_SE2 0 1", "STEP 1"]);
        assert_eq!(tags(2), ["VERTEX_SE2 2 1.0", "EDGE_SE2 1 2", "STEP 2"]);
        // Vertex 3 completes 3-0, 2-3 and 1-3, in the file's order.
        assert_eq!(tags(3), ["VERTEX_SE2 3 0.0", "EDGE_SE2 3 0", "EDGE_SE2 2 3", "EDGE_SE2 1 3", "STEP 3"]);
        // The steps together are the problem.
        let whole: String = s
            .steps
            .iter()
            .flat_map(|st| st.lines().filter(|l| !l.starts_with("STEP")))
            .map(|l| format!("{l}\n"))
            .collect();
        let again = read_problem("again.g2o", whole.as_bytes(), Some(Format::G2o)).unwrap();
        assert_eq!(write_problem(&again).lines().count(), write_problem(&p).lines().count());
        let initial: String = s.steps.iter().map(|st| format!("{}\n", st.lines().next().unwrap())).collect();
        let e = read_estimate("e.g2o", initial.as_bytes(), None).unwrap();
        assert_eq!(e.len(), 4);
    }

    #[test]
    fn checkpoints_are_about_ten_log_spaced_and_the_last_step() {
        let c = checkpoints(3500);
        assert_eq!(*c.last().unwrap(), 3499);
        assert!((9..=11).contains(&c.len()), "{c:?}");
        assert!(c.windows(2).all(|w| w[0] < w[1] && w[1] as f64 / (w[0] + 1) as f64 > 1.5), "log-spaced: {c:?}");
        assert_eq!(checkpoints(1), [0]);
        assert_eq!(checkpoints(3), [0, 1, 2]);
        assert!(checkpoints(0).is_empty());
    }

    #[test]
    fn a_reply_is_the_done_of_the_step_just_sent() {
        assert_eq!(check_done("DONE 7", 7, true), Ok(()));
        assert_eq!(check_done("  DONE   7 ", 7, true), Ok(()));
        let e = check_done("DONE 6", 7, true).unwrap_err();
        assert_eq!(e.to_string(), "after step 7, expected the line 'DONE 7', read 'DONE 6'");
        let e = check_done("VERTEX_SE2 3 0 1 3", 7, false).unwrap_err();
        assert_eq!(e.to_string(), "after step 7, expected the line 'DONE 7', read a line of 18 bytes");
        assert!(check_done("DONE 7 extra", 7, true).is_err());
        assert!(check_done("done 7", 7, true).is_err());
    }
}
