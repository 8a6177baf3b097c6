//! The rigid transform (rotation and translation; no scale, no reflection)
//! that best maps an estimate's positions onto a reference's, in closed form
//! (Horn / Umeyama): it minimises sum_i |R p_i + t - p*_i|^2 over all vertices.

use nalgebra::{Matrix3, UnitComplex, UnitQuaternion, Vector2, Vector3};

use crate::error::EvalError;

/// The best rigid map from estimate to reference in the plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alignment2 {
    pub rotation: UnitComplex<f64>,
    pub translation: Vector2<f64>,
}

/// The best rigid map from estimate to reference in space.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alignment3 {
    pub rotation: UnitQuaternion<f64>,
    pub translation: Vector3<f64>,
}

/// Relative size below which a spread or a singular value counts as zero.
const DEGENERATE: f64 = 1e-12;

/// Strictly positive and finite (false for NaN, which overflowing input can produce).
fn positive(x: f64) -> bool {
    x > 0.0 && x.is_finite()
}

fn check_counts(n: usize, m: usize) -> Result<(), EvalError> {
    if n != m {
        return Err(EvalError::DegenerateAlignment(format!("{n} estimate points but {m} reference points")));
    }
    if n < 2 {
        return Err(EvalError::DegenerateAlignment(format!("{n} point(s): at least 2 are needed")));
    }
    Ok(())
}

/// Aligns planar points: `estimate[i]` should map onto `reference[i]`.
pub fn align2(estimate: &[Vector2<f64>], reference: &[Vector2<f64>]) -> Result<Alignment2, EvalError> {
    check_counts(estimate.len(), reference.len())?;
    let n = estimate.len() as f64;
    let ca = estimate.iter().sum::<Vector2<f64>>() / n;
    let cb = reference.iter().sum::<Vector2<f64>>() / n;
    // Cross terms of the centred point sets: maximise tr(R H), H = sum a b^T.
    let (mut sxx, mut sxy, mut syx, mut syy, mut spread_a, mut spread_b) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (p, q) in estimate.iter().zip(reference) {
        let a = p - ca;
        let b = q - cb;
        sxx += a.x * b.x;
        sxy += a.x * b.y;
        syx += a.y * b.x;
        syy += a.y * b.y;
        spread_a += a.norm_squared();
        spread_b += b.norm_squared();
    }
    if !positive(spread_a) || !positive(spread_b) {
        return Err(EvalError::DegenerateAlignment("all points of one map coincide".into()));
    }
    let (s, c) = (sxy - syx, sxx + syy);
    if s.hypot(c) <= DEGENERATE * (spread_a * spread_b).sqrt() {
        return Err(EvalError::DegenerateAlignment(
            "the two maps' point sets are uncorrelated: no best rotation".into(),
        ));
    }
    let rotation = UnitComplex::new(s.atan2(c));
    let translation = cb - rotation * ca;
    Ok(Alignment2 { rotation, translation })
}

/// Aligns points in space (Umeyama with the reflection excluded).
pub fn align3(estimate: &[Vector3<f64>], reference: &[Vector3<f64>]) -> Result<Alignment3, EvalError> {
    check_counts(estimate.len(), reference.len())?;
    let n = estimate.len() as f64;
    let ca = estimate.iter().sum::<Vector3<f64>>() / n;
    let cb = reference.iter().sum::<Vector3<f64>>() / n;
    let mut h = Matrix3::zeros(); // sum b a^T
    for (p, q) in estimate.iter().zip(reference) {
        h += (q - cb) * (p - ca).transpose();
    }
    let svd = h.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(EvalError::DegenerateAlignment("SVD did not converge".into()));
    };
    let mut sv: Vec<f64> = svd.singular_values.iter().copied().collect();
    sv.sort_by(|a, b| b.total_cmp(a));
    if !positive(sv[0]) {
        return Err(EvalError::DegenerateAlignment("all points of one map coincide".into()));
    }
    if sv[1] <= DEGENERATE * sv[0] {
        return Err(EvalError::DegenerateAlignment(
            "the points are collinear: the rotation about their line is undetermined".into(),
        ));
    }
    let mut d = Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        // The best orthogonal map is a reflection; take the best rotation instead.
        d[(2, 2)] = -1.0;
    }
    let r = u * d * v_t;
    let rotation = UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(r));
    let translation = cb - rotation * ca;
    Ok(Alignment3 { rotation, translation })
}

impl Alignment2 {
    pub fn angle(&self) -> f64 {
        self.rotation.angle()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_planar_rigid_motion() {
        let pts: Vec<Vector2<f64>> = (0..20).map(|i| Vector2::new(i as f64, ((i * i) % 7) as f64)).collect();
        let r = UnitComplex::new(2.5);
        let t = Vector2::new(3.0, -1.0);
        let moved: Vec<_> = pts.iter().map(|p| r * p + t).collect();
        let a = align2(&pts, &moved).expect("aligns");
        assert!((a.angle() - 2.5).abs() < 1e-12);
        assert!((a.translation - t).norm() < 1e-12);
    }

    #[test]
    fn recovers_a_spatial_rigid_motion_and_never_reflects() {
        let pts: Vec<Vector3<f64>> =
            (0..30).map(|i| Vector3::new(i as f64, ((i * 3) % 5) as f64, ((i * i) % 11) as f64)).collect();
        let r = UnitQuaternion::from_euler_angles(0.3, -1.2, 2.0);
        let t = Vector3::new(1.0, 2.0, 3.0);
        let moved: Vec<_> = pts.iter().map(|p| r * p + t).collect();
        let a = align3(&pts, &moved).expect("aligns");
        assert!(a.rotation.angle_to(&r) < 1e-10);
        assert!((a.translation - t).norm() < 1e-9);
        // A mirror image: the best map would be a reflection; we must return a rotation.
        let mirrored: Vec<_> = pts.iter().map(|p| Vector3::new(p.x, p.y, -p.z)).collect();
        let a = align3(&pts, &mirrored).expect("aligns");
        let m = a.rotation.to_rotation_matrix();
        assert!((m.matrix().determinant() - 1.0).abs() < 1e-12);
    }

    /// The reason of a refused alignment.
    fn reason<T: std::fmt::Debug>(r: Result<T, EvalError>) -> String {
        match r {
            Err(EvalError::DegenerateAlignment(why)) => why,
            other => panic!("expected a refusal, got {other:?}"),
        }
    }

    #[test]
    fn each_refusal_in_the_plane_has_its_own_reason() {
        let v = |x: f64, y: f64| Vector2::new(x, y);
        let tri = [v(0.0, 0.0), v(1.0, 0.0), v(0.0, 1.0)];
        assert_eq!(reason(align2(&tri, &tri[..2])), "3 estimate points but 2 reference points");
        assert_eq!(reason(align2(&tri[..2], &tri)), "2 estimate points but 3 reference points");
        assert_eq!(reason(align2(&tri[..1], &tri[..1])), "1 point(s): at least 2 are needed");
        assert_eq!(reason(align2(&[], &[])), "0 point(s): at least 2 are needed");
        let same = [v(1.0, 1.0); 3];
        assert_eq!(reason(align2(&tri, &same)), "all points of one map coincide");
        assert_eq!(reason(align2(&same, &tri)), "all points of one map coincide");
        // Both spread out, but sum a b^T = 0: every rotation fits as badly.
        let a = [v(1.0, 0.0), v(-1.0, 0.0), v(1.0, 0.0), v(-1.0, 0.0)];
        let b = [v(1.0, 0.0), v(1.0, 0.0), v(-1.0, 0.0), v(-1.0, 0.0)];
        assert!(reason(align2(&a, &b)).contains("uncorrelated"));
        // Nearly so, at a scale where the threshold's own scale shows: the
        // cross terms are L*d against spreads of about 4 L^2, a ratio of
        // d / 4L. Half the threshold is refused, twice it aligns.
        let far = 1e3;
        let nearly = |ratio: f64| {
            let d = 4.0 * far * ratio;
            let a = [v(far, 0.0), v(-far, 0.0), v(far, 0.0), v(-far, 0.0)];
            let b = [v(far + d, 0.0), v(far, 0.0), v(-far, 0.0), v(-far, 0.0)];
            align2(&a, &b)
        };
        assert!(reason(nearly(0.5 * DEGENERATE)).contains("uncorrelated"));
        assert!(nearly(2.0 * DEGENERATE).is_ok());
        // Two points are enough.
        let two = align2(&tri[..2], &[v(5.0, 5.0), v(5.0, 6.0)]).expect("two distinct points align");
        assert!((two.angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((two.translation - v(5.0, 5.0)).norm() < 1e-12);
    }

    #[test]
    fn each_refusal_in_space_has_its_own_reason() {
        let v = |x: f64, y: f64, z: f64| Vector3::new(x, y, z);
        let tet = [v(0.0, 0.0, 0.0), v(1.0, 0.0, 0.0), v(0.0, 1.0, 0.0), v(0.0, 0.0, 1.0)];
        assert_eq!(reason(align3(&tet, &tet[..3])), "4 estimate points but 3 reference points");
        assert_eq!(reason(align3(&tet[..1], &tet[..1])), "1 point(s): at least 2 are needed");
        let same = [v(1.0, 2.0, 3.0); 4];
        assert_eq!(reason(align3(&tet, &same)), "all points of one map coincide");
        assert_eq!(reason(align3(&same, &tet)), "all points of one map coincide");
        // One map on a line: the rotation about it is free.
        let line = [v(0.0, 0.0, 0.0), v(1.0, 0.0, 0.0), v(2.0, 0.0, 0.0), v(3.0, 0.0, 0.0)];
        assert!(reason(align3(&line, &tet)).contains("collinear"));
        assert!(reason(align3(&tet, &line)).contains("collinear"));
        // Nearly so, at a scale where the threshold's own scale shows: a map
        // onto itself with H = diag(2 L^2, 2 e^2, 0), singular values in the
        // ratio e^2 / L^2. Half the threshold is refused, twice it aligns.
        let far = 1e3;
        let nearly = |ratio: f64| {
            let e = far * ratio.sqrt();
            let a = [v(far, 0.0, 0.0), v(-far, 0.0, 0.0), v(0.0, e, 0.0), v(0.0, -e, 0.0)];
            align3(&a, &a)
        };
        assert!(reason(nearly(0.5 * DEGENERATE)).contains("collinear"));
        assert!(nearly(2.0 * DEGENERATE).is_ok());
        // Three points that span a plane are enough.
        let a = align3(&tet[..3], &tet[..3]).expect("a triangle aligns");
        assert!(a.rotation.angle() < 1e-12 && a.translation.norm() < 1e-12);
    }

    #[test]
    fn degenerate_inputs_are_refused_with_a_reason() {
        let one = [Vector2::new(1.0, 1.0)];
        assert!(matches!(align2(&one, &one), Err(EvalError::DegenerateAlignment(_))));
        let same = [Vector2::new(1.0, 1.0); 5];
        assert!(matches!(align2(&same, &same), Err(EvalError::DegenerateAlignment(_))));
        let line: Vec<Vector3<f64>> = (0..5).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
        let e = align3(&line, &line).expect_err("collinear");
        assert!(e.to_string().contains("collinear"));
    }
}
