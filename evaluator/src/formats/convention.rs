//! Problems in the conventions of the libraries people solve them with.
//!
//! mapbench scores g2o's residuals (DESIGN.md section 3). In 3D, g2o's
//! rotation residual is the vector part of the error quaternion, sin(θ/2)
//! about the axis, about half the angle; GTSAM's `readG2o` puts the same
//! information on its own rotation residual, the angle itself (Logmap). A
//! GTSAM user would minimise a cost that weighs rotations 4 times more than
//! the scored one and land off the scored minimum. In the GTSAM convention
//! the information of each 3D pose-pose edge is `S Ω S` with
//! `S = diag(1, 1, 1, 1/2, 1/2, 1/2)`: the rotation block a quarter, the
//! cross terms a half, so that GTSAM's cost near the minimum is the scored one.
//!
//! In 2D both residuals are the same to first order (g2o's (x, y, θ) of the
//! error pose, GTSAM's Logmap of it, whose translation part differs by terms
//! of second order in the angle): the file stays as it is.

use nalgebra::Matrix6;

use crate::graph::PoseGraph;

/// Whose residuals the information matrices of a served problem are for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Convention {
    /// g2o's: the scored cost, as the problem is stored.
    #[default]
    G2o,
    /// GTSAM's `readG2o`: 3D rotation information a quarter of g2o's.
    Gtsam,
}

impl Convention {
    pub fn name(self) -> &'static str {
        match self {
            Convention::G2o => "g2o",
            Convention::Gtsam => "gtsam",
        }
    }

    pub fn from_name(name: &str) -> Option<Convention> {
        [Convention::G2o, Convention::Gtsam].into_iter().find(|c| c.name() == name)
    }
}

/// `problem` with its information matrices for `convention`'s residuals.
pub fn in_convention(problem: &PoseGraph, convention: Convention) -> PoseGraph {
    match (problem, convention) {
        (PoseGraph::Spatial(g), Convention::Gtsam) => {
            let half = Matrix6::from_diagonal(&nalgebra::Vector6::new(1.0, 1.0, 1.0, 0.5, 0.5, 0.5));
            let mut g = g.clone();
            for information in &mut g.pose_informations {
                *information = half * *information * half;
            }
            PoseGraph::Spatial(g)
        }
        (p, _) => p.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::read_problem;

    #[test]
    fn gtsam_takes_a_quarter_of_the_rotation_information_in_3d() {
        let text = "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 1 1 0 0 0 0 0 1\n\
                    EDGE_SE3:QUAT 0 1 1 0 0 0 0 0 1 \
                    10 1 2 3 4 5 20 6 7 8 9 30 10 11 12 40 16 17 50 20 60\n";
        let p = read_problem("p.g2o", text.as_bytes(), None).unwrap();
        let PoseGraph::Spatial(g) = in_convention(&p, Convention::Gtsam) else { panic!("3D") };
        let PoseGraph::Spatial(o) = &p else { panic!("3D") };
        let (a, b) = (o.information(&o.pose_edges[0]), g.information(&g.pose_edges[0]));
        for i in 0..6 {
            for j in 0..6 {
                let scale = match (i < 3, j < 3) {
                    (true, true) => 1.0,
                    (false, false) => 0.25,
                    _ => 0.5,
                };
                assert_eq!(b[(i, j)], a[(i, j)] * scale, "({i}, {j})");
            }
        }
        assert_eq!(Convention::from_name("gtsam"), Some(Convention::Gtsam));
        assert_eq!(Convention::from_name("ceres"), None);
        // 2D stays as it is.
        let planar =
            read_problem("q.g2o", b"VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n", None)
                .unwrap();
        let PoseGraph::Planar(a) = &planar else { panic!("2D") };
        let PoseGraph::Planar(b) = in_convention(&planar, Convention::Gtsam) else { panic!("2D") };
        assert_eq!(a.information(&a.pose_edges[0]), b.information(&b.pose_edges[0]));
    }
}
