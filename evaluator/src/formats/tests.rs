//! Reading rules: what each format means, and a clear error for every kind of bad input.

use nalgebra::Matrix3;

use super::*;
use crate::geometry::pose2;
use crate::graph::{PoseGraph, Value};

fn problem(text: &str) -> Result<PoseGraph, ParseError> {
    read_problem("f.g2o", text.as_bytes(), None)
}

fn planar(text: &str, format: Option<Format>) -> crate::graph::Graph<crate::graph::Planar> {
    match read_problem("f", text.as_bytes(), format) {
        Ok(PoseGraph::Planar(g)) => g,
        other => panic!("expected a 2D graph, got {other:?}"),
    }
}

fn error(text: &str) -> ParseError {
    problem(text).expect_err("must be refused")
}

const TWO_POSES: &str = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n";

#[test]
fn blank_lines_comments_and_crlf_are_fine() {
    let text =
        "# a comment\r\n\r\nVERTEX_SE2 0 0 0 0\r\n   \r\nVERTEX_SE2 1 1 0 0\r\n# more\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1";
    let g = planar(text, None);
    assert_eq!(g.vertices.len(), 2);
    assert_eq!(g.pose_edges.len(), 1);
}

#[test]
fn each_bad_input_names_file_line_and_reason() {
    let cases: &[(&str, usize, &str)] = &[
        ("VERTEX_SE2 0 0 0 0\nFOO 1 2\n", 2, "unknown tag 'FOO'"),
        ("VERTEX_SE2 0 0 0\n", 1, "VERTEX_SE2 needs 4 fields after the tag, found 3"),
        ("VERTEX_SE2 0 0 0 0 5\n", 1, "needs 4 fields"),
        ("VERTEX_SE2 0 nan 0 0\n", 1, "is not finite"),
        ("VERTEX_SE2 0 inf 0 0\n", 1, "is not finite"),
        ("VERTEX_SE2 0 1e400 0 0\n", 1, "is not finite"),
        ("VERTEX_SE2 0 abc 0 0\n", 1, "('abc') is not a number"),
        ("VERTEX_SE2 -1 0 0 0\n", 1, "is not a vertex id"),
        ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 0 1 1 1\n", 2, "duplicate vertex id 0 (first defined on line 1)"),
        ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0\nEDGE_SE2 0 7 1 0 0 1 0 0 1 0 1\n", 3, "refers to vertex 7"),
        ("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 0\n", 1, "zero quaternion"),
        ("VERTEX_SE2 0 0 0 0\nVERTEX_SE3:QUAT 1 0 0 0 0 0 0 1\n", 2, "a 3D line in a 2D file"),
        ("VERTEX_SE2 0 0 0 0\nVERTEX_XY 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n", 3, "vertex 1 is a landmark"),
        ("VERTEX_SE2 0 0 0 0\nVERTEX2 1 0 0 0\n", 2, "one file, one format"),
        ("VERTEX_SE2 0 0 0 0\nFIX 9\n", 2, "FIX refers to vertex 9"),
    ];
    for (text, line, reason) in cases {
        let e = error(text);
        assert_eq!(e.file, "f.g2o", "{text:?}");
        assert_eq!(e.line, *line, "{text:?}: {e}");
        assert!(e.reason.contains(reason), "{text:?}: got '{e}', want '{reason}'");
        assert!(e.to_string().starts_with(&format!("f.g2o:{line}: ")), "{e}");
    }
}

#[test]
fn empty_and_binary_files_are_refused() {
    assert!(error("").reason.contains("empty file"));
    assert!(error("\n\n# only a comment\n").reason.contains("empty file"));
    let e = read_problem("bin", &[0x89, b'P', b'N', b'G', 0xff, 0xfe, b'\n'], None).expect_err("binary");
    assert!(e.reason.contains("not a text file"), "{e}");
    let e = read_problem("nul", b"\0\0\0\0", None).expect_err("NULs");
    assert!(e.reason.contains("unknown tag"), "{e}");
}

#[test]
fn edge_only_toro_or_isam_files_need_a_format() {
    let text = "EDGE2 0 1 1 0 0 1 0 1 1 0 0\n";
    let e = read_problem("f.txt", text.as_bytes(), None).expect_err("ambiguous");
    assert!(e.reason.contains("--format toro or --format isam"), "{e}");
    assert_eq!(planar(text, Some(Format::Toro)).pose_edges.len(), 1);
    assert_eq!(planar(text, Some(Format::Isam)).pose_edges.len(), 1);
    // A tag of another format under an explicit format is unknown there.
    let e = read_problem("f", b"VERTEX2 0 0 0 0\n", Some(Format::Isam)).expect_err("not iSAM");
    assert!(e.reason.contains("unknown tag 'VERTEX2' for the isam format"), "{e}");
}

#[test]
fn toro_information_order_is_xx_xy_yy_tt_xt_yt() {
    let g = planar("VERTEX2 0 0 0 0\nVERTEX2 1 1 0 0\nEDGE2 0 1 1 0 0 1 2 3 4 5 6\n", None);
    let want = Matrix3::new(1.0, 2.0, 5.0, 2.0, 3.0, 6.0, 5.0, 6.0, 4.0);
    assert_eq!(*g.information(&g.pose_edges[0]), want);
}

#[test]
fn isam_information_is_the_square_of_the_square_root() {
    let g = planar("ODOMETRY 0 1 1 0 0 1 2 3 4 5 6\n", None);
    let r = Matrix3::new(1.0, 2.0, 3.0, 0.0, 4.0, 5.0, 0.0, 0.0, 6.0);
    assert_eq!(*g.information(&g.pose_edges[0]), r.transpose() * r);
}

#[test]
fn problems_without_vertex_lines_compose_along_a_spanning_tree() {
    // 0 -> 1 -> 2 by odometry, 2 -> 3 written backwards (3 seen from 2 is given as 2 seen from 3).
    let text = "ODOMETRY 0 1 1 0 1.5707963267948966 1 0 0 1 0 1\n\
                ODOMETRY 1 2 2 0 0 1 0 0 1 0 1\n\
                EDGE2 3 2 1 0 0 1 0 0 1 0 1\n\
                LANDMARK 2 9 0 1 1 0 1\n";
    let g = planar(text, Some(Format::Isam));
    assert!(g.estimate_from_edges);
    let at = |id: u64| g.vertices.values[g.vertices.index_of(id).expect("vertex") as usize];
    let close = |a: crate::geometry::Pose2, b: crate::geometry::Pose2| {
        (a.translation.vector - b.translation.vector).norm() < 1e-12 && a.rotation.angle_to(&b.rotation).abs() < 1e-12
    };
    let Value::Pose(p2) = at(2) else { panic!("pose") };
    assert!(close(p2, pose2(1.0, 2.0, std::f64::consts::FRAC_PI_2)), "{p2:?}");
    let Value::Pose(p3) = at(3) else { panic!("pose") };
    assert!(close(p3, pose2(1.0, 1.0, std::f64::consts::FRAC_PI_2)), "{p3:?}");
    let Value::Landmark(l) = at(9) else { panic!("landmark") };
    assert!((l - nalgebra::Vector2::new(0.0, 2.0)).norm() < 1e-12, "{l:?}");
    // Composed from the edges, the initial estimate fits the spanning-tree edges exactly.
    let stats = crate::evaluation::problem_stats(&PoseGraph::Planar(g));
    assert!(stats.chi2_initial < 1e-20, "{}", stats.chi2_initial);
}

#[test]
fn fix_and_equiv_are_kept() {
    let g = planar(&format!("{TWO_POSES}FIX 1\n"), None);
    assert_eq!(g.fixed, vec![1]);
    let g = planar("VERTEX2 0 0 0 0\nVERTEX2 1 0 0 0\nEQUIV 0 1\n", None);
    assert_eq!(g.equivalences, vec![(0, 1)]);
}

/// Found by the parse_problem fuzzer: a vertex fixed on many FIX lines was
/// kept once per mention, and all of them were written on one FIX line, past
/// the field limit, so the written problem did not read again.
#[test]
fn repeated_fix_is_kept_once_and_long_fix_lines_are_split() {
    let g = planar("VERTEX_SE2 0 0 0 0\nFIX  0 0 00\nFIX 0 0 0\nFIX 0 00 0 0 0\n", None);
    assert_eq!(g.fixed, vec![0]);

    // 40 fixed vertices: more ids than one line may hold.
    let mut text = String::new();
    for id in 0..40 {
        text.push_str(&format!("VERTEX_SE2 {id} {id} 0 0\n"));
    }
    text.push_str("FIX");
    for id in 0..40 {
        text.push_str(&format!(" {id}"));
        if id % 20 == 19 {
            text.push_str("\nFIX");
        }
    }
    text.push_str(" 7\n");
    let g = planar(&text, None);
    assert_eq!(g.fixed, (0..40).collect::<Vec<u32>>());
    let written = write_problem(&PoseGraph::Planar(g.clone()));
    assert!(written.lines().filter(|l| l.starts_with("FIX")).all(|l| l.split(' ').count() <= lines::MAX_FIELDS));
    assert_eq!(planar(&written, None).fixed, g.fixed);
}

#[test]
fn quaternions_are_normalised_on_read() {
    let text = "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 2\nVERTEX_SE3:QUAT 1 1 0 0 0 0 0.6 0.8\n";
    let Ok(PoseGraph::Spatial(g)) = problem(text) else { panic!("3D") };
    for v in &g.vertices.values {
        let Value::Pose(p) = v else { panic!("pose") };
        assert!((p.rotation.as_ref().norm() - 1.0).abs() < 1e-15);
    }
}

#[test]
fn estimates_skip_edge_lines_but_not_unknown_tags() {
    let e = read_estimate("e", format!("{TWO_POSES}EDGE_SE2 0 1 garbage\n").as_bytes(), None).expect("edges unread");
    assert_eq!(e.len(), 2);
    let err = read_estimate("e", b"VERTEX_SE2 0 0 0 0\nBOGUS\n", None).expect_err("unknown tag");
    assert_eq!(err.line, 2);
    let err = read_estimate("e", b"EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n", None).expect_err("no vertices");
    assert!(err.reason.contains("no vertex lines"), "{err}");
}

#[test]
fn written_g2o_reads_back_to_the_same_graph() {
    let text = "VERTEX_SE2 0 0.1 0.2 0.30000000000000004\nVERTEX_SE2 1 1e-7 -3.5 3.141592653589793\n\
                VERTEX_XY 2 0.1 0.7\nEDGE_SE2 0 1 1 0 0.25 11 1 2 22 3 33\nEDGE_SE2_XY 1 2 0.5 0.5 5 1 7\nFIX 0\n";
    let PoseGraph::Planar(a) = problem(text).expect("reads") else { panic!("2D") };
    let written = write_problem(&PoseGraph::Planar(a.clone()));
    let PoseGraph::Planar(b) = problem(&written).expect("reads back") else { panic!("2D") };
    assert_eq!(a.vertices.ids, b.vertices.ids);
    assert_eq!(a.vertices.values, b.vertices.values);
    assert_eq!(a.pose_edges, b.pose_edges);
    let informations = |g: &crate::graph::Graph<crate::graph::Planar>| {
        g.pose_edges.iter().map(|e| *g.information(e)).collect::<Vec<_>>()
    };
    assert_eq!(informations(&a), informations(&b), "each edge's matrix survives");
    assert_eq!(a.landmark_edges, b.landmark_edges);
    assert_eq!(a.fixed, b.fixed);
}

// ---------------------------------------------------------------------------
// The fast path (fast.rs) against the general path, line by line
// ---------------------------------------------------------------------------

/// The general path's record of one line of a g2o file (`None` for a line it
/// skips: blank, a comment, an edge in an estimate).
fn general(line: &[u8], vertices_only: bool) -> Result<Option<records::Record>, ParseError> {
    let text = lines::as_text("f", line, 1)?;
    let mut out = None;
    lines::for_each_line("f", text, 1, |l| {
        if !vertices_only || records::is_vertex_tag(Format::G2o, l.tag()) {
            out = Some(records::parse_line("f", Format::G2o, l)?);
        }
        Ok(())
    })?;
    Ok(out)
}

/// Whenever the fast path takes a line, the general path reads the same record
/// from it (or skips it too), and the fast path has used the whole line.
/// `Ok(true)`: taken; `Ok(false)`: handed to the general path.
fn agrees(line: &[u8], vertices_only: bool) -> Result<bool, String> {
    agrees_after(line, vertices_only, &mut fast::Repeats::default())
}

/// [`agrees`] with the information blocks of the lines read before.
fn agrees_after(line: &[u8], vertices_only: bool, repeats: &mut fast::Repeats) -> Result<bool, String> {
    let shown = String::from_utf8_lossy(line);
    let (record, used) = match fast::line(Format::G2o, vertices_only, line, repeats) {
        None => return Ok(false),
        Some(fast::Taken::Record(record, used)) => (Some(record), used),
        Some(fast::Taken::Skipped(used)) => (None, used),
    };
    if used != line.len() {
        return Err(format!("{shown:?}: used {used} of {} bytes", line.len()));
    }
    match general(line, vertices_only) {
        Ok(r) if r == record => Ok(true),
        other => Err(format!("{shown:?}: fast {record:?}, general {other:?}")),
    }
}

#[test]
fn the_fast_path_takes_the_plain_lines_of_the_four_pose_tags() {
    let plain = [
        "VERTEX_SE2 0 1.5 -2.25e-3 0.1\n",
        "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n",
        "VERTEX_SE3:QUAT 3 1 2 3 0 0 0 1\r\n",
        "EDGE_SE3:QUAT 0 1 1 2 3 0.1 0.2 0.3 0.9 1 0 0 0 0 0 1 0 0 0 0 1 0 0 0 4 0 0 4 0 4\n",
        "VERTEX_SE2\t7\t0 0 0  ",
    ];
    for line in plain {
        assert_eq!(agrees(line.as_bytes(), false), Ok(true), "{line:?}");
    }
    // An estimate's reader skips edge lines, as the general path does.
    assert!(matches!(
        fast::line(Format::G2o, true, plain[1].as_bytes(), &mut fast::Repeats::default()),
        Some(fast::Taken::Skipped(31))
    ));
    assert_eq!(agrees(plain[1].as_bytes(), true), Ok(true));
    assert_eq!(agrees(plain[0].as_bytes(), true), Ok(true));
    // Not ASCII: the general path checks that it is UTF-8.
    assert!(fast::line(Format::G2o, true, "EDGE_SE2 \u{661}\n".as_bytes(), &mut fast::Repeats::default()).is_none());
}

#[test]
fn a_repeated_information_block_reads_as_a_parse_of_it_would() {
    // One reader's lines in turn: the same block, then blocks that differ from
    // it in one byte, in a blank, in the line's end, or by what follows them.
    let lines = [
        "EDGE_SE2 0 1 1 0 0 100.0 0.0 0.0 100.0 0.0 400.0\n",
        "EDGE_SE2 1 2 0.5 0.25 -0.1 100.0 0.0 0.0 100.0 0.0 400.0\n",
        "EDGE_SE2 1 2 0.5 0.25 -0.1 100.0 0.0 0.0 100.0 0.0 400.5\n",
        "EDGE_SE2 1 2 0.5 0.25 -0.1 100.0 0.0 0.0 100.0 0.0 400.5 \n",
        "EDGE_SE2 1 2 0.5 0.25 -0.1 100.0 0.0 0.0 100.0 0.0 400.5 \r\n",
        "EDGE_SE2 1 2 0.5 0.25 -0.1 100.0 0.0 0.0 100.0 0.0 400.5 \r",
        "EDGE_SE2 1 2 0.5 0.25 -0.1 100.0  0.0 0.0 100.0 0.0 400.5 \r",
        "EDGE_SE2 3 4 7 8 9  100.0  0.0 0.0 100.0 0.0 400.5 \r",
        "EDGE_SE3:QUAT 0 1 1 2 3 0 0 0 1 1 0 0 0 0 0 1 0 0 0 0 1 0 0 0 4 0 0 4 0 4\n",
        "EDGE_SE3:QUAT 1 2 3 2 1 0.6 0 0 0.8 1 0 0 0 0 0 1 0 0 0 0 1 0 0 0 4 0 0 4 0 4\n",
        "EDGE_SE2 5 6 1 1 1  100.0  0.0 0.0 100.0 0.0 400.5 \r",
        "EDGE_SE3:QUAT 1 2 3 2 1 0.6 0 0 0.8 1 0 0 0 0 0 1 0 0 0 0 1 0 0 0 4 0 0 4 0 5\n",
    ];
    let mut repeats = fast::Repeats::default();
    for line in lines {
        assert_eq!(agrees_after(line.as_bytes(), false, &mut repeats), Ok(true), "{line:?}");
    }
    // The kept block followed by anything but the line's end is not it.
    for line in [
        "EDGE_SE3:QUAT 1 2 3 2 1 0.6 0 0 0.8 1 0 0 0 0 0 1 0 0 0 0 1 0 0 0 4 0 0 4 0 5 6\n",
        "EDGE_SE3:QUAT 1 2 3 2 1 0.6 0 0 0.8 1 0 0 0 0 0 1 0 0 0 0 1 0 0 0 4 0 0 4 0 50\n",
        "EDGE_SE3:QUAT 1 2 3 2 1 0.6 0 0 0.8 1 0 0 0 0 0 1 0 0 0 0 1 0 0 0 4 0 0 4 0 5\x0B\n",
    ] {
        assert_eq!(agrees_after(line.as_bytes(), false, &mut repeats), Ok(line.contains(" 50\n")), "{line:?}");
    }
}

#[test]
fn the_fast_path_hands_every_other_spelling_to_the_general_path() {
    let declined = [
        " VERTEX_SE2 0 0 0 0\n",                   // a leading blank
        "VERTEX_SE2 +5 0 0 0\n",                   // an id the general path reads (u64's parse takes '+')
        "VERTEX_SE2 0 0 0 0 #c\n",                 // a field after the last
        "VERTEX_SE2 0 0 0\n",                      // one too few
        "VERTEX_SE2 0 0 0 1e400\n",                // not finite
        "VERTEX_SE2 0 0 0 0x1\n",                  // not a number
        "VERTEX_SE2 18446744073709551616 0 0 0\n", // id overflow
        "VERTEX_SE2 0 0 0 \u{661}\n",              // not ASCII
        "VERTEX_SE2 0 0 0 0\x0B\n",                // vertical tab: not a blank for either path
        "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 0\n",       // zero quaternion
        "EDGE_SE2_XY 0 1 1 0 1 0 1\n",             // another tag
        "# VERTEX_SE2 0 0 0 0\n",
        "\n",
    ];
    for line in declined {
        assert!(fast::line(Format::G2o, false, line.as_bytes(), &mut fast::Repeats::default()).is_none(), "{line:?}");
    }
    // TORO and iSAM files take the general path.
    assert!(fast::line(Format::Toro, false, b"VERTEX_SE2 0 0 0 0\n", &mut fast::Repeats::default()).is_none());
}

use proptest::strategy::Strategy;

proptest::proptest! {
    #![proptest_config(proptest::test_runner::Config { failure_persistence: None, ..proptest::test_runner::Config::with_cases(10_000) })]

    /// Lines near the four pose tags' spelling: right and wrong tags, field
    /// counts one off, every kind of separator, numbers and non-numbers that
    /// look alike, odd line ends.
    #[test]
    fn the_fast_path_reads_what_the_general_path_reads(
        tag in proptest::sample::select(vec![
            "VERTEX_SE2", "EDGE_SE2", "VERTEX_SE3:QUAT", "EDGE_SE3:QUAT", "EDGE_SE2_XY", "VERTEX_SE2x", " EDGE_SE2",
        ]),
        extra in proptest::prop_oneof![4 => proptest::strategy::Just(0i32), 1 => proptest::strategy::Just(-1), 1 => proptest::strategy::Just(1)],
        fields in proptest::collection::vec(
            (
                proptest::prop_oneof![
                    30 => proptest::strategy::Just(" "),
                    1 => proptest::sample::select(vec!["\t", "  ", " \r ", "\x0C", "\x0B", ""]),
                ],
                proptest::prop_oneof![
                    1 => proptest::sample::select(vec![
                        "0", "1", "007", "+5", "-1", "18446744073709551615", "18446744073709551616", "1.5", ".5",
                        "5.", "-0", "1e5", "1E-5", "1e", "e5", "nan", "inf", "-inf", "1e400", "1e-400", "0x10",
                        "1_0", "\u{661}", "1.5.2", "--1", "+.5", "#",
                    ]).prop_map(str::to_owned),
                    8 => proptest::num::f64::NORMAL.prop_map(|v| format!("{v}")),
                    4 => proptest::num::f64::NORMAL.prop_map(|v| format!("{v:e}")),
                    16 => (0u64..1000).prop_map(|v| v.to_string()),
                ],
            ),
            31,
        ),
        end in proptest::sample::select(vec!["", "\n", "\n", "\r\n", " \n", " x\n", "\t\n"]),
        vertices_only: bool,
    ) {
        let wanted = match tag.trim() {
            "VERTEX_SE2" => 4,
            "EDGE_SE2" => 11,
            "VERTEX_SE3:QUAT" => 8,
            "EDGE_SE3:QUAT" => 30,
            _ => 7,
        };
        let n = usize::try_from(wanted + extra).unwrap_or(0).min(fields.len());
        let mut line = tag.to_owned();
        for (sep, field) in &fields[..n] {
            line.push_str(sep);
            line.push_str(field);
        }
        line.push_str(end);
        // (About one line in twelve is taken whole.) The second read of the
        // line finds its information block kept from the first.
        let mut repeats = fast::Repeats::default();
        for _ in 0..2 {
            if let Err(e) = agrees_after(line.as_bytes(), vertices_only, &mut repeats) {
                return Err(proptest::test_runner::TestCaseError::fail(e));
            }
        }
    }
}

/// Edges that repeat a matrix share its one stored copy; each edge reads its own.
#[test]
fn edges_share_their_repeated_information_matrices() {
    let text = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 2 2 0 0\n\
                EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 1 2 1 0 0 5 0 0 5 0 5\n\
                EDGE_SE2 0 2 2 0 0 1 0 0 1 0 1\nEDGE_SE2 2 1 1 0 0 5 0 0 5 0 5\n";
    let g = planar(text, None);
    assert_eq!(g.pose_informations.len(), 2, "two distinct matrices");
    let diagonal: Vec<f64> = g.pose_edges.iter().map(|e| g.information(e)[(0, 0)]).collect();
    assert_eq!(diagonal, [1.0, 5.0, 1.0, 5.0]);
    assert_eq!(g.pose_edges.iter().map(|e| e.info).collect::<Vec<_>>(), [0, 1, 0, 1]);
}
