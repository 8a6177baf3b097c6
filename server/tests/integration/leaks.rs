//! Leak tests: every page, every API route, every export and every error a
//! crawler reaches (as anybody, as the owner of the submissions, and as an
//! admin) is scanned for the hidden ground truth and optima (their
//! coordinates as the server would write them), an outlier dataset's clean
//! optimum and inlier set, and for the paths of the hidden files.

#![allow(clippy::unwrap_used, clippy::panic)]

use crate::common;

use std::collections::{BTreeSet, VecDeque};

use common::{TestServer, post_submission, token_for, wait_scored, zip_of};
use mapbench_evaluator::Estimate;
use serde_json::json;

/// The coordinates of an estimate, written as the server writes numbers (the
/// shortest text that reads back to the same f64), skipping short ones that
/// any page may hold by chance (0, 1, 2.5).
fn coordinates(e: &Estimate) -> Vec<String> {
    let xy: Vec<f64> = match e {
        Estimate::Planar(v) => v
            .values
            .iter()
            .flat_map(|p| {
                let q = p.position();
                [q.x, q.y]
            })
            .collect(),
        Estimate::Spatial(v) => v
            .values
            .iter()
            .flat_map(|p| {
                let q = p.position();
                [q.x, q.y, q.z]
            })
            .collect(),
    };
    xy.into_iter().map(|x| format!("{x}")).filter(|t| t.len() >= 8).collect()
}

/// Everything that must never leave the server.
struct Secrets {
    /// Coordinates of hidden files as text (long enough not to occur by chance).
    coordinates: Vec<String>,
    /// Hidden positions (x, y bits): a plot's marker at one of them draws the
    /// hidden file, whatever the text (a Manhattan truth sits on integers).
    positions: std::collections::HashSet<(u64, u64)>,
    paths: Vec<String>,
    /// An outlier dataset's inlier set, one digit per edge and as written
    /// (no page may hold a run of 64 of its bits).
    inliers: Vec<String>,
}

fn xy_bits(e: &Estimate) -> Vec<(u64, u64)> {
    match e {
        Estimate::Planar(v) => v.values.iter().map(|p| p.position()).map(|q| (q.x.to_bits(), q.y.to_bits())).collect(),
        Estimate::Spatial(v) => v.values.iter().map(|p| p.position()).map(|q| (q.x.to_bits(), q.y.to_bits())).collect(),
    }
}

/// Every plot marker's (data-x, data-y) in a page.
fn markers(body: &str) -> Vec<(u64, u64)> {
    let attr = |tag: &str, name: &str| -> Option<f64> {
        let key = format!(" {name}=\"");
        let i = tag.find(&key)? + key.len();
        tag[i..].split('"').next()?.parse().ok()
    };
    body.split("<path class=\"pt\"")
        .skip(1)
        .filter_map(|p| {
            let tag = &p[..p.find('>')?];
            Some((attr(tag, "data-x")?.to_bits(), attr(tag, "data-y")?.to_bits()))
        })
        .collect()
}

impl Secrets {
    fn of(s: &TestServer, hidden: &[&str]) -> Self {
        let mut coordinates = Vec::new();
        let mut positions = std::collections::HashSet::new();
        for slug in hidden {
            // What the served problem holds is public (the gauge: the first pose is the truth's).
            let problem = std::fs::read_to_string(s.paths.problem(&format!("{slug}.g2o"))).unwrap();
            let initial = mapbench_evaluator::read_estimate("p", problem.as_bytes(), None).unwrap();
            let public: std::collections::HashSet<(u64, u64)> = xy_bits(&initial).into_iter().collect();
            use mapbench::truth::Hidden;
            for which in [Hidden::Truth, Hidden::Optimum, Hidden::CleanOptimum] {
                // Only an outlier dataset has a clean optimum.
                let Some(e) = mapbench::truth::read(&s.paths, slug, which).unwrap() else {
                    assert_eq!(which, Hidden::CleanOptimum, "{slug}'s {which:?}");
                    continue;
                };
                coordinates.extend(self::coordinates(&e).into_iter().filter(|c| !problem.contains(c.as_str())));
                // Grid points (a Manhattan truth) are in every Manhattan world: not evidence.
                let off_grid =
                    |&(x, y): &(u64, u64)| f64::from_bits(x).fract() != 0.0 || f64::from_bits(y).fract() != 0.0;
                positions.extend(xy_bits(&e).into_iter().filter(|p| !public.contains(p) && off_grid(p)));
            }
        }
        // The truth dir, and the hidden files' names (a training dataset's truth is public by design).
        let mut paths = vec![s.paths.truth_dir.display().to_string()];
        let mut inliers = Vec::new();
        for slug in hidden {
            paths.extend([format!("{slug}.truth.g2o"), format!("{slug}.optimum.g2o")]);
            let file = mapbench::truth::inliers_path(&s.paths, slug);
            if let Ok(text) = std::fs::read_to_string(&file) {
                let bits = text.replace('\n', "");
                inliers.extend([bits[..64].to_owned(), text[..128].to_owned()]);
                paths.extend([format!("{slug}.inliers.txt"), format!("{slug}.clean-optimum.g2o")]);
            }
        }
        Secrets { coordinates, positions, paths, inliers }
    }

    /// The secrets in `body`, if any.
    fn found_in(&self, body: &str) -> Vec<String> {
        let compact = body.replace(['\n', ' ', ','], "");
        let mut found: Vec<String> =
            self.coordinates.iter().chain(&self.paths).filter(|s| body.contains(s.as_str())).cloned().collect();
        found
            .extend(self.inliers.iter().filter(|s| body.contains(s.as_str()) || compact.contains(s.as_str())).cloned());
        let drawn = markers(body).into_iter().filter(|m| self.positions.contains(m)).count();
        if drawn > 0 {
            found.push(format!("{drawn} plot markers at hidden positions"));
        }
        found
    }
}

/// The site's own links in a page or JSON: href="/..." and "/api/..." strings.
fn links(body: &str) -> Vec<String> {
    let mut out = Vec::new();
    for pattern in ["href=\"", "\"/api/", "action=\""] {
        let mut rest = body;
        while let Some(i) = rest.find(pattern) {
            rest = &rest[i + pattern.len()..];
            let start = if pattern == "\"/api/" { "/api/".to_owned() } else { String::new() };
            let end = rest.find('"').unwrap_or(rest.len());
            let link = format!("{start}{}", &rest[..end]).replace("&amp;", "&");
            if link.starts_with('/') && !link.starts_with("//") {
                out.push(link);
            }
        }
    }
    out
}

/// What a crawl must not find: given a path and its body, what of it shows there.
pub type Finder<'a> = &'a dyn Fn(&str, &str) -> Vec<String>;

/// Crawls the site from `start` as `token`'s account (or anybody); GETs only,
/// panicking where `found` finds something. Returns how many pages were read.
pub async fn crawl(s: &TestServer, found: Finder<'_>, token: Option<&str>, start: &[String]) -> usize {
    let c = reqwest::Client::builder().redirect(reqwest::redirect::Policy::none()).build().unwrap();
    let mut seen: BTreeSet<String> = BTreeSet::new();
    let mut queue: VecDeque<String> = start.iter().cloned().collect();
    while let Some(path) = queue.pop_front() {
        // Forms post; a link with a fragment is its page.
        let path = path.split('#').next().unwrap().to_owned();
        if !seen.insert(path.clone()) || seen.len() > 400 {
            continue;
        }
        let mut req = c.get(s.url(&path));
        if let Some(t) = token {
            req = req.bearer_auth(t);
        }
        let r = req.send().await.unwrap();
        let status = r.status();
        let body = r.text().await.unwrap_or_default();
        let found = found(&path, &body);
        if !found.is_empty() {
            let at = body.find(found[0].as_str()).unwrap_or(0);
            let context = &body[at.saturating_sub(300)..(at + 100).min(body.len())];
            panic!("GET {path} ({status}) as {token:?} shows hidden things: {found:?} in ...{context}...");
        }
        if status.is_success() {
            queue.extend(links(&body));
        }
    }
    seen.len()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn no_route_shows_hidden_truth_or_its_files() {
    let s = common::start().await;
    let c = reqwest::Client::new();
    // A hidden 3D dataset too: a sphere's truth is off any grid, so a plot of it would show.
    let globe = mapbench_evaluator::generate::sphere(&mapbench_evaluator::generate::SphereConfig {
        poses: 100,
        seed: 7,
        ..Default::default()
    })
    .unwrap();
    let (globe_problem, globe_truth) = (s.dir.path().join("globe.g2o"), s.dir.path().join("globe.truth-source.g2o"));
    std::fs::write(&globe_problem, mapbench_evaluator::formats::write_problem(&globe.problem)).unwrap();
    std::fs::write(&globe_truth, mapbench_evaluator::formats::write_estimate(&globe.truth)).unwrap();
    let req = mapbench::app::import::ImportRequest {
        suite: "globe",
        suite_name: None,
        slug: "globe-a",
        problem: &globe_problem,
        truth: Some(&globe_truth),
        inliers: None,
        outliers: None,
        format: None,
        training: false,
        description: "a hidden sphere",
    };
    let dataset = mapbench::app::import::import(&s.db, &s.paths, &req).await.unwrap();
    mapbench::jobs::prepare_here(&s.db, &s.paths, dataset).await.unwrap();
    let globe_initial =
        mapbench_evaluator::formats::write_estimate(&mapbench_evaluator::baselines::initial_estimate(&globe.problem));
    // A hidden outlier dataset: its inlier set and clean optimum are secrets too.
    let g = common::generate(s.dir.path(), "robust-src", 150, 31);
    let source = mapbench_evaluator::read_problem("p", &std::fs::read(&g.problem_path).unwrap(), None).unwrap();
    let corruption = mapbench_evaluator::generate::outliers::Corruption { ratio: 0.4, seed: 5, ..Default::default() };
    let corrupted = mapbench_evaluator::generate::outliers::corrupt(&source, &corruption, &mut |_| {}).unwrap();
    let (robust_problem, robust_inliers, robust_truth) =
        (s.dir.path().join("robust.g2o"), s.dir.path().join("robust-in.txt"), s.dir.path().join("robust-t.g2o"));
    std::fs::write(&robust_problem, mapbench_evaluator::formats::write_problem(&corrupted.problem)).unwrap();
    std::fs::write(&robust_inliers, mapbench_evaluator::outliers::write_inliers(&corrupted.inliers)).unwrap();
    std::fs::write(&robust_truth, g.truth_text()).unwrap();
    let req = mapbench::app::import::ImportRequest {
        suite: "robust",
        slug: "robust-a",
        problem: &robust_problem,
        truth: Some(&robust_truth),
        inliers: Some(&robust_inliers),
        outliers: None,
        description: "false loop closures",
        ..req
    };
    let dataset = mapbench::app::import::import(&s.db, &s.paths, &req).await.unwrap();
    mapbench::jobs::prepare_here(&s.db, &s.paths, dataset).await.unwrap();
    let secrets = Secrets::of(&s, &["tiny-b", "solo-a", "globe-a", "robust-a"]);
    assert_eq!(secrets.inliers.len(), 2, "the inlier set is among the secrets");
    assert!(secrets.coordinates.len() > 100, "enough to find: {}", secrets.coordinates.len());
    assert!(secrets.positions.len() > 150, "the truth's and the optimum's positions: {}", secrets.positions.len());

    // Content to crawl: public, private and anonymous submissions with traces and steps.
    let f = |slug: &str| s.file(slug);
    // On the hidden dataset the posteriors are not the optimum: a submission that
    // found the optimum shows its own numbers, which are the optimum's.
    let mut files: Vec<(String, Vec<u8>)> = vec![
        ("tiny-a.g2o".into(), f("tiny-a").solved().into_bytes()),
        ("tiny-b.g2o".into(), f("tiny-b").initial().into_bytes()),
    ];
    files.push(("tiny-b.steps.csv".into(), b"step,seconds\n0,0.01\n1,0.02\n".to_vec()));
    files.push(("tiny-b.trace.csv".into(), b"seconds,file\n0.0,0.g2o\n0.1,1.g2o\n".to_vec()));
    files.push(("tiny-b.trace/0.g2o".into(), f("tiny-b").initial().into_bytes()));
    files.push(("tiny-b.trace/1.g2o".into(), f("tiny-b").initial().into_bytes()));
    let mut ids = Vec::new();
    for meta in [
        json!({"suite": "tiny-2d", "method": "Public", "bibtex": "@misc{p, title = {P}}"}),
        json!({"suite": "tiny-2d", "method": "Private", "publish": false}),
        json!({"suite": "tiny-2d", "method": "Anonymous", "anonymous": true}),
    ] {
        let r = post_submission(&c, &s, Some(&s.token), meta, zip_of(&files), "r.zip").await;
        ids.push(r.json::<serde_json::Value>().await.unwrap()["id"].as_i64().unwrap());
    }
    for (suite, body) in [("solo", f("solo-a").initial()), ("globe", globe_initial)] {
        let meta = json!({"suite": suite, "method": "One"});
        let r = post_submission(&c, &s, Some(&s.token), meta, body.into_bytes(), "x.g2o").await;
        ids.push(r.json::<serde_json::Value>().await.unwrap()["id"].as_i64().unwrap());
    }
    // On the outlier dataset, a robust method's posterior with its weights.
    let gnc = mapbench_evaluator::solve::Options::new(mapbench_evaluator::solve::Method::GncTls);
    let solved = mapbench_evaluator::solve::solve(&corrupted.problem, &gnc);
    let robust_files = vec![
        ("robust-a.g2o".to_owned(), mapbench_evaluator::formats::write_estimate(&solved.estimate).into_bytes()),
        (
            "robust-a.weights.csv".to_owned(),
            mapbench_evaluator::outliers::write_weights(solved.report.weights.as_deref().unwrap()).into_bytes(),
        ),
    ];
    let meta = json!({"suite": "robust", "method": "Robust"});
    let r = post_submission(&c, &s, Some(&s.token), meta, zip_of(&robust_files), "r.zip").await;
    ids.push(r.json::<serde_json::Value>().await.unwrap()["id"].as_i64().unwrap());
    for &id in &ids {
        assert_eq!(wait_scored(&c, &s, id).await["status"], "done");
    }
    let boss = token_for(&s, "boss").await;
    mapbench::db::set_admin(&s.db, "boss", true).await.unwrap();

    // Every route: the pages and what they link, every API route and export,
    // and the errors (unknown things, bad queries).
    let mut start: Vec<String> = [
        "/",
        "/docs/metrics",
        "/metrics",
        "/readyz",
        "/overfitting",
        "/submit",
        "/signin",
        "/signup",
        "/account",
        "/admin",
        "/healthz",
        "/api/v1/healthz",
        "/api/v1/suites",
        "/api/v1/tokens",
        "/nope",
        "/api/v1/nope",
        "/suites/nope",
        "/datasets/nope",
        "/submissions/99999",
        "/methods/99999",
        "/api/v1/datasets/tiny-b/truth",
        "/api/v1/datasets/solo-a/truth",
        "/api/v1/datasets/tiny-b/optimum",
        "/api/v1/datasets/robust-a/inliers",
        "/api/v1/datasets/robust-a/clean-optimum",
        "/suites/tiny-2d?metric=nope",
        "/api/v1/suites/tiny-2d/leaderboard?format=xml",
    ]
    .map(String::from)
    .to_vec();
    for suite in ["tiny-2d", "solo", "globe", "robust"] {
        for metric in mapbench::metrics::ranked_metrics() {
            start.push(format!("/suites/{suite}?metric={}", metric.key));
            start.push(format!("/api/v1/suites/{suite}/leaderboard?metric={}", metric.key));
            start.push(format!("/api/v1/suites/{suite}/leaderboard?metric={}&format=csv", metric.key));
        }
    }
    for id in &ids {
        start.push(format!("/submissions/{id}"));
        start.push(format!("/api/v1/submissions/{id}"));
    }
    let found = |_: &str, body: &str| secrets.found_in(body);
    let anybody = crawl(&s, &found, None, &start).await;
    let owner = crawl(&s, &found, Some(&s.token), &start).await;
    let admin = crawl(&s, &found, Some(&boss), &start).await;
    assert!(anybody > 80 && owner > 80 && admin > 80, "crawled {anybody}, {owner} and {admin} pages");

    // Refusals name what is wrong, never the hidden files.
    let wrong_ids = f("tiny-b").solved().replace("VERTEX_SE2 5 ", "VERTEX_SE2 99999 ");
    let bad = vec![
        ("tiny-a.g2o".to_owned(), f("tiny-a").solved().into_bytes()),
        ("tiny-b.g2o".to_owned(), wrong_ids.into_bytes()),
    ];
    for (meta, archive) in [
        (json!({"suite": "tiny-2d", "method": "m"}), zip_of(&bad)),
        (json!({"suite": "tiny-2d", "method": "m"}), b"PK\x03\x04 not a zip".to_vec()),
    ] {
        let r = post_submission(&c, &s, Some(&s.token), meta, archive, "r.zip").await;
        assert!(r.status().is_client_error());
        let body = r.text().await.unwrap();
        let shown = secrets.found_in(&body);
        assert!(shown.is_empty(), "a refusal shows hidden things: {shown:?}: {body}");
    }
    s.stop().await;
}
