//! One line of any supported format, turned into a record in g2o's terms.
//!
//! Each format's conventions are resolved here, once: TORO's information
//! order, iSAM's square-root information, roll-pitch-yaw rotations. Every
//! record that leaves this module means what the same g2o line would mean.

use nalgebra::{Matrix2, Matrix3, Matrix6, SMatrix};

use super::Format;
use super::lines::{Fields, Line};
use crate::error::ParseError;
use crate::geometry::{self, Point2, Point3, Pose2, Pose3, pose2, rotation_from_rpy, unit_quaternion};

/// A line in g2o's terms. Ids are the file's ids.
// Records live one at a time on the way into the builder, so their size does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    Pose2 {
        id: u64,
        pose: Pose2,
    },
    Landmark2 {
        id: u64,
        position: Point2,
    },
    Pose3 {
        id: u64,
        pose: Pose3,
    },
    Landmark3 {
        id: u64,
        position: Point3,
    },
    Edge2 {
        from: u64,
        to: u64,
        measurement: Pose2,
        information: Matrix3<f64>,
    },
    Edge2Landmark {
        pose: u64,
        landmark: u64,
        measurement: Point2,
        information: Matrix2<f64>,
    },
    Edge3 {
        from: u64,
        to: u64,
        measurement: Pose3,
        information: Matrix6<f64>,
    },
    Edge3Landmark {
        pose: u64,
        landmark: u64,
        measurement: Point3,
        information: Matrix3<f64>,
        offset_param: Option<u64>,
    },
    /// iSAM landmark edges whose landmark id may live in its own id space (resolved by the builder).
    IsamLandmark2 {
        pose: u64,
        landmark: u64,
        measurement: Point2,
        information: Matrix2<f64>,
    },
    IsamLandmark3 {
        pose: u64,
        landmark: u64,
        measurement: Point3,
        information: Matrix3<f64>,
    },
    Fix(Vec<u64>),
    Equiv(u64, u64),
    Offset {
        id: u64,
        pose: Pose3,
    },
}

/// Whether a tag is a vertex line (estimate files read only those).
pub fn is_vertex_tag(format: Format, tag: &str) -> bool {
    match format {
        Format::G2o => matches!(tag, "VERTEX_SE2" | "VERTEX_XY" | "VERTEX_SE3:QUAT" | "VERTEX_TRACKXYZ"),
        Format::Toro => matches!(tag, "VERTEX2" | "VERTEX3"),
        Format::Isam => false,
    }
}

/// The tags each format knows.
pub fn known_tags(format: Format) -> &'static [&'static str] {
    match format {
        Format::G2o => &[
            "VERTEX_SE2",
            "VERTEX_XY",
            "EDGE_SE2",
            "EDGE_SE2_XY",
            "VERTEX_SE3:QUAT",
            "EDGE_SE3:QUAT",
            "VERTEX_TRACKXYZ",
            "EDGE_SE3_TRACKXYZ",
            "FIX",
            "PARAMS_SE3OFFSET",
        ],
        Format::Toro => &["VERTEX2", "EDGE2", "EQUIV", "VERTEX3", "EDGE3"],
        Format::Isam => &["ODOMETRY", "EDGE2", "LANDMARK", "EDGE3", "POINT3"],
    }
}

/// Parses one significant line of a file in `format`.
pub fn parse_line(file: &str, format: Format, line: &Line<'_>) -> Result<Record, ParseError> {
    match format {
        Format::G2o => parse_g2o(file, line),
        Format::Toro => parse_toro(file, line),
        Format::Isam => parse_isam(file, line),
    }
}

pub fn unknown(file: &str, format: Format, line: &Line<'_>) -> ParseError {
    ParseError::new(
        file,
        line.number,
        format!(
            "unknown tag '{}' for the {} format (known: {})",
            clip_tag(line.tag()),
            format.name(),
            known_tags(format).join(", ")
        ),
    )
}

fn clip_tag(tag: &str) -> String {
    let t: String = tag.chars().take(40).map(|c| if c.is_control() { '?' } else { c }).collect();
    if tag.chars().count() > 40 { format!("{t}...") } else { t }
}

fn parse_g2o(file: &str, line: &Line<'_>) -> Result<Record, ParseError> {
    match line.tag() {
        "VERTEX_SE2" => {
            let f = Fields::exact(file, line, 4)?;
            let [x, y, th] = f.nums(2)?;
            Ok(Record::Pose2 { id: f.id(1)?, pose: pose2(x, y, th) })
        }
        "VERTEX_XY" => {
            let f = Fields::exact(file, line, 3)?;
            let [x, y] = f.nums(2)?;
            Ok(Record::Landmark2 { id: f.id(1)?, position: Point2::new(x, y) })
        }
        "EDGE_SE2" => {
            let f = Fields::exact(file, line, 11)?;
            let [x, y, th] = f.nums(3)?;
            let info: [f64; 6] = f.nums(6)?;
            Ok(Record::Edge2 {
                from: f.id(1)?,
                to: f.id(2)?,
                measurement: pose2(x, y, th),
                information: from_upper(&info),
            })
        }
        "EDGE_SE2_XY" => {
            let f = Fields::exact(file, line, 7)?;
            let [x, y] = f.nums(3)?;
            let info: [f64; 3] = f.nums(5)?;
            Ok(Record::Edge2Landmark {
                pose: f.id(1)?,
                landmark: f.id(2)?,
                measurement: Point2::new(x, y),
                information: from_upper(&info),
            })
        }
        "VERTEX_SE3:QUAT" => {
            let f = Fields::exact(file, line, 8)?;
            Ok(Record::Pose3 { id: f.id(1)?, pose: quat_pose(&f, 2)? })
        }
        "EDGE_SE3:QUAT" => {
            let f = Fields::exact(file, line, 30)?;
            let info: [f64; 21] = f.nums(10)?;
            Ok(Record::Edge3 {
                from: f.id(1)?,
                to: f.id(2)?,
                measurement: quat_pose(&f, 3)?,
                information: from_upper(&info),
            })
        }
        "VERTEX_TRACKXYZ" => {
            let f = Fields::exact(file, line, 4)?;
            let [x, y, z] = f.nums(2)?;
            Ok(Record::Landmark3 { id: f.id(1)?, position: Point3::new(x, y, z) })
        }
        "EDGE_SE3_TRACKXYZ" => {
            // EDGE_SE3_TRACKXYZ pose landmark param x y z I11 I12 I13 I22 I23 I33
            let f = Fields::exact(file, line, 12)?;
            let [x, y, z] = f.nums(4)?;
            let info: [f64; 6] = f.nums(7)?;
            Ok(Record::Edge3Landmark {
                pose: f.id(1)?,
                landmark: f.id(2)?,
                measurement: Point3::new(x, y, z),
                information: from_upper(&info),
                offset_param: Some(f.id(3)?),
            })
        }
        "FIX" => {
            if line.len < 2 {
                return Err(ParseError::new(file, line.number, "FIX needs at least one vertex id"));
            }
            let f = Fields::exact(file, line, line.len - 1)?;
            let ids = (1..line.len).map(|k| f.id(k)).collect::<Result<Vec<_>, _>>()?;
            Ok(Record::Fix(ids))
        }
        "PARAMS_SE3OFFSET" => {
            let f = Fields::exact(file, line, 8)?;
            Ok(Record::Offset { id: f.id(1)?, pose: quat_pose(&f, 2)? })
        }
        _ => Err(unknown(file, Format::G2o, line)),
    }
}

fn parse_toro(file: &str, line: &Line<'_>) -> Result<Record, ParseError> {
    match line.tag() {
        "VERTEX2" => {
            let f = Fields::exact(file, line, 4)?;
            let [x, y, th] = f.nums(2)?;
            Ok(Record::Pose2 { id: f.id(1)?, pose: pose2(x, y, th) })
        }
        "EDGE2" => {
            // EDGE2 i j dx dy dth Ixx Ixy Iyy Itt Ixt Iyt
            let f = Fields::exact(file, line, 11)?;
            let [x, y, th] = f.nums(3)?;
            let [xx, xy, yy, tt, xt, yt] = f.nums(6)?;
            let information = Matrix3::new(xx, xy, xt, xy, yy, yt, xt, yt, tt);
            Ok(Record::Edge2 { from: f.id(1)?, to: f.id(2)?, measurement: pose2(x, y, th), information })
        }
        "EQUIV" => {
            let f = Fields::exact(file, line, 2)?;
            Ok(Record::Equiv(f.id(1)?, f.id(2)?))
        }
        "VERTEX3" => {
            let f = Fields::exact(file, line, 7)?;
            Ok(Record::Pose3 { id: f.id(1)?, pose: rpy_pose(&f, 2)? })
        }
        "EDGE3" => {
            let f = Fields::exact(file, line, 29)?;
            let info: [f64; 21] = f.nums(9)?;
            Ok(Record::Edge3 {
                from: f.id(1)?,
                to: f.id(2)?,
                measurement: rpy_pose(&f, 3)?,
                information: rpy_to_quaternion_information(&from_upper(&info)),
            })
        }
        _ => Err(unknown(file, Format::Toro, line)),
    }
}

fn parse_isam(file: &str, line: &Line<'_>) -> Result<Record, ParseError> {
    match line.tag() {
        "ODOMETRY" | "EDGE2" => {
            // EDGE2 i j dx dy dth R11 R12 R13 R22 R23 R33 (square-root information)
            let f = Fields::exact(file, line, 11)?;
            let [x, y, th] = f.nums(3)?;
            let r: [f64; 6] = f.nums(6)?;
            Ok(Record::Edge2 {
                from: f.id(1)?,
                to: f.id(2)?,
                measurement: pose2(x, y, th),
                information: from_sqrt_upper(&r),
            })
        }
        "LANDMARK" => {
            // LANDMARK i l dx dy R11 R12 R22
            let f = Fields::exact(file, line, 7)?;
            let [x, y] = f.nums(3)?;
            let r: [f64; 3] = f.nums(5)?;
            Ok(Record::IsamLandmark2 {
                pose: f.id(1)?,
                landmark: f.id(2)?,
                measurement: Point2::new(x, y),
                information: from_sqrt_upper(&r),
            })
        }
        "EDGE3" => {
            // EDGE3 i j x y z roll pitch yaw + 21 square-root information entries
            let f = Fields::exact(file, line, 29)?;
            let r: [f64; 21] = f.nums(9)?;
            let information: Matrix6<f64> = from_sqrt_upper(&r);
            Ok(Record::Edge3 {
                from: f.id(1)?,
                to: f.id(2)?,
                measurement: rpy_pose(&f, 3)?,
                information: rpy_to_quaternion_information(&information),
            })
        }
        "POINT3" => {
            // POINT3 i l x y z + 6 square-root information entries
            let f = Fields::exact(file, line, 11)?;
            let [x, y, z] = f.nums(3)?;
            let r: [f64; 6] = f.nums(6)?;
            Ok(Record::IsamLandmark3 {
                pose: f.id(1)?,
                landmark: f.id(2)?,
                measurement: Point3::new(x, y, z),
                information: from_sqrt_upper(&r),
            })
        }
        _ => Err(unknown(file, Format::Isam, line)),
    }
}

/// x y z qx qy qz qw starting at field `k`.
fn quat_pose(f: &Fields<'_, '_>, k: usize) -> Result<Pose3, ParseError> {
    let [x, y, z, qx, qy, qz, qw] = f.nums(k)?;
    let q = unit_quaternion(qx, qy, qz, qw).map_err(|_| f.error("zero quaternion: it is not a rotation"))?;
    Ok(geometry::pose3([x, y, z], q))
}

/// x y z roll pitch yaw starting at field `k`; R = Rz(yaw) Ry(pitch) Rx(roll).
fn rpy_pose(f: &Fields<'_, '_>, k: usize) -> Result<Pose3, ParseError> {
    let [x, y, z, roll, pitch, yaw] = f.nums(k)?;
    Ok(geometry::pose3([x, y, z], rotation_from_rpy(roll, pitch, yaw)))
}

/// A symmetric NxN matrix from its upper triangle, row by row (g2o's layout).
pub fn from_upper<const N: usize, const K: usize>(v: &[f64; K]) -> SMatrix<f64, N, N> {
    debug_assert_eq!(K, N * (N + 1) / 2);
    let mut m = SMatrix::<f64, N, N>::zeros();
    let mut k = 0;
    for i in 0..N {
        for j in i..N {
            m[(i, j)] = v[k];
            m[(j, i)] = v[k];
            k += 1;
        }
    }
    m
}

/// R^T R for an upper-triangular R given row by row (iSAM's square-root information).
pub fn from_sqrt_upper<const N: usize, const K: usize>(v: &[f64; K]) -> SMatrix<f64, N, N> {
    let mut r = SMatrix::<f64, N, N>::zeros();
    let mut k = 0;
    for i in 0..N {
        for j in i..N {
            r[(i, j)] = v[k];
            k += 1;
        }
    }
    r.transpose() * r
}

/// Re-expresses an information matrix over (x, y, z, roll, pitch, yaw) for
/// g2o's residual (x, y, z, qx, qy, qz).
///
/// For small rotations the quaternion's vector part is half the rotation
/// vector, and roll, pitch, yaw are its components about x, y, z: the
/// residuals relate by e_rpy = J e_quat with J = diag(1, 1, 1, 2, 2, 2), so
/// Omega_quat = J^T Omega_rpy J. An edge's chi2 then means the same in both.
pub fn rpy_to_quaternion_information(info: &Matrix6<f64>) -> Matrix6<f64> {
    let mut out = *info;
    for i in 0..6 {
        for j in 0..6 {
            let s = if i >= 3 { 2.0 } else { 1.0 } * if j >= 3 { 2.0 } else { 1.0 };
            out[(i, j)] *= s;
        }
    }
    out
}
