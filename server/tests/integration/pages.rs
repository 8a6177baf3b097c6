//! The submission, leaderboard and metrics pages against a real server: the
//! numbers in each plot (its points' `data-x` / `data-y`, its reference
//! lines' `data-y`) and table are exactly the API's, the baselines' pages have
//! their chi2 plots, the leaderboard shows the hardware and the other time,
//! the metrics page shows the chi2 anomaly (lower chi2, larger MSE), and each
//! page has its structure.

#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;

use common::{TestServer, post_submission, wait_scored, zip_of};
use mapbench::text::fmt_num;
use reqwest::StatusCode;
use serde_json::{Value, json};

/// An archive's files: (path, content).
type Files = Vec<(String, Vec<u8>)>;

/// The step seconds of tiny-a's steps file.
fn step_seconds() -> Vec<f64> {
    (0..200).map(|i| 0.001 * f64::from(i % 7 + 1) + if i % 50 == 49 { 0.02 } else { 0.0 }).collect()
}

/// As in tests/integration/traces.rs: a three-snapshot trace per dataset, and steps for tiny-a.
fn files_with_trace(s: &TestServer) -> Files {
    let mut files = Vec::new();
    for d in ["tiny-a", "tiny-b"] {
        let f = s.file(d);
        files.push((format!("{d}.g2o"), f.solved().into_bytes()));
        files.push((format!("{d}.trace.csv"), b"seconds,file\n0,start.g2o\n0.25,truth.g2o\n0.5,end.g2o\n".to_vec()));
        files.push((format!("{d}.trace/start.g2o"), f.initial().into_bytes()));
        files.push((format!("{d}.trace/truth.g2o"), f.truth_text().into_bytes()));
        files.push((format!("{d}.trace/end.g2o"), f.solved().into_bytes()));
    }
    let steps: String = std::iter::once("step,seconds\n".to_owned())
        .chain(step_seconds().iter().enumerate().map(|(i, s)| format!("{i},{s}\n")))
        .collect();
    files.push(("tiny-a.steps.csv".into(), steps.into_bytes()));
    files
}

async fn html_ok(c: &reqwest::Client, s: &TestServer, path: &str) -> String {
    let r = c.get(s.url(path)).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK, "GET {path}");
    assert!(r.headers()["content-type"].to_str().unwrap().starts_with("text/html"));
    r.text().await.unwrap()
}

async fn json_ok(c: &reqwest::Client, s: &TestServer, path: &str) -> Value {
    let r = c.get(s.url(path)).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK, "GET {path}");
    r.json().await.unwrap()
}

/// Each of `parts` appears in `body`, in this order.
fn assert_in_order(body: &str, parts: &[&str]) {
    let mut at = 0;
    for p in parts {
        match body[at..].find(p) {
            Some(i) => at += i + p.len(),
            None => panic!("'{p}' is missing (or out of order) in:\n{body}"),
        }
    }
}

fn attr(tag: &str, name: &str) -> Option<String> {
    let pattern = format!(" {name}=\"");
    let i = tag.find(&pattern)? + pattern.len();
    Some(tag[i..].split('"').next()?.to_owned())
}

/// The SVG of the figure of class `kind` for `dataset`.
fn figure_svg<'a>(html: &'a str, kind: &str, dataset: &str) -> &'a str {
    let open = format!(r#"<figure class="plot {kind}" data-dataset="{dataset}">"#);
    let start = html.find(&open).unwrap_or_else(|| panic!("no figure {kind} for {dataset}"));
    let rest = &html[start..];
    let svg_start = rest.find("<svg ").unwrap();
    let svg_end = rest.find("</svg>").unwrap() + "</svg>".len();
    let svg = &rest[svg_start..svg_end];
    assert!(rest[..svg_start].find("</figure>").is_none(), "the SVG is inside the figure");
    assert_eq!(svg.matches("<svg").count(), 1);
    svg
}

/// (data-x, data-y) of every marker of an SVG, in order.
fn points(svg: &str) -> Vec<(f64, f64)> {
    svg.split(r#"<path class="pt" "#)
        .skip(1)
        .map(|p| {
            let tag = &p[..p.find('>').unwrap()];
            let tag = format!(" {tag}");
            (attr(&tag, "data-x").unwrap().parse().unwrap(), attr(&tag, "data-y").unwrap().parse().unwrap())
        })
        .collect()
}

/// data-y of every reference line of an SVG, with its label.
fn ref_lines(svg: &str) -> Vec<(f64, String)> {
    svg.split(r#"<g class="ref-line" data-y=""#)
        .skip(1)
        .map(|p| {
            let y = p.split('"').next().unwrap().parse().unwrap();
            let label = p.split("<title>").nth(1).unwrap().split(':').next().unwrap().to_owned();
            (y, label)
        })
        .collect()
}

/// The text of the element with `class` (its first occurrence after `from`).
fn text_of_class<'a>(html: &'a str, from: &str, class: &str) -> &'a str {
    let at = html.find(from).unwrap_or_else(|| panic!("no '{from}'"));
    let rest = &html[at..];
    let i = rest.find(&format!("{class}\"")).unwrap_or_else(|| panic!("no class {class}"));
    let rest = &rest[i..];
    let open = rest.find('>').unwrap() + 1;
    rest[open..].split('<').next().unwrap().trim()
}

/// JSON whose numbers are kept as their text ("#num:1.5"), so that [`num`]
/// reads them with Rust's correctly rounded parser (serde_json's default float
/// parsing can be an ulp off, and the SVG's numbers are Rust's shortest round trip).
fn exact_json(text: &str) -> Value {
    let mut out = String::with_capacity(text.len() * 2);
    let mut chars = text.chars().peekable();
    let mut in_string = false;
    while let Some(c) = chars.next() {
        if in_string {
            out.push(c);
            if c == '\\' {
                out.extend(chars.next());
            } else if c == '"' {
                in_string = false;
            }
        } else if c == '"' {
            in_string = true;
            out.push(c);
        } else if c == '-' || c.is_ascii_digit() {
            out.push_str("\"#num:");
            out.push(c);
            while let Some(&d) = chars.peek() {
                if d.is_ascii_digit() || matches!(d, '.' | 'e' | 'E' | '+' | '-') {
                    out.push(d);
                    chars.next();
                } else {
                    break;
                }
            }
            out.push('"');
        } else {
            out.push(c);
        }
    }
    serde_json::from_str(&out).unwrap()
}

/// A number of [`exact_json`].
fn num(v: &Value) -> Option<f64> {
    v.as_str()?.strip_prefix("#num:")?.parse().ok()
}

async fn exact_json_ok(c: &reqwest::Client, s: &TestServer, path: &str) -> Value {
    let r = c.get(s.url(path)).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK, "GET {path}");
    exact_json(&r.text().await.unwrap())
}

fn seconds_and(trace: &[Value], key: &str) -> Vec<(f64, f64)> {
    trace.iter().filter_map(|p| Some((num(&p["seconds"])?, num(&p[key])?))).collect()
}

async fn upload(c: &reqwest::Client, s: &TestServer) -> (i64, Value) {
    let meta = json!({
        "suite": "tiny-2d",
        "method": "online <i>",
        "hardware": {"cpu": "Test CPU 9000", "cores": 12, "mhz": 3000, "os": "linux"},
        "reference_seconds": 0.4,
        "timings": {"tiny-a": 0.5, "tiny-b": 0.25},
    });
    let r = post_submission(c, s, Some(&s.token), meta, zip_of(&files_with_trace(s)), "r.zip").await;
    assert_eq!(r.status(), 202);
    let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    let done = wait_scored(c, s, id).await;
    assert_eq!(done["status"], "done", "{done}");
    (id, done)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn submission_page_plots_the_apis_traces_and_steps() {
    let s = common::start().await;
    let c = reqwest::Client::new();
    let (id, _) = upload(&c, &s).await;
    let done = exact_json_ok(&c, &s, &format!("/api/v1/submissions/{id}")).await;
    let html = html_ok(&c, &s, &format!("/submissions/{id}")).await;
    assert!(!html.contains("<i>"), "the method is escaped");

    for result in done["results"].as_array().unwrap() {
        let slug = result["dataset"].as_str().unwrap();
        let trace = result["trace"].as_array().unwrap();
        assert_eq!(trace.len(), 3);
        let chi2 = seconds_and(trace, "chi2");
        let truth = num(&result["chi2_truth"]).unwrap();
        // chi2 vs time: every snapshot, exactly; the truth's chi2 as the reference line.
        let lin = figure_svg(&html, "chi2-linear", slug);
        assert_eq!(points(lin), chi2, "{slug}");
        assert_eq!(ref_lines(lin), [(truth, "chi2 of the ground truth".to_owned())], "{slug}");
        let log = figure_svg(&html, "chi2-log", slug);
        assert_eq!(points(log), chi2, "{slug}: chi2 is positive, so all are on the log axis");
        let lines = ref_lines(log);
        assert_eq!(lines[0], (truth, "chi2 of the ground truth".to_owned()));
        assert_eq!(lines[1], (num(&result["chi2_optimum"]).unwrap(), "chi2 of the optimum".to_owned()));
        assert!(log.contains(r#"<text class="axis-title y""#) && log.contains("chi2 (log)"));
        // MSE xy vs time: linear has every snapshot; log drops the truth's 0.
        let mse = seconds_and(trace, "mse_xy");
        assert_eq!(mse.len(), 3);
        assert_eq!(points(figure_svg(&html, "mse-linear", slug)), mse, "{slug}");
        let positive: Vec<(f64, f64)> = mse.iter().copied().filter(|p| p.1 > 0.0).collect();
        assert_eq!(positive.len(), 2, "the truth snapshot has MSE 0");
        assert_eq!(points(figure_svg(&html, "mse-log", slug)), positive, "{slug}");
    }

    // Steps: the table and the plot are the API's numbers.
    let steps = &done["results"][0]["steps"];
    assert_eq!(done["results"][0]["dataset"], "tiny-a");
    let from = r#"id="plots-tiny-a""#;
    for (class, key) in [
        ("step-mean", "mean_seconds"),
        ("step-max", "max_seconds"),
        ("step-p99", "p99_seconds"),
        ("step-total", "total_seconds"),
    ] {
        assert_eq!(text_of_class(&html, from, class), fmt_num(num(&steps[key]).unwrap()), "{class}");
    }
    let api_steps: Vec<(f64, f64)> =
        steps["seconds"].as_array().unwrap().iter().enumerate().map(|(i, v)| (i as f64, num(v).unwrap())).collect();
    assert_eq!(api_steps.len(), 200);
    assert_eq!(api_steps.iter().map(|p| p.1).collect::<Vec<_>>(), step_seconds());
    assert_eq!(points(figure_svg(&html, "steps-linear", "tiny-a")), api_steps);
    assert_eq!(points(figure_svg(&html, "steps-log", "tiny-a")), api_steps);
    assert!(!html.contains(r#"<figure class="plot steps-linear" data-dataset="tiny-b">"#), "tiny-b has no steps");

    // Hardware, reference seconds, and normalised time per dataset.
    assert_eq!(num(&done["reference_seconds"]), Some(0.4));
    assert!(html.contains("Test CPU 9000, 12 cores"));
    assert_eq!(text_of_class(&html, "Reference seconds", "num"), fmt_num(0.4));
    for (slug, seconds) in [("tiny-a", 0.5), ("tiny-b", 0.25)] {
        let row = html.split(&format!(r#"<a href="/datasets/{slug}">{slug}</a></th>"#)).nth(1).unwrap();
        let row = &row[..row.find("</tr>").unwrap()];
        let last = row.rsplit(r#"<td class="num">"#).next().unwrap().split('<').next().unwrap();
        assert_eq!(last, fmt_num(seconds / 0.4), "{slug}: normalised time");
    }

    // The page's structure.
    assert_in_order(
        &html,
        &[
            "<h1>Submission",
            "<h2>Scores per dataset</h2>",
            "<th scope=\"col\" class=\"num\">normalised time</th>",
            "<h2>Hardware and reference time</h2>",
            "<h2>tiny-a: convergence and timing</h2>",
            "<h3>chi2 vs time</h3>",
            r#"<figure class="plot chi2-linear" data-dataset="tiny-a">"#,
            r#"<figure class="plot chi2-log" data-dataset="tiny-a">"#,
            "<h3>MSE xy vs time</h3>",
            r#"<figure class="plot mse-linear" data-dataset="tiny-a">"#,
            r#"<figure class="plot mse-log" data-dataset="tiny-a">"#,
            "<h3>Time per step</h3>",
            r#"<table class="facts steps">"#,
            r#"<figure class="plot steps-linear" data-dataset="tiny-a">"#,
            r#"<figure class="plot steps-log" data-dataset="tiny-a">"#,
            "<h2>tiny-b: convergence and timing</h2>",
            r#"<figure class="plot chi2-linear" data-dataset="tiny-b">"#,
            r#"<figure class="plot mse-log" data-dataset="tiny-b">"#,
        ],
    );

    // A baseline's page: its chi2 plots from the solver's iterations, no MSE plot, "server" hardware.
    let board = json_ok(&c, &s, "/api/v1/suites/tiny-2d/leaderboard").await;
    let gn = board["rows"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["method"].as_str().unwrap().starts_with("Gauss-Newton"))
        .unwrap()["submission_id"]
        .as_i64()
        .unwrap();
    let gn_json = exact_json_ok(&c, &s, &format!("/api/v1/submissions/{gn}")).await;
    let gn_html = html_ok(&c, &s, &format!("/submissions/{gn}")).await;
    for result in gn_json["results"].as_array().unwrap() {
        let slug = result["dataset"].as_str().unwrap();
        let chi2 = seconds_and(result["trace"].as_array().unwrap(), "chi2");
        assert!(chi2.len() >= 2);
        let lin = figure_svg(&gn_html, "chi2-linear", slug);
        assert_eq!(points(lin), chi2, "baseline {slug}");
        assert_eq!(ref_lines(lin)[0].0, num(&result["chi2_truth"]).unwrap());
        assert!(!gn_html.contains(&format!(r#"<figure class="plot mse-linear" data-dataset="{slug}">"#)));
    }
    assert!(gn_html.contains("server (the scoring machine)"));
    assert_in_order(
        &gn_html,
        &[
            "<h1>Submission",
            r#"<span class="tag baseline">baseline</span>"#,
            "<h2>Scores per dataset</h2>",
            "<h2>Hardware and reference time</h2>",
            "<h2>tiny-a: convergence and timing</h2>",
            r#"<figure class="plot chi2-linear" data-dataset="tiny-a">"#,
            r#"<figure class="plot chi2-log" data-dataset="tiny-a">"#,
        ],
    );
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn leaderboard_shows_hardware_and_the_other_time() {
    let s = common::start().await;
    let c = reqwest::Client::new();
    let (id, _) = upload(&c, &s).await;
    let by_seconds = html_ok(&c, &s, "/suites/tiny-2d?metric=seconds").await;
    let row = by_seconds.split(&format!(r#"<a href="/submissions/{id}">"#)).nth(1).unwrap();
    let row = &row[..row.find("</tr>").unwrap()];
    assert!(row.contains("Test CPU 9000, 12 cores"), "{row}");
    assert_eq!(text_of_class(row, "row-machine", "reference-seconds"), fmt_num(0.4));
    let others: Vec<&str> = row
        .split(r#"class="cell-other""#)
        .skip(1)
        .map(|p| p[p.find('>').unwrap() + 1..].split('<').next().unwrap())
        .collect();
    assert_eq!(others, [format!("×{}", fmt_num(0.5 / 0.4)), format!("×{}", fmt_num(0.25 / 0.4))]);
    assert!(by_seconds.contains(">server</span>"), "the baselines' hardware");

    let by_normalised = html_ok(&c, &s, "/suites/tiny-2d?metric=normalized_seconds").await;
    let row = by_normalised.split(&format!(r#"<a href="/submissions/{id}">"#)).nth(1).unwrap();
    let row = &row[..row.find("</tr>").unwrap()];
    assert!(row.contains(&fmt_num(0.5 / 0.4)));
    let others: Vec<&str> = row
        .split(r#"class="cell-other""#)
        .skip(1)
        .map(|p| p[p.find('>').unwrap() + 1..].split('<').next().unwrap())
        .collect();
    assert_eq!(others, [format!("{} s", fmt_num(0.5)), format!("{} s", fmt_num(0.25))]);
    // Other metrics show no second number.
    let by_chi2 = html_ok(&c, &s, "/suites/tiny-2d").await;
    assert!(!by_chi2.contains(r#"class="cell-other""#));
    assert!(by_chi2.contains("Test CPU 9000, 12 cores"));
    assert_in_order(
        &by_seconds,
        &[
            "<h1>",
            r#"<form class="metric""#,
            r#"<option value="seconds" selected>"#,
            r#"<table class="leaderboard">"#,
            "<th scope=\"col\">Method</th>",
            r#"<span class="row-machine">"#,
            r#"<span class="cell-other""#,
            r#"<p class="legend">"#,
        ],
    );
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_page_shows_the_chi2_anomaly() {
    let s = common::start().await;
    let c = reqwest::Client::new();
    let started = std::time::Instant::now();
    let html = html_ok(&c, &s, "/docs/metrics").await;
    let first = started.elapsed();
    assert!(first.as_secs_f64() < 5.0, "the anomaly took {first:?}");
    let value = |row: &str, class: &str| -> f64 {
        let r = html.split(&format!(r#"<tr class="anomaly-{row}">"#)).nth(1).unwrap();
        let r = &r[..r.find("</tr>").unwrap()];
        let cell = r.split(&format!(r#"class="num {class}""#)).nth(1).unwrap();
        attr(cell, "data-value").unwrap().parse().unwrap()
    };
    let (chi2_a, mse_a) = (value("truth", "chi2"), value("truth", "mse-xy"));
    let (chi2_b, mse_b) = (value("stretched", "chi2"), value("stretched", "mse-xy"));
    let mse_opt = value("optimum", "mse-xy");
    assert!(chi2_b < chi2_a, "B has the lower chi2: {chi2_b} vs {chi2_a}");
    assert!(mse_b > mse_a && mse_b > 0.1, "B has by far the larger MSE: {mse_b} vs {mse_a}");
    assert!(mse_b > 5.0 * mse_opt, "B is far worse than the optimum too: {mse_b} vs {mse_opt}");
    assert_eq!(mse_a, 0.0, "A is the truth");
    // Computed once: the second request is the same page.
    assert_eq!(html_ok(&c, &s, "/docs/metrics").await, html);
    assert_in_order(
        &html,
        &[
            "<h1>What the numbers mean</h1>",
            r#"<h2 id="chi2">chi2</h2>"#,
            r#"<section class="anomaly" id="chi2-anomaly">"#,
            "<h2>The chi2 anomaly: a lower chi2 is not a better map</h2>",
            r#"<table class="facts anomaly">"#,
            r#"<tr class="anomaly-truth">"#,
            r#"<tr class="anomaly-stretched">"#,
            r#"<div class="map-pair">"#,
            "<svg ",
            "A: the ground truth",
            "<svg ",
            "B: lower chi2",
            "Why chi2 alone cannot rank maps.",
            r#"<h2 id="chi2_ratio">chi2 ratio</h2>"#,
        ],
    );
    s.stop().await;
}

/// One marker of a map: (id, data-x, data-y, data-value, fill), in order.
type Marker = (u64, f64, f64, f64, String);

/// Every vertex marker of a map (`<path class="pt pose|landmark" ...>`).
fn map_markers(svg: &str) -> Vec<Marker> {
    svg.split(r#"<path class="pt "#)
        .skip(1)
        .map(|p| {
            let tag = format!(" {}", &p[..p.find('>').unwrap()]);
            let num = |name: &str| attr(&tag, name).unwrap().parse::<f64>().unwrap();
            (
                attr(&tag, "data-id").unwrap().parse().unwrap(),
                num("data-x"),
                num("data-y"),
                num("data-value"),
                attr(&tag, "fill").unwrap(),
            )
        })
        .collect()
}

/// The pixel of a map's value pair, from its axes' ticks (a tick's label
/// pixel and `data-value`): x from the x-ticks, y from the y-ticks (labels 4 px below).
fn pixel_of(svg: &str) -> impl Fn(f64, f64) -> (f64, f64) {
    let ticks = |group: &str, at: &str, shift: f64| -> (f64, f64) {
        let g = svg.split(&format!(r#"<g class="{group}""#)).nth(1).unwrap().split("</g>").next().unwrap();
        let t: Vec<(f64, f64)> = g
            .split(r#"<text class="tick" "#)
            .skip(1)
            .map(|t| {
                let tag = format!(" {}", &t[..t.find('>').unwrap()]);
                (
                    attr(&tag, "data-value").unwrap().parse().unwrap(),
                    attr(&tag, at).unwrap().parse::<f64>().unwrap() - shift,
                )
            })
            .collect();
        let ((v0, p0), (v1, p1)) = (t[0], t[t.len() - 1]);
        let scale = (p1 - p0) / (v1 - v0);
        (scale, p0 - v0 * scale)
    };
    let (sx, ox) = ticks("x-ticks", "x", 0.0);
    let (sy, oy) = ticks("y-ticks", "y", 4.0);
    move |x, y| (ox + sx * x, oy + sy * y)
}

/// The points of a path's data of absolute M and L commands.
fn path_points(d: &str) -> Vec<(f64, f64)> {
    d.split(['M', 'L'])
        .filter(|p| !p.is_empty())
        .map(|p| {
            let (x, y) = p.split_once(' ').unwrap();
            (x.parse().unwrap(), y.parse().unwrap())
        })
        .collect()
}

/// The `d` of the first `<path class="{class}" ...>`.
fn path_d<'a>(svg: &'a str, class: &str) -> Option<&'a str> {
    let tag = svg.split(&format!(r#"<path class="{class}" "#)).nth(1)?;
    let i = tag.find(r#" d=""#)? + 4;
    tag[i..].split('"').next()
}

/// The reference dashed under a map is drawn at `expected` (one point per pose).
fn assert_reference_drawn_at(svg: &str, expected: &[(f64, f64)]) {
    let at = pixel_of(svg);
    let drawn = path_points(path_d(svg, "reference-line").expect("a dashed reference"));
    assert_eq!(drawn.len(), expected.len());
    for (d, &(x, y)) in drawn.iter().zip(expected) {
        let want = at(x, y);
        // Written to a tenth of a pixel; the ticks' labels to a hundredth.
        assert!((d.0 - want.0).abs() < 0.07 && (d.1 - want.1).abs() < 0.07, "{d:?} vs {want:?}");
    }
}

/// A map's trajectory: how many segments its paths draw (one per pair of consecutive poses on a small map).
fn trajectory_segments(svg: &str) -> usize {
    svg.split(r#"<path class="segment" "#)
        .skip(1)
        .map(|p| {
            let i = p.find(r#" d=""#).unwrap() + 4;
            p[i..].split('"').next().unwrap().matches('L').count()
        })
        .sum()
}

/// Each marker's fill is its value's colour on the map's scale.
fn assert_coloured_by_value(markers: &[Marker]) {
    use mapbench::plots::map::{ColourScale, level_colour};
    let scale = ColourScale::of(markers.iter().map(|m| m.3));
    for m in markers {
        assert_eq!(m.4, level_colour(scale.level(m.3).unwrap()), "{m:?} on {scale:?}");
    }
    let (lo, hi) =
        (markers.iter().map(|m| m.3).fold(f64::INFINITY, f64::min), markers.iter().map(|m| m.3).fold(0.0, f64::max));
    assert!(hi > lo, "values that differ: {markers:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn maps_show_the_truth_only_where_it_is_public() {
    let s = common::start().await;
    let c = reqwest::Client::new();
    let (id, _) = upload(&c, &s).await;
    let html = html_ok(&c, &s, &format!("/submissions/{id}")).await;
    let problem_of = async |slug: &str| {
        let text =
            c.get(s.url(&format!("/api/v1/datasets/{slug}/problem"))).send().await.unwrap().text().await.unwrap();
        mapbench_evaluator::read_problem("p", text.as_bytes(), None).unwrap()
    };
    let named = |estimate| mapbench_evaluator::Named { name: "e", estimate };
    assert_in_order(
        &html,
        &[
            "<h2>Maps</h2>",
            r#"<figure class="plot map map-truth" data-dataset="tiny-a">"#,
            r#"<figure class="plot map map-residuals" data-dataset="tiny-b">"#,
        ],
    );

    // tiny-a (training): the truth's points and the aligned posterior's, as the evaluator aligns them.
    let f = s.file("tiny-a");
    let truth = mapbench_evaluator::read_estimate("t", f.truth_text().as_bytes(), None).unwrap();
    let posterior = mapbench_evaluator::read_estimate("p", f.solved().as_bytes(), None).unwrap();
    let map =
        mapbench_evaluator::evaluation::aligned_map(&problem_of("tiny-a").await, named(&posterior), named(&truth))
            .unwrap();
    let svg = figure_svg(&html, "map map-truth", "tiny-a");
    let markers = map_markers(svg);
    assert_eq!(markers.len(), map.len(), "a marker per vertex");
    for (m, v) in markers.iter().zip(&map) {
        assert_eq!(
            (m.0, m.1, m.2, m.3),
            (v.id, v.estimate[0], v.estimate[1], v.error),
            "the aligned posterior, by error"
        );
    }
    assert_coloured_by_value(&markers);
    // The truth dashed underneath, the trajectory through the poses, the loop closures, the colour bar.
    let truth_poses: Vec<(f64, f64)> =
        map.iter().filter(|v| v.pose).map(|v| (v.reference[0], v.reference[1])).collect();
    assert_reference_drawn_at(svg, &truth_poses);
    assert_eq!(trajectory_segments(svg), truth_poses.len() - 1);
    let closures = mapbench_evaluator::evaluation::loop_closures(&problem_of("tiny-a").await).len();
    assert!(
        closures > 0
            && svg.contains(&format!(r#"<path class="closures" data-key="closures" data-closures="{closures}""#)),
        "{svg}"
    );
    assert!(svg.contains(r#"<g class="colour-bar""#) && svg.contains("position error (m)"));

    // tiny-b (hidden truth): the posterior as submitted, coloured by its chi2 shares; no truth anywhere.
    let f = s.file("tiny-b");
    let posterior = mapbench_evaluator::read_estimate("p", f.solved().as_bytes(), None).unwrap();
    let shares = mapbench_evaluator::evaluation::residual_map(&problem_of("tiny-b").await, named(&posterior)).unwrap();
    let svg = figure_svg(&html, "map map-residuals", "tiny-b");
    let markers = map_markers(svg);
    assert_eq!(markers.len(), shares.len());
    for (m, v) in markers.iter().zip(&shares) {
        assert_eq!((m.0, m.1, m.2, m.3), (v.id, v.position[0], v.position[1], v.chi2), "as submitted, by chi2 share");
    }
    assert_coloured_by_value(&markers);
    assert_eq!(trajectory_segments(svg), shares.iter().filter(|v| v.pose).count() - 1);
    assert!(svg.contains("share of chi2"));
    assert!(!svg.contains("reference"), "nothing drawn under it: {svg}");
    assert!(!svg.contains("ground truth") && !svg.contains("optimum"), "no reference is named: {svg}");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dataset_without_truth_is_mapped_onto_its_optimum() {
    let s = common::start().await;
    let c = reqwest::Client::new();
    let f = common::generate(s.dir.path(), "bare-a", 40, 11);
    let req = mapbench::app::import::ImportRequest {
        suite: "bare",
        suite_name: None,
        slug: "bare-a",
        problem: &f.problem_path,
        truth: None,
        inliers: None,
        outliers: None,
        format: None,
        training: false,
        description: "no ground truth",
    };
    let dataset = mapbench::app::import::import(&s.db, &s.paths, &req).await.unwrap();
    mapbench::jobs::prepare_here(&s.db, &s.paths, dataset).await.unwrap();
    let r = post_submission(
        &c,
        &s,
        Some(&s.token),
        json!({"suite": "bare", "method": "m"}),
        f.initial().into_bytes(),
        "x.g2o",
    )
    .await;
    let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    assert_eq!(wait_scored(&c, &s, id).await["status"], "done");
    let html = html_ok(&c, &s, &format!("/submissions/{id}")).await;
    assert!(html.contains("bare-a has no ground truth"), "{html}");
    let optimum = mapbench::truth::read(&s.paths, "bare-a", mapbench::truth::Hidden::Optimum).unwrap().unwrap();
    let text = c.get(s.url("/api/v1/datasets/bare-a/problem")).send().await.unwrap().text().await.unwrap();
    let problem = mapbench_evaluator::read_problem("p", text.as_bytes(), None).unwrap();
    let initial = mapbench_evaluator::read_estimate("p", f.initial().as_bytes(), None).unwrap();
    let map = mapbench_evaluator::evaluation::aligned_map(
        &problem,
        mapbench_evaluator::Named { name: "p", estimate: &initial },
        mapbench_evaluator::Named { name: "o", estimate: &optimum },
    )
    .unwrap();
    let svg = figure_svg(&html, "map map-optimum", "bare-a");
    let optimum_poses: Vec<(f64, f64)> =
        map.iter().filter(|v| v.pose).map(|v| (v.reference[0], v.reference[1])).collect();
    assert_reference_drawn_at(svg, &optimum_poses);
    assert!(svg.contains(r#"<g class="reference" data-name="optimum">"#), "the optimum is drawn");
    let drawn: Vec<(f64, f64)> = map_markers(svg).iter().map(|m| (m.1, m.2)).collect();
    assert_eq!(drawn, map.iter().map(|v| (v.estimate[0], v.estimate[1])).collect::<Vec<_>>());
    s.stop().await;
}

/// Issue 19: two submissions side by side, every score's difference per
/// dataset and the maps overlaid; only two the viewer may see, of one suite.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_submissions_compare_score_by_score_with_their_maps_overlaid() {
    let s = common::start().await;
    let c = reqwest::Client::new();
    let solved = |d: &str| (format!("{d}.g2o"), s.file(d).solved().into_bytes());
    let good = zip_of(&[solved("tiny-a"), solved("tiny-b")]);
    let worse = zip_of(&[solved("tiny-a"), ("tiny-b.g2o".to_owned(), s.file("tiny-b").initial().into_bytes())]);
    let mut ids = Vec::new();
    for (method, zip) in [("Good", good), ("Worse", worse)] {
        let r =
            post_submission(&c, &s, Some(&s.token), json!({"suite": "tiny-2d", "method": method}), zip, "r.zip").await;
        let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
        wait_scored(&c, &s, id).await;
        ids.push(id);
    }
    let (a, b) = (ids[0], ids[1]);
    let page = html_ok(&c, &s, &format!("/compare?a={a}&b={b}")).await;
    assert!(page.contains(r#"<section class="compare" id="compare-tiny-a">"#), "{page}");
    assert!(page.contains(r#"<section class="compare" id="compare-tiny-b">"#));
    // tiny-a is the same file in both: no difference; tiny-b is the initial estimate in b.
    let tiny_a = &page[page.find("compare-tiny-a").unwrap()..page.find("compare-tiny-b").unwrap()];
    assert!(tiny_a.contains(r#"<td class="num delta">0</td>"#), "{tiny_a}");
    let tiny_b = &page[page.find("compare-tiny-b").unwrap()..];
    assert!(tiny_b.contains(r#"<td class="num delta">+"#), "chi2 grows: {tiny_b}");
    assert!(tiny_b.contains(r#"<td class="num delta">differs</td>"#), "solved differs: {tiny_b}");
    assert!(page.contains(r#"<figure class="plot map map-compare" data-dataset="tiny-b">"#), "{page}");
    assert!(page.contains(&format!("tiny-b: submission {b} aligned onto submission {a}")));
    // The submission page offers it.
    let own = html_ok(&c, &s, &format!("/submissions/{a}")).await;
    assert!(own.contains(&format!(r#"<input type="hidden" name="a" value="{a}">"#)), "{own}");
    // Two of one suite, both given, both visible.
    let solo = post_submission(
        &c,
        &s,
        Some(&s.token),
        json!({"suite": "solo", "method": "Solo"}),
        s.file("solo-a").solved().into_bytes(),
        "solo-a.g2o",
    )
    .await;
    let solo = solo.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    wait_scored(&c, &s, solo).await;
    let base = s.url("");
    let status = |path: String| {
        let (c, url) = (c.clone(), format!("{base}{path}"));
        async move { c.get(url).send().await.unwrap().status() }
    };
    assert_eq!(status(format!("/compare?a={a}&b={solo}")).await, StatusCode::BAD_REQUEST);
    assert_eq!(status(format!("/compare?a={a}")).await, StatusCode::BAD_REQUEST);
    let private = post_submission(
        &c,
        &s,
        Some(&s.token),
        json!({"suite": "tiny-2d", "method": "Mine", "publish": false}),
        zip_of(&[solved("tiny-a"), solved("tiny-b")]),
        "r.zip",
    )
    .await;
    let private = private.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    assert_eq!(status(format!("/compare?a={a}&b={private}")).await, StatusCode::NOT_FOUND, "not to anybody else");
    s.stop().await;
}

/// Issue 19: the maps of a real 10,000-pose dataset (City10000) and of a 3D
/// one (Sphere2500, top and side) stay small on a real submission's page.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn maps_of_large_real_datasets_stay_small() {
    let Some(data) = common::datasets_dir() else { return };
    let s = common::start().await;
    let c = reqwest::Client::new();
    let mut files = Vec::new();
    for (slug, problem, truth) in [
        ("city10000", "2d/city10000.g2o", "2d/city10000_groundtruth.g2o"),
        ("sphere2500", "3d/sphere2500.g2o", "3d/sphere2500_groundtruth.g2o"),
    ] {
        let (problem, truth) = (data.join(problem), data.join(truth));
        let req = mapbench::app::import::ImportRequest {
            suite: "large",
            suite_name: None,
            slug,
            problem: &problem,
            truth: Some(&truth),
            inliers: None,
            outliers: None,
            format: None,
            training: true,
            description: "a real dataset",
        };
        let dataset = mapbench::app::import::import(&s.db, &s.paths, &req).await.unwrap();
        mapbench::jobs::prepare_here(&s.db, &s.paths, dataset).await.unwrap();
        // A good submission: the optimum itself, aligned onto the truth.
        let optimum = mapbench::truth::read(&s.paths, slug, mapbench::truth::Hidden::Optimum).unwrap().unwrap();
        files.push((format!("{slug}.g2o"), mapbench_evaluator::formats::write_estimate(&optimum).into_bytes()));
    }
    let meta = json!({"suite": "large", "method": "optimum"});
    let r = post_submission(&c, &s, Some(&s.token), meta, zip_of(&files), "r.zip").await;
    let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    assert_eq!(wait_scored(&c, &s, id).await["status"], "done");
    let page =
        c.get(s.url(&format!("/submissions/{id}"))).bearer_auth(&s.token).send().await.unwrap().text().await.unwrap();
    let svgs: Vec<&str> = page
        .split("<svg ")
        .skip(1)
        .map(|rest| &rest[..rest.find("</svg>").unwrap()])
        .filter(|svg| svg.contains(r#"<g class="map""#))
        .collect();
    assert_eq!(svgs.len(), 3, "city10000's map, sphere2500's top and side views");
    for svg in &svgs {
        let title = attr(&format!(" {}", &svg[..svg.find('>').unwrap()]), "aria-label").unwrap();
        println!("{title}: {} kB", svg.len() / 1000);
        assert!(svg.len() < 300_000, "{title}: {} bytes", svg.len());
        assert!(
            svg.contains(r#"<path class="reference-line""#) && svg.contains(r#"<path class="closures""#),
            "{title}"
        );
    }
    println!("the submission's page: {} kB", page.len() / 1000);
    assert!(page.len() < 1_000_000, "{} bytes", page.len());
    s.stop().await;
}
