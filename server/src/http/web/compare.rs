//! /compare?a=ID&b=ID: two submissions of one suite side by side: every
//! score's difference per dataset, and the two maps overlaid (b aligned onto
//! a, so no hidden reference is drawn).

use askama::Template;
use askama_web::WebTemplate;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Query, State};
use axum::http::StatusCode;
use serde::Deserialize;

use crate::db;
use crate::http::api::{self};
use crate::http::session::Viewer;
use crate::http::views::DatasetResult;
use crate::plots::map::{Map, Reference, Vertex};
use crate::text::{NONE, fmt_num};

use super::submission::{score_cell, score_columns};
use super::{Nav, Shared, WebError};

#[derive(Debug, Deserialize)]
pub(super) struct CompareQuery {
    a: Option<String>,
    b: Option<String>,
}

/// One score of one dataset: both values and b's difference from a.
#[derive(Debug)]
pub(super) struct DeltaRow {
    heading: String,
    a: String,
    b: String,
    /// b - a, and relative to a, for numbers.
    delta: String,
}

#[derive(Debug)]
pub(super) struct DatasetDeltas {
    dataset: String,
    rows: Vec<DeltaRow>,
}

#[derive(Debug, Template, WebTemplate)]
#[template(path = "compare.html")]
pub(super) struct ComparePage {
    nav: Nav,
    suite: String,
    a: (i64, String),
    b: (i64, String),
    datasets: Vec<DatasetDeltas>,
    /// SVG maps made by `plots` (rendered with `|safe`), by dataset.
    maps: Vec<(String, String)>,
}

/// The differences of every score of two results of one dataset.
fn deltas(a: &DatasetResult, b: &DatasetResult, headings: &[(&'static str, String)]) -> Vec<DeltaRow> {
    let number = |r: &DatasetResult, key: &str| match key {
        "seconds" => r.seconds,
        "solved" => r.solved.map(|s| if s { 1.0 } else { 0.0 }),
        _ => r.scores.get(key).and_then(serde_json::Value::as_f64),
    };
    headings
        .iter()
        .filter(|(key, _)| *key != "evaluator_version")
        .map(|(key, heading)| {
            let delta = match (number(a, key), number(b, key)) {
                (Some(x), Some(y)) if *key != "solved" && x == y => "0".to_owned(),
                (Some(x), Some(y)) if *key != "solved" => {
                    let d = y - x;
                    let relative = if x == 0.0 { String::new() } else { format!(" ({:+.3} %)", 100.0 * d / x.abs()) };
                    format!("{}{}{relative}", if d > 0.0 { "+" } else { "" }, fmt_num(d))
                }
                (Some(x), Some(y)) if x != y => "differs".to_owned(),
                (Some(_), Some(_)) => "same".to_owned(),
                _ => NONE.to_owned(),
            };
            DeltaRow { heading: heading.clone(), a: score_cell(a, key), b: score_cell(b, key), delta }
        })
        .collect()
}

/// Two posteriors of one dataset overlaid: b aligned onto a (the rigid
/// alignment the MSE uses), a dashed under b, b coloured by its distance to a.
fn overlay(
    paths: &crate::config::Paths,
    d: &crate::model::Dataset,
    a: (i64, &[u8]),
    b: (i64, &[u8]),
) -> Option<String> {
    use mapbench_evaluator::Named;
    use mapbench_evaluator::evaluation::{aligned_map, loop_closures};
    let problem = crate::parsed::problem(&paths.problem(&d.problem_file)).ok()?;
    let ea = mapbench_evaluator::read_estimate("a.g2o", a.1, None).ok()?;
    let eb = mapbench_evaluator::read_estimate("b.g2o", b.1, None).ok()?;
    let map =
        aligned_map(&problem, Named { name: "b.g2o", estimate: &eb }, Named { name: "a.g2o", estimate: &ea }).ok()?;
    let chart = Map {
        title: format!("{}: submission {} aligned onto submission {}", d.slug, b.0, a.0),
        x_title: "x (m)".into(),
        y_title: "y (m)".into(),
        vertices: map
            .iter()
            .map(|v| Vertex { id: v.id, pose: v.pose, at: (v.estimate[0], v.estimate[1]), value: v.error })
            .collect(),
        value_title: format!("distance to submission {} (m)", a.0),
        reference: Some(Reference {
            name: format!("submission {}", a.0),
            at: map.iter().map(|v| (v.reference[0], v.reference[1])).collect(),
        }),
        closures: loop_closures(&problem),
        closure_classes: Vec::new(),
    };
    Some(chart.render())
}

pub(super) async fn compare_page(
    State(state): Shared,
    viewer: Viewer,
    query: Result<Query<CompareQuery>, QueryRejection>,
) -> Result<ComparePage, WebError> {
    let Query(q) = query.map_err(|e| WebError::new(StatusCode::BAD_REQUEST, e.body_text()))?;
    let (Some(a), Some(b)) = (q.a, q.b) else {
        return Err(WebError::new(StatusCode::BAD_REQUEST, "compare two submissions: /compare?a=ID&b=ID"));
    };
    let (a, b) = (api::submission_id(&a)?, api::submission_id(&b)?);
    let va = api::submission_json(&state, &viewer, a).await?;
    let vb = api::submission_json(&state, &viewer, b).await?;
    if va.suite != vb.suite {
        return Err(WebError::new(
            StatusCode::BAD_REQUEST,
            format!("submission {a} is on suite '{}' and {b} on '{}': compare two of one suite", va.suite, vb.suite),
        ));
    }
    let headings: Vec<(&'static str, String)> = score_columns(None).collect();
    // The datasets the viewer sees: a challenge participant's instances stay
    // on the participant's own submission page, as on the method's page.
    let seen: Vec<String> = {
        let mut conn = state.pool.acquire().await?;
        match db::suite_by_slug(&mut conn, &va.suite).await? {
            Some(suite) => {
                db::datasets_seen_by(&mut conn, suite.id, viewer.id()).await?.into_iter().map(|d| d.slug).collect()
            }
            None => Vec::new(),
        }
    };
    let common: Vec<(&DatasetResult, &DatasetResult)> = va
        .results
        .iter()
        .filter(|ra| seen.contains(&ra.dataset))
        .filter_map(|ra| Some((ra, vb.results.iter().find(|rb| rb.dataset == ra.dataset)?)))
        .collect();
    let datasets = common
        .iter()
        .map(|(ra, rb)| DatasetDeltas { dataset: ra.dataset.clone(), rows: deltas(ra, rb, &headings) })
        .collect();
    let shown: Vec<String> = common.iter().map(|(ra, _)| ra.dataset.clone()).collect();
    let maps = overlays(&state, &va.suite, (a, b), &shown).await?;
    Ok(ComparePage {
        nav: Nav::from(&viewer),
        suite: va.suite.clone(),
        a: (a, va.method.clone()),
        b: (b, vb.method.clone()),
        datasets,
        maps,
    })
}

/// The overlaid maps of the datasets both show (none where the suite hides its problems: a map draws one).
async fn overlays(
    state: &crate::http::AppState,
    suite_slug: &str,
    (a, b): (i64, i64),
    shown: &[String],
) -> Result<Vec<(String, String)>, WebError> {
    let mut conn = state.pool.acquire().await?;
    let Some(suite) = db::suite_by_slug(&mut conn, suite_slug).await? else { return Ok(Vec::new()) };
    if suite.problems_hidden {
        return Ok(Vec::new());
    }
    let mut datasets = db::datasets_of_suite(&mut conn, suite.id).await?;
    datasets.retain(|d| shown.contains(&d.slug));
    let (pa, pb) = (db::posteriors(&mut conn, a).await?, db::posteriors(&mut conn, b).await?);
    drop(conn);
    let paths = state.paths.clone();
    // Parsing and aligning are CPU work: off the executor.
    tokio::task::spawn_blocking(move || {
        datasets
            .iter()
            .filter_map(|d| {
                let x = pa.iter().find(|p| p.dataset_id == d.id)?;
                let y = pb.iter().find(|p| p.dataset_id == d.id)?;
                Some((d.slug.clone(), overlay(&paths, d, (a, &x.content), (b, &y.content))?))
            })
            .collect()
    })
    .await
    .map_err(|e| WebError::new(StatusCode::INTERNAL_SERVER_ERROR, format!("rendering ended abnormally: {e}")))
}
