//! Property tests of the evaluator (DESIGN.md sections 3 and 4):
//!
//! - g2o round trips: what `write_problem` / `write_estimate` print reads back
//!   to the same graph, every number bitwise except rotation components, which
//!   may move by an ulp (see `Exact`; the strict version is an ignored test);
//! - nothing panics on any input: random bytes, random lines of every tag, and
//!   mutated real files all give `Ok` or an `Err` that names the file; chunked
//!   reading agrees with reading the whole file;
//! - the metrics are invariant under a global rigid motion, and the rigid
//!   alignment is the best rotation (never a reflection).
//!
//! Bounded to run in a few seconds in a debug build. The mutation tests seed
//! from the generated golden files and, when present, from the real datasets
//! (`$MAPBENCH_DATASETS`, or `../shared/datasets` beside the checkout).

// A test reports a failure by panicking.
#![allow(clippy::panic)]

use std::f64::consts::PI;
use std::path::PathBuf;
use std::sync::OnceLock;

use mapbench_evaluator::alignment::{align2, align3};
use mapbench_evaluator::chi2::chi2;
use mapbench_evaluator::formats::{Detector, Reader, detect, write_estimate, write_problem};
use mapbench_evaluator::geometry::{Pose2, Pose3};
use mapbench_evaluator::graph::{Graph, Planar, Space, Spatial, Value, Vertices};
use mapbench_evaluator::{
    Estimate, EvalError, Format, Named, ParseError, PoseGraph, evaluate, problem_stats, read_estimate, read_problem,
};
use nalgebra::{Isometry2, Isometry3, Matrix3, SMatrix, Translation3, UnitComplex, UnitQuaternion, Vector2, Vector3};
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;

/// `cases` cases, and no regression files written beside the sources.
fn config(cases: u32) -> ProptestConfig {
    ProptestConfig { failure_persistence: None, ..ProptestConfig::with_cases(cases) }
}

// ---------------------------------------------------------------------------
// Files
// ---------------------------------------------------------------------------

/// `$MAPBENCH_DATASETS`, or `../shared/datasets` beside the checkout.
fn datasets_dir() -> Option<PathBuf> {
    let candidates = [
        std::env::var_os("MAPBENCH_DATASETS").map(PathBuf::from),
        Some(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/datasets")),
    ];
    candidates.into_iter().flatten().find(|d| d.join("SOURCES.md").is_file())
}

fn golden(name: &str) -> Vec<u8> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden").join(name);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Small real files of every format and quirk (landmarks, EQUIV, FIX, no vertex lines, iSAM id spaces).
const DATASETS: &[&str] = &[
    "2d/intel_g2o.g2o",
    "2d/w100_toro.graph",
    "2d/dlr_landmarks.g2o",
    "2d/csail.g2o",
    "2d/eth_campus.g2o",
    "2d/victoria_park_isam.txt",
    "2d/citytrees10000_isam.txt",
    "2d/m3500_groundtruth.g2o",
    "3d/tinygrid3d.g2o",
    "3d/smallgrid3d.g2o",
    "3d/sphere400_isam.txt",
    "3d/sphere_smallnoise_hogman.graph",
    "3d/torus2000points_isam.txt",
];

/// The format to read a file with: iSAM files need it said (EDGE2/EDGE3 alone could be TORO).
fn format_of(name: &str) -> Option<Format> {
    name.ends_with("_isam.txt").then_some(Format::Isam)
}

/// The generated golden files (always present).
const GOLDEN: &[&str] =
    &["landmarks2d_problem.g2o", "landmarks2d_truth.g2o", "landmarks3d_problem.g2o", "landmarks3d_truth.g2o"];

/// A small valid piece of a file: its first `n` vertices and the lines among
/// them (files without vertex lines: the lines among the first `n` ids).
fn excerpt(text: &str, n: usize) -> String {
    let fields = |l: &str| l.split_ascii_whitespace().map(str::to_owned).collect::<Vec<_>>();
    let id = |f: &[String], k: usize| f.get(k).and_then(|s| s.parse::<u64>().ok());
    let is_vertex = |tag: &str| tag.starts_with("VERTEX");
    let mut keep: Vec<u64> = text
        .lines()
        .map(fields)
        .filter(|f| f.first().is_some_and(|t| is_vertex(t)))
        .filter_map(|f| id(&f, 1))
        .take(n)
        .collect();
    let has_vertices = !keep.is_empty();
    if !has_vertices {
        keep = (0..n as u64).collect();
    }
    let mut out = String::new();
    for line in text.lines() {
        let f = fields(line);
        let Some(tag) = f.first() else { continue };
        let ok = match tag.as_str() {
            "PARAMS_SE3OFFSET" => true,
            t if t.starts_with('#') => true,
            t if is_vertex(t) => id(&f, 1).is_some_and(|i| keep.contains(&i)),
            "FIX" => f[1..].iter().all(|s| s.parse::<u64>().is_ok_and(|i| keep.contains(&i))),
            // iSAM landmark ids may live in their own id space.
            "LANDMARK" | "POINT3" => id(&f, 1).is_some_and(|i| keep.contains(&i)),
            _ => id(&f, 1).is_some_and(|i| keep.contains(&i)) && id(&f, 2).is_some_and(|i| keep.contains(&i)),
        };
        if ok {
            out.push_str(line);
            out.push('\n');
        }
    }
    out
}

/// Small valid files to mutate: excerpts of the golden files and of the datasets.
fn seeds() -> &'static [(String, Vec<u8>)] {
    static SEEDS: OnceLock<Vec<(String, Vec<u8>)>> = OnceLock::new();
    SEEDS.get_or_init(|| {
        let mut out = Vec::new();
        for name in GOLDEN {
            let text = String::from_utf8(golden(name)).expect("golden files are text");
            out.push((name.to_string(), excerpt(&text, 12).into_bytes()));
        }
        match datasets_dir() {
            Some(dir) => {
                for name in DATASETS {
                    if let Ok(text) = std::fs::read_to_string(dir.join(name)) {
                        out.push((name.to_string(), excerpt(&text, 10).into_bytes()));
                    }
                }
            }
            None => eprintln!(
                "no datasets (set MAPBENCH_DATASETS or put them at ../shared/datasets): mutating golden files only"
            ),
        }
        out
    })
}

// ---------------------------------------------------------------------------
// Exact comparison of graphs
// ---------------------------------------------------------------------------

/// The numbers a value is made of, in a fixed order, each marked as a
/// rotation component or not.
trait Nums {
    fn nums(&self, out: &mut Numbers);
}

#[derive(Debug, Default)]
struct Numbers {
    values: Vec<f64>,
    rotation: Vec<bool>,
}

impl Numbers {
    fn push(&mut self, v: f64, rotation: bool) {
        self.values.push(v);
        self.rotation.push(rotation);
    }
}

impl<const R: usize, const C: usize> Nums for SMatrix<f64, R, C> {
    fn nums(&self, out: &mut Numbers) {
        self.iter().for_each(|&v| out.push(v, false));
    }
}

impl Nums for Pose2 {
    fn nums(&self, out: &mut Numbers) {
        out.push(self.translation.x, false);
        out.push(self.translation.y, false);
        out.push(self.rotation.re, true);
        out.push(self.rotation.im, true);
    }
}

impl Nums for Pose3 {
    fn nums(&self, out: &mut Numbers) {
        self.translation.vector.iter().for_each(|&v| out.push(v, false));
        self.rotation.coords.iter().for_each(|&v| out.push(v, true));
    }
}

/// A space whose values can be flattened into numbers.
trait Flat: Space<Pose: Nums, Point: Nums, PoseInfo: Nums, PointInfo: Nums> {}
impl<S: Space<Pose: Nums, Point: Nums, PoseInfo: Nums, PointInfo: Nums>> Flat for S {}

/// Everything a graph says, as integers and numbers.
#[derive(Debug, Default)]
struct Flattened {
    dim: u8,
    ids: Vec<u64>,
    kinds: Vec<bool>,
    ends: Vec<u32>,
    fixed: Vec<u32>,
    equivalences: Vec<(u32, u32)>,
    nums: Numbers,
    /// How many of `nums` belong to the vertices.
    vertex_nums: usize,
}

fn flatten_vertices<S: Flat>(v: &Vertices<S>, out: &mut Flattened) {
    out.dim = S::DIM.as_number();
    out.ids.extend(&v.ids);
    for value in &v.values {
        out.kinds.push(value.is_pose());
        match value {
            Value::Pose(p) => p.nums(&mut out.nums),
            Value::Landmark(l) => l.nums(&mut out.nums),
        }
    }
    out.vertex_nums = out.nums.values.len();
}

fn flatten_graph<S: Flat>(g: &Graph<S>, out: &mut Flattened) {
    flatten_vertices(&g.vertices, out);
    for e in &g.pose_edges {
        out.ends.extend([e.from, e.to]);
        e.measurement.nums(&mut out.nums);
        g.information(e).nums(&mut out.nums);
    }
    for e in &g.landmark_edges {
        out.ends.extend([e.pose, e.landmark]);
        e.measurement.nums(&mut out.nums);
        e.information.nums(&mut out.nums);
        e.offset.nums(&mut out.nums);
    }
    out.fixed.clone_from(&g.fixed);
    out.equivalences.clone_from(&g.equivalences);
}

/// How exactly a problem that was read survives a g2o write and read.
fn round_trip_exactness(p: &PoseGraph) -> Exact {
    let composed = match p {
        PoseGraph::Planar(g) => g.estimate_from_edges,
        PoseGraph::Spatial(g) => g.estimate_from_edges,
    };
    Exact::RotationUlps(if composed { 64 } else { 2 })
}

fn flat_problem(p: &PoseGraph) -> Flattened {
    let mut out = Flattened::default();
    match p {
        PoseGraph::Planar(g) => flatten_graph(g, &mut out),
        PoseGraph::Spatial(g) => flatten_graph(g, &mut out),
    }
    out
}

fn flat_estimate(e: &Estimate) -> Flattened {
    let mut out = Flattened::default();
    match e {
        Estimate::Planar(v) => flatten_vertices(v, &mut out),
        Estimate::Spatial(v) => flatten_vertices(v, &mut out),
    }
    out
}

impl Flattened {
    /// The vertices alone, as an estimate of the same text has them.
    fn vertices_only(mut self) -> Flattened {
        self.nums.values.truncate(self.vertex_nums);
        self.nums.rotation.truncate(self.vertex_nums);
        Flattened {
            dim: self.dim,
            ids: self.ids,
            kinds: self.kinds,
            nums: self.nums,
            vertex_nums: self.vertex_nums,
            ..Flattened::default()
        }
    }
}

/// How exactly two graphs must agree.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Exact {
    /// Every number bitwise (-0 and +0 count as the same: the writer prints -0 as 0 on purpose).
    Bitwise,
    /// Bitwise, except rotation components (cos/sin of a 2D angle, quaternion
    /// components), which may move by this many ulps of 1 in a write/read
    /// cycle: the angle printed is atan2(sin, cos) of the stored rotation, and a
    /// quaternion is normalised again on every read (2 ulps for rotations read
    /// from a file; more for rotations composed along a spanning tree, whose
    /// norms drift by a few ulps). `rotations_round_trip_bitwise` (ignored)
    /// holds the strict version.
    RotationUlps(u32),
}

fn same_number(x: f64, y: f64) -> bool {
    x.to_bits() == y.to_bits() || (x == 0.0 && y == 0.0)
}

fn same(what: &str, a: &Flattened, b: &Flattened, exact: Exact) -> Result<(), TestCaseError> {
    prop_assert_eq!(a.dim, b.dim, "{}: dimension", what);
    prop_assert_eq!(&a.ids, &b.ids, "{}: ids", what);
    prop_assert_eq!(&a.kinds, &b.kinds, "{}: vertex kinds", what);
    prop_assert_eq!(&a.ends, &b.ends, "{}: edge ends", what);
    prop_assert_eq!(&a.fixed, &b.fixed, "{}: fixed", what);
    prop_assert_eq!(&a.equivalences, &b.equivalences, "{}: equivalences", what);
    prop_assert_eq!(&a.nums.rotation, &b.nums.rotation, "{}: kinds of numbers", what);
    for (k, (&x, &y)) in a.nums.values.iter().zip(&b.nums.values).enumerate() {
        let ok = same_number(x, y)
            || matches!(exact, Exact::RotationUlps(n) if a.nums.rotation[k] && (x - y).abs() <= f64::from(n) * f64::EPSILON);
        prop_assert!(ok, "{}: number {} differs: {:?} vs {:?}", what, k, x, y);
    }
    Ok(())
}

fn all_finite(f: &Flattened) -> bool {
    f.nums.values.iter().all(|x| x.is_finite())
}

// ---------------------------------------------------------------------------
// Round trips
// ---------------------------------------------------------------------------

fn parsed<T>(r: Result<T, ParseError>) -> Result<T, TestCaseError> {
    r.map_err(|e| TestCaseError::fail(format!("unexpected parse error: {e}")))
}

/// read -> write -> read gives the same graph (see [`Exact`]), and the
/// estimate (vertex lines) of the same text round-trips too.
fn check_round_trip(text: &str, exact: Exact) -> Result<(), TestCaseError> {
    let g1 = parsed(read_problem("gen.g2o", text.as_bytes(), Some(Format::G2o)))?;
    let t1 = write_problem(&g1);
    prop_assert_eq!(detect("written.g2o", t1.as_bytes()).ok(), Some(Format::G2o));
    let g2 = parsed(read_problem("written.g2o", t1.as_bytes(), None))?;
    same("problem read/write/read", &flat_problem(&g1), &flat_problem(&g2), exact)?;
    if exact == Exact::Bitwise {
        prop_assert_eq!(&t1, &write_problem(&g2), "write_problem is not a fixed point");
    }

    let e1 = parsed(read_estimate("gen.g2o", text.as_bytes(), Some(Format::G2o)))?;
    same("estimate of the problem text", &flat_problem(&g1).vertices_only(), &flat_estimate(&e1), Exact::Bitwise)?;
    let s1 = write_estimate(&e1);
    let e2 = parsed(read_estimate("written.g2o", s1.as_bytes(), None))?;
    same("estimate read/write/read", &flat_estimate(&e1), &flat_estimate(&e2), exact)?;
    if exact == Exact::Bitwise {
        prop_assert_eq!(&s1, &write_estimate(&e2), "write_estimate is not a fixed point");
    }
    // The problem's vertex lines are the estimate's lines.
    let e3 = parsed(read_estimate("written.g2o", t1.as_bytes(), Some(Format::G2o)))?;
    same("estimate of the written problem", &flat_estimate(&e2), &flat_estimate(&e3), Exact::Bitwise)?;
    Ok(())
}

/// How a generated file prints its numbers.
#[derive(Debug, Clone, Copy)]
struct Layout {
    style: u8,
    crlf: bool,
    comments: bool,
}

impl Layout {
    fn num(self, v: f64) -> String {
        match self.style {
            0 => format!("{v:?}"),
            1 => format!("{v:e}"),
            _ => format!("{v}"),
        }
    }
    fn join(self, mut lines: Vec<String>) -> String {
        if self.comments {
            lines.insert(0, "# generated by properties.rs".into());
            lines.insert(lines.len() / 2, String::new());
            lines.push("   # trailing comment".into());
        }
        let sep = if self.crlf { "\r\n" } else { "\n" };
        let mut out = lines.join(sep);
        out.push_str(sep);
        out
    }
    fn nums(self, vs: &[f64]) -> String {
        vs.iter().map(|&v| self.num(v)).collect::<Vec<_>>().join(" ")
    }
}

fn layout() -> impl Strategy<Value = Layout> {
    (0u8..3, any::<bool>(), any::<bool>()).prop_map(|(style, crlf, comments)| Layout { style, crlf, comments })
}

/// Finite numbers of every magnitude (mostly ordinary ones).
fn wide() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -100.0..100.0f64,
        2 => prop::num::f64::NORMAL,
        1 => prop::num::f64::SUBNORMAL | prop::num::f64::ZERO,
        1 => Just(0.1),
    ]
}

/// Angles in and out of (-pi, pi].
fn angle() -> impl Strategy<Value = f64> {
    prop_oneof![4 => -10.0..10.0f64, 1 => Just(PI), 1 => Just(-PI), 1 => Just(0.0), 1 => wide()]
}

fn xyt() -> impl Strategy<Value = [f64; 3]> {
    (wide(), wide(), angle()).prop_map(|(x, y, t)| [x, y, t])
}

fn xy() -> impl Strategy<Value = [f64; 2]> {
    prop::array::uniform2(wide())
}

fn xyz() -> impl Strategy<Value = [f64; 3]> {
    prop::array::uniform3(wide())
}

/// Quaternions (qx, qy, qz, qw), not normalised, of any sign of w.
fn quaternion() -> impl Strategy<Value = [f64; 4]> {
    prop_oneof![
        1 => Just([0.0, 0.0, 0.0, 1.0]),
        6 => ([-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64], prop_oneof![Just(1.0), 1e-3..1e3f64])
            .prop_filter("not near zero", |(q, _)| q.iter().map(|x| x * x).sum::<f64>() > 1e-4)
            .prop_map(|(q, s)| q.map(|x| x * s)),
    ]
}

/// Distinct ids, dense and sparse, in random order.
fn ids(n: usize) -> impl Strategy<Value = Vec<u64>> {
    prop::collection::hash_set(prop_oneof![4 => 0u64..100, 1 => any::<u64>()], n)
        .prop_map(|s| s.into_iter().collect::<Vec<_>>())
        .prop_shuffle()
}

fn fix_line(ids: &[u64], fix: &[usize]) -> Option<String> {
    (!fix.is_empty()).then(|| {
        let list: Vec<String> = fix.iter().map(|&k| ids[k].to_string()).collect();
        format!("FIX {}", list.join(" "))
    })
}

/// A random valid 2D g2o problem: poses, landmarks, EDGE_SE2, EDGE_SE2_XY, FIX.
fn problem2() -> impl Strategy<Value = String> {
    (1usize..7, 0usize..5)
        .prop_flat_map(|(np, nl)| {
            (
                ids(np + nl),
                prop::collection::vec(xyt(), np),
                prop::collection::vec(xy(), nl),
                prop::collection::vec((0..np, 0..np, xyt(), prop::array::uniform6(wide())), 0..8),
                prop::collection::vec(
                    (0..np, 0..nl.max(1), xy(), prop::array::uniform3(wide())),
                    0..(if nl > 0 { 8 } else { 1 }),
                ),
                prop::collection::vec(0..np + nl, 0..3),
                Just((0..np + nl).collect::<Vec<usize>>()).prop_shuffle(),
                layout(),
            )
        })
        .prop_map(|(ids, poses, lms, pose_edges, lm_edges, fix, order, lay)| {
            let np = poses.len();
            let mut lines = Vec::new();
            for k in order {
                if k < np {
                    lines.push(format!("VERTEX_SE2 {} {}", ids[k], lay.nums(&poses[k])));
                } else {
                    lines.push(format!("VERTEX_XY {} {}", ids[k], lay.nums(&lms[k - np])));
                }
            }
            lines.extend(fix_line(&ids, &fix));
            for (i, j, z, info) in pose_edges {
                lines.push(format!("EDGE_SE2 {} {} {} {}", ids[i], ids[j], lay.nums(&z), lay.nums(&info)));
            }
            for (i, l, z, info) in lm_edges {
                lines.push(format!("EDGE_SE2_XY {} {} {} {}", ids[i], ids[np + l], lay.nums(&z), lay.nums(&info)));
            }
            lay.join(lines)
        })
}

/// A random valid 3D g2o problem: poses, points, EDGE_SE3:QUAT, EDGE_SE3_TRACKXYZ with
/// PARAMS_SE3OFFSET sensor offsets (identity and not), FIX.
fn problem3() -> impl Strategy<Value = String> {
    (1usize..6, 0usize..4, 1usize..4)
        .prop_flat_map(|(np, nl, no)| {
            (
                ids(np + nl),
                prop::collection::vec((xyz(), quaternion()), np),
                prop::collection::vec(xyz(), nl),
                prop::collection::vec((0..np, 0..np, (xyz(), quaternion()), prop::array::uniform21(wide())), 0..6),
                prop::collection::vec(
                    (0..np, 0..nl.max(1), 0..no, xyz(), prop::array::uniform6(wide())),
                    0..(if nl > 0 { 6 } else { 1 }),
                ),
                (
                    prop::collection::hash_set(0u64..1000, no).prop_map(|s| s.into_iter().collect::<Vec<_>>()),
                    prop::collection::vec(([-2.0..2.0f64, -2.0..2.0f64, -2.0..2.0f64], quaternion()), no),
                ),
                prop::collection::vec(0..np + nl, 0..3),
                Just((0..np + nl).collect::<Vec<usize>>()).prop_shuffle(),
                layout(),
            )
        })
        .prop_map(|(ids, poses, lms, pose_edges, lm_edges, (param_ids, offsets), fix, order, lay)| {
            let np = poses.len();
            let mut lines = Vec::new();
            for (pid, (t, q)) in param_ids.iter().zip(&offsets) {
                lines.push(format!("PARAMS_SE3OFFSET {pid} {} {}", lay.nums(t), lay.nums(q)));
            }
            for k in order {
                if k < np {
                    let (t, q) = &poses[k];
                    lines.push(format!("VERTEX_SE3:QUAT {} {} {}", ids[k], lay.nums(t), lay.nums(q)));
                } else {
                    lines.push(format!("VERTEX_TRACKXYZ {} {}", ids[k], lay.nums(&lms[k - np])));
                }
            }
            lines.extend(fix_line(&ids, &fix));
            for (i, j, (t, q), info) in pose_edges {
                lines.push(format!(
                    "EDGE_SE3:QUAT {} {} {} {} {}",
                    ids[i],
                    ids[j],
                    lay.nums(&t),
                    lay.nums(&q),
                    lay.nums(&info)
                ));
            }
            for (i, l, o, z, info) in lm_edges {
                lines.push(format!(
                    "EDGE_SE3_TRACKXYZ {} {} {} {} {}",
                    ids[i],
                    ids[np + l],
                    param_ids[o],
                    lay.nums(&z),
                    lay.nums(&info)
                ));
            }
            lay.join(lines)
        })
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn planar_problems_round_trip(text in problem2()) {
        check_round_trip(&text, Exact::RotationUlps(2))?;
    }

    #[test]
    fn spatial_problems_round_trip(text in problem3()) {
        check_round_trip(&text, Exact::RotationUlps(2))?;
    }
}

/// The strict form of the round trip: every number bitwise, and the written
/// text a fixed point. It fails today (see [`Exact::RotationUlps`]):
/// `VERTEX_SE2 0 0 0 -0.49904` is written back with angle -0.49904000000000004
/// (atan2 of the stored cos/sin), and a quaternion that was normalised and
/// written, e.g. (-0.5701567025720028, -0.3426224794676055, 0.5631507582915446,
/// 0.49029827096508216), moves by an ulp when it is normalised again on read.
#[test]
fn rotations_round_trip_bitwise() {
    for text in [
        "VERTEX_SE2 0 0 0 -0.49904\n",
        "VERTEX_SE3:QUAT 0 0 0 0 -0.5701567025720028 -0.3426224794676055 0.5631507582915446 0.49029827096508216\n",
    ] {
        check_round_trip(text, Exact::Bitwise).unwrap_or_else(|e| panic!("{text}: {e}"));
    }
}

/// Real files: read -> write (g2o) -> read gives the same graph, whatever the source format.
#[test]
fn real_files_round_trip() {
    let mut files: Vec<(String, Vec<u8>)> = GOLDEN.iter().map(|n| (n.to_string(), golden(n))).collect();
    match datasets_dir() {
        Some(dir) => {
            for name in ["2d/intel_g2o.g2o", "2d/w100_toro.graph", "3d/tinygrid3d.g2o", "3d/sphere400_isam.txt"] {
                files.push((name.to_string(), std::fs::read(dir.join(name)).expect("dataset is readable")));
            }
        }
        None => eprintln!("skipping the datasets: set MAPBENCH_DATASETS or put them at ../shared/datasets"),
    }
    for (name, bytes) in files {
        let g1 = read_problem(&name, &bytes, format_of(&name)).unwrap_or_else(|e| panic!("{e}"));
        let t1 = write_problem(&g1);
        let g2 = read_problem("written.g2o", t1.as_bytes(), None).expect("written file parses");
        let (mut a, b) = (flat_problem(&g1), flat_problem(&g2));
        a.equivalences.clear(); // EQUIV has no g2o form
        same(&name, &a, &b, round_trip_exactness(&g1)).unwrap_or_else(|e| panic!("{e}"));
    }
}

// ---------------------------------------------------------------------------
// Nothing panics
// ---------------------------------------------------------------------------

/// The file name the never-panic tests hand to the readers.
const FILE: &str = "fuzz/input.g2o";

/// An error names the file first and gives a reason.
fn named(e: &ParseError) -> Result<(), TestCaseError> {
    let s = e.to_string();
    prop_assert!(s.starts_with(FILE), "error does not start with the file name: {:?}", s);
    prop_assert!(s.len() > FILE.len() + 2 && !e.reason.trim().is_empty(), "error without a reason: {:?}", s);
    Ok(())
}

fn eval_named(e: &EvalError) -> Result<(), TestCaseError> {
    prop_assert!(!e.to_string().trim().is_empty(), "empty evaluation error: {:?}", e);
    Ok(())
}

fn detect_chunked(file: &str, a: &[u8], b: &[u8]) -> Result<Format, ParseError> {
    let mut d = Detector::new(file);
    d.feed(a)?;
    d.feed(b)?;
    d.finish()
}

fn problem_chunked(file: &str, format: Format, a: &[u8], b: &[u8]) -> Result<PoseGraph, ParseError> {
    let mut r = Reader::problem(file, format);
    r.feed(a)?;
    r.feed(b)?;
    r.finish_problem()
}

fn estimate_chunked(file: &str, format: Format, a: &[u8], b: &[u8]) -> Result<Estimate, ParseError> {
    let mut r = Reader::estimate(file, format);
    r.feed(a)?;
    r.feed(b)?;
    r.finish_estimate()
}

/// A file read whole and in two chunks: both fail, or both give the same.
fn agree<T>(
    whole: &Result<T, ParseError>,
    chunked: &Result<T, ParseError>,
    flat: fn(&T) -> Flattened,
) -> Result<(), TestCaseError> {
    match (whole, chunked) {
        (Ok(a), Ok(b)) => same("whole vs chunked", &flat(a), &flat(b), Exact::Bitwise),
        (Err(_), Err(e)) => named(e),
        (Ok(_), Err(e)) => Err(TestCaseError::fail(format!("whole file reads, chunked fails: {e}"))),
        (Err(e), Ok(_)) => Err(TestCaseError::fail(format!("chunked reads, whole file fails: {e}"))),
    }
}

/// What a caller does with a problem that was read: its numbers, its
/// evaluation against itself, and (when its numbers are finite) a g2o round trip.
fn use_problem(g: &PoseGraph) -> Result<(), TestCaseError> {
    let stats = problem_stats(g);
    prop_assert_eq!(stats.vertices, stats.poses + stats.landmarks);
    prop_assert_eq!(stats.edges, stats.odometry_edges + stats.loop_closure_edges + stats.landmark_edges);
    let closures = mapbench_evaluator::evaluation::loop_closures(g);
    prop_assert_eq!(closures.len(), stats.loop_closure_edges);
    prop_assert!(closures.iter().all(|&(a, b)| (a as usize) < stats.vertices && (b as usize) < stats.vertices));
    let initial = g.initial_estimate();
    let me = Named { name: FILE, estimate: &initial };
    match evaluate(g, me, Some(me), Some(me)) {
        Ok(ev) => prop_assert!(ev.chi2.total.is_nan() || ev.chi2.total == stats.chi2_initial),
        Err(e) => eval_named(&e)?,
    }
    let before = flat_problem(g);
    if all_finite(&before) {
        let text = write_problem(g);
        let again = parsed(read_problem(FILE, text.as_bytes(), Some(Format::G2o)))?;
        let mut before = before;
        before.equivalences.clear();
        same("accepted problem, written and read", &before, &flat_problem(&again), round_trip_exactness(g))?;
    }
    Ok(())
}

/// What a caller does with an estimate that was read: a round trip, and an
/// evaluation against itself on a problem of its vertices.
fn use_estimate(e: &Estimate) -> Result<(), TestCaseError> {
    let text = write_estimate(e);
    let again = parsed(read_estimate(FILE, text.as_bytes(), Some(Format::G2o)))?;
    same("accepted estimate, written and read", &flat_estimate(e), &flat_estimate(&again), Exact::RotationUlps(2))?;
    let problem = parsed(read_problem(FILE, text.as_bytes(), Some(Format::G2o)))?;
    let me = Named { name: FILE, estimate: e };
    if let Err(err) = evaluate(&problem, me, Some(me), None) {
        eval_named(&err)?;
    }
    Ok(())
}

/// Feeds `bytes` to every reader, with each format and none, whole and split at `split`.
fn exercise(bytes: &[u8], split: usize) -> Result<(), TestCaseError> {
    let (a, b) = bytes.split_at(split % (bytes.len() + 1));
    let detected = detect(FILE, bytes);
    if let Err(e) = &detected {
        named(e)?;
    }
    match (&detected, detect_chunked(FILE, a, b)) {
        (Ok(f), Ok(g)) => prop_assert_eq!(*f, g),
        (Err(_), Err(e)) => named(&e)?,
        (x, y) => prop_assert!(false, "detect whole {:?} vs chunked {:?}", x, y),
    }
    for format in [None, Some(Format::G2o), Some(Format::Toro), Some(Format::Isam)] {
        let problem = read_problem(FILE, bytes, format);
        match &problem {
            Ok(g) => use_problem(g)?,
            Err(e) => named(e)?,
        }
        let estimate = read_estimate(FILE, bytes, format);
        match &estimate {
            Ok(e) => use_estimate(e)?,
            Err(e) => named(e)?,
        }
        if let Some(f) = format {
            agree(&problem, &problem_chunked(FILE, f, a, b), flat_problem)?;
            agree(&estimate, &estimate_chunked(FILE, f, a, b), flat_estimate)?;
        }
    }
    Ok(())
}

/// A tag and its number of fields after the tag.
type Tag = (&'static str, usize);

/// Every tag of every format (and a few near misses) with its field count, in
/// families of one format and dimension: (vertex tags, other tags) of g2o 2D,
/// g2o 3D, TORO 2D, TORO 3D, iSAM 2D, iSAM 3D, and odd ones.
const TAGS: &[(&[Tag], &[Tag])] = &[
    (&[("VERTEX_SE2", 4), ("VERTEX_XY", 3)], &[("EDGE_SE2", 11), ("EDGE_SE2_XY", 7), ("FIX", 2)]),
    (
        &[("VERTEX_SE3:QUAT", 8), ("VERTEX_TRACKXYZ", 4)],
        &[("EDGE_SE3:QUAT", 30), ("EDGE_SE3_TRACKXYZ", 12), ("FIX", 2), ("PARAMS_SE3OFFSET", 8)],
    ),
    (&[("VERTEX2", 4)], &[("EDGE2", 11), ("EQUIV", 2)]),
    (&[("VERTEX3", 7)], &[("EDGE3", 29)]),
    (&[], &[("ODOMETRY", 11), ("EDGE2", 11), ("LANDMARK", 7)]),
    (&[], &[("EDGE3", 29), ("POINT3", 11)]),
    (&[("VERTEX", 4), ("vertex_se2", 4)], &[("#", 3), ("\u{feff}VERTEX_SE2", 4), ("FIX", 0)]),
];

/// Field values that reach every branch: small ids (so that edges find their
/// vertices), ordinary numbers, and the awkward ones.
const AWKWARD: &[&str] = &[
    "18446744073709551615",
    "18446744073709551614",
    "18446744073709551616",
    "4294967295",
    "4294967296",
    "-1",
    "-0",
    "1e308",
    "-1e308",
    "1.7976931348623157e308",
    "5e-324",
    "1e-320",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "infinity",
    "1e400",
    "0x1",
    "1.5.2",
    "1e",
    "+",
    ".",
    "é",
    "\u{0}",
    "3.141592653589793",
    "-3.141592653589793",
    "1e15",
    "99999999999999999999999",
];

fn token() -> impl Strategy<Value = String> {
    prop_oneof![
        60 => (0u64..6).prop_map(|i| i.to_string()),
        40 => (-4.0..4.0f64).prop_map(|v| format!("{v}")),
        1 => prop::sample::select(AWKWARD).prop_map(str::to_owned),
        1 => any::<u64>().prop_map(|v| v.to_string()),
        1 => "[!-~]{0,5}",
    ]
}

/// The text of one line: `tag`, then `arity` fields (or `n` when not `exact`),
/// the first ones `ids`, the rest from `fields`.
fn line_text((tag, arity): Tag, exact: bool, n: usize, ids: &[u64], fields: &[String]) -> String {
    let n = if exact { arity } else { n };
    let mut line = tag.to_owned();
    for (k, f) in fields[..n].iter().enumerate() {
        line.push(' ');
        match ids.get(k) {
            Some(id) => line.push_str(&id.to_string()),
            None => line.push_str(f),
        }
    }
    line
}

/// Fields for one line: (exact arity?, count if not, values).
fn fields() -> impl Strategy<Value = (bool, usize, Vec<String>)> {
    (prop::bool::weighted(0.97), 0usize..34, prop::collection::vec(token(), 34))
}

/// A line of any known tag.
fn any_line() -> impl Strategy<Value = String> {
    (any::<prop::sample::Index>(), any::<prop::sample::Index>(), fields()).prop_map(|(f, t, (exact, n, values))| {
        let (vertex, other) = TAGS[f.index(TAGS.len())];
        let tags: Vec<Tag> = vertex.iter().chain(other.iter()).copied().collect();
        line_text(tags[t.index(tags.len())], exact, n, &[], &values)
    })
}

/// Files of one format and dimension, mostly well formed: vertices with
/// distinct ids 0..k (when the format has vertex lines), then edges and other
/// lines among ids 0..=k, then a few lines of any tag.
fn soup() -> impl Strategy<Value = Vec<u8>> {
    use prop::sample::Index;
    (
        prop_oneof![6 => 0..TAGS.len() - 1, 1 => Just(TAGS.len() - 1)],
        prop::collection::vec((any::<Index>(), fields()), 0..8),
        prop::collection::vec((any::<Index>(), any::<Index>(), any::<Index>(), fields()), 0..10),
        prop_oneof![3 => Just(Vec::new()), 1 => prop::collection::vec(any_line(), 1..3)],
        any::<bool>(),
        any::<bool>(),
    )
        .prop_map(|(family, vertices, others, extra, crlf, last_nl)| {
            let (vertex_tags, other_tags) = TAGS[family];
            let mut lines = Vec::new();
            if !vertex_tags.is_empty() {
                for (id, (t, (exact, n, values))) in vertices.iter().enumerate() {
                    lines.push(line_text(vertex_tags[t.index(vertex_tags.len())], *exact, *n, &[id as u64], values));
                }
            }
            // Ids 0..=k: mostly the vertices', sometimes one more.
            let k = vertices.len().max(4) + 1;
            for (t, a, b, (exact, n, values)) in &others {
                let tag = other_tags[t.index(other_tags.len())];
                let (a, b) = (&(a.index(k) as u64), &(b.index(k) as u64));
                let ids = match tag.0 {
                    "PARAMS_SE3OFFSET" => vec![a % 2],
                    "EDGE_SE3_TRACKXYZ" => vec![*a, *b, a % 2],
                    _ => vec![*a, *b],
                };
                lines.push(line_text(tag, *exact, *n, &ids, values));
            }
            lines.extend(extra);
            let sep = if crlf { "\r\n" } else { "\n" };
            let mut s = lines.join(sep);
            if last_nl {
                s.push_str(sep);
            }
            s.into_bytes()
        })
}

/// One change to a file.
#[derive(Debug, Clone)]
enum Mutation {
    FlipBit(usize, u8),
    InsertByte(usize, u8),
    DeleteBytes(usize, usize),
    ReplaceNumber(usize, String),
    DropField(usize),
    DuplicateLine(usize),
    SwapLines(usize, usize),
    InsertLine(usize, String),
    Truncate(usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        2 => (any::<usize>(), 0u8..8).prop_map(|(p, b)| Mutation::FlipBit(p, b)),
        1 => (any::<usize>(), prop_oneof![Just(b'\n'), Just(b' '), Just(b'#'), Just(b'\r'), any::<u8>()])
            .prop_map(|(p, b)| Mutation::InsertByte(p, b)),
        1 => (any::<usize>(), 1usize..16).prop_map(|(p, n)| Mutation::DeleteBytes(p, n)),
        4 => (any::<usize>(), prop_oneof![prop::sample::select(AWKWARD).prop_map(str::to_owned), token()])
            .prop_map(|(k, s)| Mutation::ReplaceNumber(k, s)),
        2 => any::<usize>().prop_map(Mutation::DropField),
        2 => any::<usize>().prop_map(Mutation::DuplicateLine),
        1 => (any::<usize>(), any::<usize>()).prop_map(|(a, b)| Mutation::SwapLines(a, b)),
        2 => (any::<usize>(), any_line()).prop_map(|(k, l)| Mutation::InsertLine(k, l)),
        1 => any::<usize>().prop_map(Mutation::Truncate),
    ]
}

fn split_lines(bytes: &[u8]) -> Vec<Vec<u8>> {
    bytes.split(|&b| b == b'\n').map(<[u8]>::to_vec).collect()
}

fn join_lines(lines: &[Vec<u8>]) -> Vec<u8> {
    lines.join(&b'\n')
}

/// The positions of the whitespace-separated fields of a file: (line, field).
fn fields_of(lines: &[Vec<u8>]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    for (i, l) in lines.iter().enumerate() {
        let n = l.split(|b| b.is_ascii_whitespace()).filter(|f| !f.is_empty()).count();
        out.extend((0..n).map(|k| (i, k)));
    }
    out
}

fn replace_field(line: &[u8], k: usize, with: Option<&[u8]>) -> Vec<u8> {
    let fields: Vec<&[u8]> = line.split(|b| b.is_ascii_whitespace()).filter(|f| !f.is_empty()).collect();
    let mut out: Vec<&[u8]> = Vec::new();
    for (i, f) in fields.iter().enumerate() {
        if i != k {
            out.push(f);
        } else if let Some(w) = with {
            out.push(w);
        }
    }
    out.join(&b' ')
}

fn apply(bytes: &mut Vec<u8>, m: &Mutation) {
    let at = |p: usize, len: usize| p % (len + 1);
    match m {
        Mutation::FlipBit(p, bit) if !bytes.is_empty() => {
            let i = p % bytes.len();
            bytes[i] ^= 1 << bit;
        }
        Mutation::InsertByte(p, b) => {
            let i = at(*p, bytes.len());
            bytes.insert(i, *b);
        }
        Mutation::DeleteBytes(p, n) => {
            let i = at(*p, bytes.len());
            let j = (i + n).min(bytes.len());
            bytes.drain(i..j);
        }
        Mutation::ReplaceNumber(k, with) => {
            let mut lines = split_lines(bytes);
            // Only number-looking fields (not tags): most fields are numbers anyway.
            let fields: Vec<(usize, usize)> = fields_of(&lines).into_iter().filter(|&(_, f)| f > 0).collect();
            if let Some(&(l, f)) = fields.get(k % fields.len().max(1)) {
                lines[l] = replace_field(&lines[l], f, Some(with.as_bytes()));
                *bytes = join_lines(&lines);
            }
        }
        Mutation::DropField(k) => {
            let mut lines = split_lines(bytes);
            let fields = fields_of(&lines);
            if let Some(&(l, f)) = fields.get(k % fields.len().max(1)) {
                lines[l] = replace_field(&lines[l], f, None);
                *bytes = join_lines(&lines);
            }
        }
        Mutation::DuplicateLine(k) => {
            let mut lines = split_lines(bytes);
            let i = k % lines.len();
            let l = lines[i].clone();
            lines.insert(i, l);
            *bytes = join_lines(&lines);
        }
        Mutation::SwapLines(a, b) => {
            let mut lines = split_lines(bytes);
            let n = lines.len();
            lines.swap(a % n, b % n);
            *bytes = join_lines(&lines);
        }
        Mutation::InsertLine(k, line) => {
            let mut lines = split_lines(bytes);
            let i = k % (lines.len() + 1);
            lines.insert(i, line.clone().into_bytes());
            *bytes = join_lines(&lines);
        }
        Mutation::Truncate(p) => {
            let i = at(*p, bytes.len());
            bytes.truncate(i);
        }
        Mutation::FlipBit(..) => {}
    }
}

proptest! {
    #![proptest_config(config(512))]

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..256), split in any::<usize>()) {
        exercise(&bytes, split)?;
    }

    #[test]
    fn random_lines_never_panic(bytes in soup(), split in any::<usize>()) {
        exercise(&bytes, split)?;
    }

    #[test]
    fn mutated_files_never_panic(
        seed in any::<prop::sample::Index>(),
        mutations in prop::collection::vec(mutation(), 1..4),
        split in any::<usize>(),
    ) {
        let seeds = seeds();
        let (_, original) = &seeds[seed.index(seeds.len())];
        let mut bytes = original.clone();
        for m in &mutations {
            apply(&mut bytes, m);
        }
        exercise(&bytes, split)?;
    }
}

/// The unmutated seeds read, and their pieces survive every reader.
#[test]
fn seeds_read_and_split_anywhere() {
    for (name, bytes) in seeds() {
        let g = read_problem(name, bytes, format_of(name)).unwrap_or_else(|e| panic!("seed {name}: {e}"));
        assert!(problem_stats(&g).vertices > 0, "{name}");
        for split in [0, 1, bytes.len() / 3, bytes.len() / 2, bytes.len() - 1] {
            exercise(bytes, split).unwrap_or_else(|e| panic!("{name} split at {split}: {e}"));
        }
    }
}

// ---------------------------------------------------------------------------
// Metrics
// ---------------------------------------------------------------------------

/// splitmix64: a tiny deterministic generator for noise, seeded by proptest.
struct Noise(u64);

impl Noise {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        // Uniform in [-1, 1).
        (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// A rigid motion of the plane or of space, applied to every vertex.
trait Motion<S: Space> {
    fn apply(&self, v: &Value<S>) -> Value<S>;
}

impl Motion<Planar> for Isometry2<f64> {
    fn apply(&self, v: &Value<Planar>) -> Value<Planar> {
        match v {
            Value::Pose(p) => Value::Pose(self * p),
            Value::Landmark(l) => Value::Landmark(self.rotation * l + self.translation.vector),
        }
    }
}

impl Motion<Spatial> for Isometry3<f64> {
    fn apply(&self, v: &Value<Spatial>) -> Value<Spatial> {
        match v {
            Value::Pose(p) => Value::Pose(self * p),
            Value::Landmark(l) => Value::Landmark(self.rotation * l + self.translation.vector),
        }
    }
}

fn moved<S: Space>(v: &Vertices<S>, m: &impl Motion<S>) -> Vertices<S> {
    Vertices::from_columns(v.ids.clone(), v.values.iter().map(|x| m.apply(x)).collect(), v.lines.clone())
}

/// Every vertex perturbed by its own small motion of size `scale` (the same noise for the same seed).
fn noisy2(v: &Vertices<Planar>, seed: u64, scale: f64) -> Vertices<Planar> {
    let mut n = Noise(seed);
    let values = v
        .values
        .iter()
        .map(|x| {
            let d = Isometry2::new(Vector2::new(n.next(), n.next()) * scale, n.next() * scale);
            match x {
                Value::Pose(p) => Value::Pose(p * d),
                Value::Landmark(l) => Value::Landmark(l + d.translation.vector),
            }
        })
        .collect();
    Vertices::from_columns(v.ids.clone(), values, v.lines.clone())
}

fn noisy3(v: &Vertices<Spatial>, seed: u64, scale: f64) -> Vertices<Spatial> {
    let mut n = Noise(seed);
    let values = v
        .values
        .iter()
        .map(|x| {
            let t = Vector3::new(n.next(), n.next(), n.next()) * scale;
            let r = Vector3::new(n.next(), n.next(), n.next()) * scale;
            let d = Isometry3::new(t, r);
            match x {
                Value::Pose(p) => Value::Pose(p * d),
                Value::Landmark(l) => Value::Landmark(l + t),
            }
        })
        .collect();
    Vertices::from_columns(v.ids.clone(), values, v.lines.clone())
}

/// A golden problem and its truth, read once.
struct Case<S: Space> {
    problem: PoseGraph,
    truth: Vertices<S>,
}

fn planar_case() -> &'static Case<Planar> {
    static CASE: OnceLock<Case<Planar>> = OnceLock::new();
    CASE.get_or_init(|| {
        let problem =
            read_problem("landmarks2d_problem.g2o", &golden("landmarks2d_problem.g2o"), None).expect("golden");
        let Ok(Estimate::Planar(truth)) = read_estimate("truth", &golden("landmarks2d_truth.g2o"), None) else {
            panic!("planar golden truth")
        };
        Case { problem, truth }
    })
}

fn spatial_case() -> &'static Case<Spatial> {
    static CASE: OnceLock<Case<Spatial>> = OnceLock::new();
    CASE.get_or_init(|| {
        let problem =
            read_problem("landmarks3d_problem.g2o", &golden("landmarks3d_problem.g2o"), None).expect("golden");
        let Ok(Estimate::Spatial(truth)) = read_estimate("truth", &golden("landmarks3d_truth.g2o"), None) else {
            panic!("spatial golden truth")
        };
        Case { problem, truth }
    })
}

fn graph2(p: &PoseGraph) -> &Graph<Planar> {
    match p {
        PoseGraph::Planar(g) => g,
        PoseGraph::Spatial(_) => unreachable!("a planar golden problem"),
    }
}

fn graph3(p: &PoseGraph) -> &Graph<Spatial> {
    match p {
        PoseGraph::Spatial(g) => g,
        PoseGraph::Planar(_) => unreachable!("a spatial golden problem"),
    }
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()).max(f64::MIN_POSITIVE)
}

/// Scores `estimate` against `truth` on the case's problem.
fn score(problem: &PoseGraph, estimate: Estimate, truth: Estimate) -> mapbench_evaluator::evaluation::Comparison {
    let e = evaluate(
        problem,
        Named { name: "estimate", estimate: &estimate },
        Some(Named { name: "truth", estimate: &truth }),
        None,
    )
    .expect("a golden estimate fits its problem");
    e.truth.expect("a truth was given")
}

fn mean_square_norm(points: impl Iterator<Item = f64>) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for p in points {
        sum += p;
        n += 1;
    }
    sum / n.max(1) as f64
}

proptest! {
    #![proptest_config(config(64))]

    #[test]
    fn planar_chi2_and_scores_are_invariant_under_a_rigid_motion(
        x in -1e3..1e3f64, y in -1e3..1e3f64, th in -PI..PI, seed in any::<u64>(), scale in 0.0..0.5f64,
    ) {
        let case = planar_case();
        let g = graph2(&case.problem);
        let motion = Isometry2::new(Vector2::new(x, y), th);
        let estimate = noisy2(&case.truth, seed, scale);
        let c1 = chi2(g, &estimate.values).total;
        let c2 = chi2(g, &moved(&estimate, &motion).values).total;
        prop_assert!(close(c1, c2, 1e-9), "chi2 {} vs {} after a rigid motion", c1, c2);

        // The truth, moved, scored against the truth: perfect.
        let truth = Estimate::Planar(case.truth.clone());
        let c = score(&case.problem, Estimate::Planar(moved(&case.truth, &motion)), truth);
        let size = 1.0 + mean_square_norm(case.truth.values.iter().map(|v| v.position().norm_squared()));
        prop_assert!(c.accuracy.mse_xy < 1e-18 * size, "mse_xy {}", c.accuracy.mse_xy);
        prop_assert!(c.accuracy.mse_theta < 1e-18, "mse_theta {}", c.accuracy.mse_theta);
        prop_assert!(close(c.chi2_ratio, 1.0, 1e-9), "chi2_ratio {}", c.chi2_ratio);
        // The alignment undoes the motion.
        prop_assert!((c.accuracy.alignment_angle + th).abs() < 1e-9, "alignment angle {} for {}", c.accuracy.alignment_angle, th);
    }

    #[test]
    fn spatial_chi2_and_scores_are_invariant_under_a_rigid_motion(
        t in [-1e3..1e3f64, -1e3..1e3f64, -1e3..1e3f64],
        r in [-PI..PI, -PI..PI, -PI..PI],
        seed in any::<u64>(),
        scale in 0.0..0.5f64,
    ) {
        let case = spatial_case();
        let g = graph3(&case.problem);
        let motion = Isometry3::from_parts(
            Translation3::new(t[0], t[1], t[2]),
            UnitQuaternion::from_euler_angles(r[0], r[1], r[2]),
        );
        let estimate = noisy3(&case.truth, seed, scale);
        let c1 = chi2(g, &estimate.values).total;
        let c2 = chi2(g, &moved(&estimate, &motion).values).total;
        prop_assert!(close(c1, c2, 1e-9), "chi2 {} vs {} after a rigid motion", c1, c2);

        let truth = Estimate::Spatial(case.truth.clone());
        let c = score(&case.problem, Estimate::Spatial(moved(&case.truth, &motion)), truth);
        let size = 1.0 + mean_square_norm(case.truth.values.iter().map(|v| v.position().norm_squared()));
        prop_assert!(c.accuracy.mse_xy < 1e-18 * size, "mse_xy {}", c.accuracy.mse_xy);
        prop_assert!(c.accuracy.mse_theta < 1e-18, "mse_theta {}", c.accuracy.mse_theta);
        prop_assert!(close(c.chi2_ratio, 1.0, 1e-9), "chi2_ratio {}", c.chi2_ratio);
        prop_assert!((c.accuracy.alignment_angle - motion.rotation.angle()).abs() < 1e-9);
    }

    #[test]
    fn planar_noise_increases_mse_and_mse_is_symmetric(seed in any::<u64>(), scale in 1e-3..0.1f64) {
        let case = planar_case();
        let truth = || Estimate::Planar(case.truth.clone());
        let one = score(&case.problem, Estimate::Planar(noisy2(&case.truth, seed, scale)), truth());
        let two = score(&case.problem, Estimate::Planar(noisy2(&case.truth, seed, 2.0 * scale)), truth());
        prop_assert!(one.accuracy.mse_xy > 0.0 && one.accuracy.mse_theta > 0.0);
        prop_assert!(two.accuracy.mse_xy > 2.0 * one.accuracy.mse_xy, "{} vs {}", two.accuracy.mse_xy, one.accuracy.mse_xy);
        prop_assert!(two.accuracy.mse_theta > 2.0 * one.accuracy.mse_theta);
        // Swapping estimate and reference changes neither MSE, and inverts the chi2 ratio.
        let back = score(&case.problem, truth(), Estimate::Planar(noisy2(&case.truth, seed, scale)));
        prop_assert!(close(one.accuracy.mse_xy, back.accuracy.mse_xy, 1e-9));
        prop_assert!(close(one.accuracy.mse_theta, back.accuracy.mse_theta, 1e-9));
        prop_assert!(close(one.chi2_ratio * back.chi2_ratio, 1.0, 1e-12));
    }

    #[test]
    fn spatial_noise_increases_mse_and_mse_is_symmetric(seed in any::<u64>(), scale in 1e-3..0.1f64) {
        let case = spatial_case();
        let truth = || Estimate::Spatial(case.truth.clone());
        let one = score(&case.problem, Estimate::Spatial(noisy3(&case.truth, seed, scale)), truth());
        let two = score(&case.problem, Estimate::Spatial(noisy3(&case.truth, seed, 2.0 * scale)), truth());
        prop_assert!(one.accuracy.mse_xy > 0.0 && one.accuracy.mse_theta > 0.0);
        prop_assert!(two.accuracy.mse_xy > 2.0 * one.accuracy.mse_xy, "{} vs {}", two.accuracy.mse_xy, one.accuracy.mse_xy);
        prop_assert!(two.accuracy.mse_theta > 2.0 * one.accuracy.mse_theta);
        let back = score(&case.problem, truth(), Estimate::Spatial(noisy3(&case.truth, seed, scale)));
        prop_assert!(close(one.accuracy.mse_xy, back.accuracy.mse_xy, 1e-9));
        prop_assert!(close(one.accuracy.mse_theta, back.accuracy.mse_theta, 1e-9));
        prop_assert!(close(one.chi2_ratio * back.chi2_ratio, 1.0, 1e-12));
    }
}

/// sum |R a + t - b|^2 with the best translation for R.
fn cost3(a: &[Vector3<f64>], b: &[Vector3<f64>], r: &UnitQuaternion<f64>) -> f64 {
    let n = a.len() as f64;
    let ca = a.iter().sum::<Vector3<f64>>() / n;
    let cb = b.iter().sum::<Vector3<f64>>() / n;
    let t = cb - r * ca;
    a.iter().zip(b).map(|(p, q)| (r * p + t - q).norm_squared()).sum()
}

fn cost2(a: &[Vector2<f64>], b: &[Vector2<f64>], r: &UnitComplex<f64>) -> f64 {
    let n = a.len() as f64;
    let ca = a.iter().sum::<Vector2<f64>>() / n;
    let cb = b.iter().sum::<Vector2<f64>>() / n;
    let t = cb - r * ca;
    a.iter().zip(b).map(|(p, q)| (r * p + t - q).norm_squared()).sum()
}

fn points3(n: std::ops::Range<usize>) -> impl Strategy<Value = Vec<Vector3<f64>>> {
    prop::collection::vec([-10.0..10.0f64, -10.0..10.0f64, -10.0..10.0f64], n)
        .prop_map(|v| v.into_iter().map(Vector3::from).collect())
}

/// How the reference of an alignment test is made from the estimate.
#[derive(Debug, Clone)]
enum Reference {
    /// A rigid motion (roll, pitch, yaw, translation) plus noise.
    Rigid([f64; 3], [f64; 3], f64),
    /// A mirror image through a plane with this normal: the best orthogonal map is a reflection.
    Mirror([f64; 3]),
    /// Unrelated points.
    Random(Vec<Vector3<f64>>),
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn spatial_alignment_is_the_best_rotation_and_never_a_reflection(
        a in points3(4..16),
        reference in prop_oneof![
            ([-PI..PI, -PI..PI, -PI..PI], [-50.0..50.0f64, -50.0..50.0f64, -50.0..50.0f64], 0.0..0.5f64)
                .prop_map(|(r, t, s)| Reference::Rigid(r, t, s)),
            [-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64]
                .prop_filter("a normal", |n| n.iter().map(|x| x * x).sum::<f64>() > 1e-2)
                .prop_map(Reference::Mirror),
            points3(16..17).prop_map(Reference::Random),
        ],
        probes in prop::collection::vec([-PI..PI, -PI..PI, -PI..PI], 8),
    ) {
        let b: Vec<Vector3<f64>> = match &reference {
            Reference::Rigid(r, t, s) => {
                let rot = UnitQuaternion::from_euler_angles(r[0], r[1], r[2]);
                let mut noise = Noise(a.len() as u64);
                a.iter().map(|p| rot * p + Vector3::from(*t) + Vector3::new(noise.next(), noise.next(), noise.next()) * *s).collect()
            }
            Reference::Mirror(n) => {
                let n = Vector3::from(*n).normalize();
                a.iter().map(|p| p - 2.0 * n.dot(p) * n).collect()
            }
            Reference::Random(b) => b[..a.len()].to_vec(),
        };
        let Ok(al) = align3(&a, &b) else { return Ok(()) };
        let m: Matrix3<f64> = *al.rotation.to_rotation_matrix().matrix();
        prop_assert!((m.determinant() - 1.0).abs() < 1e-12, "determinant {}", m.determinant());
        prop_assert!((m.transpose() * m - Matrix3::identity()).norm() < 1e-12);
        // Its translation is the best one for its rotation.
        let n = a.len() as f64;
        let (ca, cb) = (a.iter().sum::<Vector3<f64>>() / n, b.iter().sum::<Vector3<f64>>() / n);
        prop_assert!((al.translation - (cb - al.rotation * ca)).norm() < 1e-9 * (1.0 + cb.norm()));
        // No rotation does better: not nearby ones, not far ones, not the identity.
        let best = cost3(&a, &b, &al.rotation);
        let tol = 1e-9 * (1.0 + best + b.iter().map(|q| (q - cb).norm_squared()).sum::<f64>());
        let mut others: Vec<UnitQuaternion<f64>> = probes.iter().map(|r| UnitQuaternion::from_euler_angles(r[0], r[1], r[2])).collect();
        others.push(UnitQuaternion::identity());
        for axis in [Vector3::x_axis(), Vector3::y_axis(), Vector3::z_axis()] {
            for d in [-1e-3, 1e-3] {
                others.push(UnitQuaternion::from_axis_angle(&axis, d) * al.rotation);
            }
        }
        for o in &others {
            let c = cost3(&a, &b, o);
            prop_assert!(best <= c + tol, "rotation {:?} costs {} < {} of the alignment ({:?})", o, c, best, reference);
        }
        if let Reference::Rigid(r, _, 0.0) = reference {
            let rot = UnitQuaternion::from_euler_angles(r[0], r[1], r[2]);
            prop_assert!(al.rotation.angle_to(&rot) < 1e-7);
        }
    }

    #[test]
    fn planar_alignment_is_the_best_rotation(
        a in prop::collection::vec([-10.0..10.0f64, -10.0..10.0f64], 2..16),
        th in -PI..PI,
        t in [-50.0..50.0f64, -50.0..50.0f64],
        s in 0.0..0.5f64,
        mirror in any::<bool>(),
        probes in prop::collection::vec(-PI..PI, 8),
    ) {
        let a: Vec<Vector2<f64>> = a.into_iter().map(Vector2::from).collect();
        let rot = UnitComplex::new(th);
        let mut noise = Noise(a.len() as u64);
        let b: Vec<Vector2<f64>> = a
            .iter()
            .map(|p| {
                let p = if mirror { Vector2::new(p.x, -p.y) } else { *p };
                rot * p + Vector2::from(t) + Vector2::new(noise.next(), noise.next()) * s
            })
            .collect();
        let Ok(al) = align2(&a, &b) else { return Ok(()) };
        let best = cost2(&a, &b, &al.rotation);
        let tol = 1e-9 * (1.0 + b.iter().map(|q| q.norm_squared()).sum::<f64>());
        for o in probes.iter().copied().chain([0.0, al.angle() + 1e-3, al.angle() - 1e-3]) {
            let c = cost2(&a, &b, &UnitComplex::new(o));
            prop_assert!(best <= c + tol, "angle {} costs {} < {}", o, c, best);
        }
        if !mirror && s == 0.0 {
            prop_assert!(al.rotation.angle_to(&rot).abs() < 1e-9);
        }
    }
}

// ---------------------------------------------------------------------------
// Regressions: inputs the fuzzers found (see fuzz/README.md)
// ---------------------------------------------------------------------------

/// Feeds one input to every reader, as the never-panic properties do.
fn regression(bytes: &[u8]) {
    for split in [0, bytes.len() / 2, bytes.len()] {
        exercise(bytes, split).unwrap_or_else(|e| panic!("{e}"));
    }
}

/// An iSAM file whose landmark ids collide with its pose ids, with a pose id
/// of u64::MAX: the landmark id shift (max pose id + 1) overflowed
/// ("attempt to add with overflow" in formats/build.rs, resolve_isam_landmark_ids).
#[test]
fn isam_landmark_shift_past_the_largest_id() {
    regression(b"ODOMETRY 18446744073709551615 0 1 0 0 1 0 0 1 0 1\nLANDMARK 0 0 1 1 1 0 1\n");
}
