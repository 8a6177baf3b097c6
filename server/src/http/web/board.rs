//! The front page (the suites) and a suite's leaderboard, robustness curves included.

use std::collections::HashMap;

use askama::Template;
use askama_web::WebTemplate;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::Value;

use crate::app::boards::Normalisation;
use crate::db::{self};
use crate::http::api::{self};
use crate::http::session::Viewer;
use crate::http::{HttpError, pick_metric, views};
use crate::leaderboard::{Leaderboard, Robustness};
use crate::metrics::{self, Metric};
use crate::model::{Accepts, SuiteKind, TimedBy};
use crate::plots::{Axis, Chart, Series};
use crate::text::{NONE, fmt_num};

use super::dataset::accepts_in_words;
use super::submission::hardware_short;
use super::{Nav, Shared, WebError, fmt_opt, fmt_rank};

#[derive(Debug, Template, WebTemplate)]
#[template(path = "index.html")]
pub(super) struct IndexPage {
    pub(super) nav: Nav,
    pub(super) suites: Vec<views::SuiteView>,
}

pub(super) async fn index(State(state): Shared, viewer: Viewer) -> Result<IndexPage, WebError> {
    Ok(IndexPage { nav: Nav::from(&viewer), suites: api::suite_views(&state, viewer.id()).await? })
}

// ---- leaderboard ----

#[derive(Debug, Deserialize)]
pub(super) struct MetricQuery {
    metric: Option<String>,
}

#[derive(Debug)]
pub(super) struct MetricOption {
    key: &'static str,
    label: String,
    selected: bool,
}

#[derive(Debug)]
pub(super) struct CellView {
    value: String,
    rank: Option<usize>,
    /// With the time metrics, the other time beside it: normalised time beside
    /// seconds ("×0.52"), and seconds beside normalised time ("3.2 s").
    other: Option<String>,
}

#[derive(Debug)]
pub(super) struct RowView {
    rank: String,
    method: String,
    submission_id: Option<i64>,
    /// The method's page (not for baselines, nor anonymous rows but to their owner).
    method_id: Option<i64>,
    anonymous: bool,
    /// Shown only to its owner (the viewer): not published yet.
    private: bool,
    baseline: bool,
    ground_truth: bool,
    average_rank: String,
    cells: Vec<CellView>,
    /// The hardware in short ("server" for the baselines), and its full text in a tooltip.
    hardware: String,
    hardware_full: String,
    reference_seconds: String,
    /// Whose time on each dataset its times divide by, when each dataset has
    /// its own reference ("WASI reference", ...); else the one reference
    /// above, timed on the suite's first dataset.
    reference_per_dataset: Option<&'static str>,
    /// Its times were measured by the server running a module (a code submission, the WASI baseline).
    sandbox_timed: bool,
}

#[derive(Debug, Template, WebTemplate)]
#[template(path = "leaderboard.html")]
pub(super) struct LeaderboardPage {
    nav: Nav,
    slug: String,
    name: String,
    description: String,
    metric: &'static Metric,
    /// The metric's heading in the suite's dimension ("MSE xyz" in space).
    metric_label: String,
    /// Shown with the "solved" metric.
    solved_epsilon: String,
    metrics: Vec<MetricOption>,
    columns: Vec<ColumnView>,
    rows: Vec<RowView>,
    ranked_rows: usize,
    json_url: String,
    csv_url: String,
    /// Robustness suites only.
    robustness: Option<RobustnessView>,
    /// Suites with false loop closures: a plot and table per kind of closure.
    outlier_curves: Vec<OutlierCurvesView>,
    /// The submission quota, where the suite's truth is hidden ("3 per account in 72 hours").
    quota: Option<String>,
    /// A challenge suite (each participant has problems of their own).
    challenge: bool,
    /// What it takes when that is code too (in words).
    takes: Option<&'static str>,
    /// A suite generated in the background, while it is: how far it is.
    progress: Option<String>,
    /// The table has a column per noise level (a robustness suite).
    by_level: bool,
}

/// A dataset column's heading.
#[derive(Debug)]
pub(super) struct ColumnView {
    slug: String,
    /// A dataset's column (it links to its page); not a challenge's mean.
    dataset: bool,
    /// "deg 3.20": the average node degree (the paper asks for it beside every result).
    degree: Option<String>,
    noise: Option<String>,
}

/// The robustness plot and table of a robustness suite.
#[derive(Debug)]
pub(super) struct RobustnessView {
    /// An SVG made by `plots` (rendered with `|safe`).
    plot: String,
    levels: Vec<LevelHead>,
    rows: Vec<RobustRow>,
}

/// One kind of false closure's curves on the leaderboard page.
#[derive(Debug)]
pub(super) struct OutlierCurvesView {
    kind: String,
    curves: RobustnessView,
}

/// A noise level's column heading: the level and how many datasets it has.
#[derive(Debug)]
pub(super) struct LevelHead {
    noise: String,
    datasets: usize,
}

#[derive(Debug)]
pub(super) struct RobustRow {
    rank: String,
    method: String,
    submission_id: i64,
    baseline: bool,
    auc: String,
    /// Per level: "2 / 3".
    cells: Vec<String>,
}

/// "Fraction solved vs noise level": one curve per entry, the baselines hollow.
pub(super) fn robustness_plot(r: &Robustness) -> String {
    curves_plot(r, "Fraction solved vs noise level", "noise level (rotation sigma, rad)")
}

/// Fraction solved against `x` (the levels of `r`): one curve per entry, the baselines hollow.
fn curves_plot(r: &Robustness, title: &str, x: &str) -> String {
    let chart = Chart::new(title, Axis::linear(x), Axis::linear("fraction solved").with_range(0.0, 1.0))
        .with_dodge(3.0)
        .with_secondary_label("hollow: baselines");
    r.curves
        .iter()
        .fold(chart, |chart, c| {
            let points = r.levels.iter().map(|l| l.noise_level).zip(c.fractions.iter().copied()).collect();
            chart.with_series(
                Series::line_points(c.method.clone(), points)
                    .with_key(c.submission_id.to_string())
                    .with_band(c.lower.iter().copied().zip(c.upper.iter().copied()).collect())
                    .secondary(c.baseline),
            )
        })
        .render()
}

pub(super) fn robustness_view(r: &Robustness) -> RobustnessView {
    curves_view(r, robustness_plot(r))
}

/// A kind of false closure's curves: fraction solved against the ratio of false to true closures.
fn outlier_curves_view(o: &crate::app::boards::OutlierCurves) -> OutlierCurvesView {
    let title = format!("Fraction solved vs ratio of false closures: {}", o.kind);
    let plot = curves_plot(&o.robustness, &title, "false loop closures / true loop closures");
    OutlierCurvesView { kind: o.kind.clone(), curves: curves_view(&o.robustness, plot) }
}

fn curves_view(r: &Robustness, plot: String) -> RobustnessView {
    RobustnessView {
        plot,
        levels: r
            .levels
            .iter()
            .map(|l| LevelHead { noise: fmt_num(l.noise_level), datasets: l.dataset_ids.len() })
            .collect(),
        rows: r
            .curves
            .iter()
            .map(|c| RobustRow {
                rank: c.rank.map_or_else(|| NONE.to_owned(), |k| k.to_string()),
                method: c.method.clone(),
                submission_id: c.submission_id,
                baseline: c.baseline,
                auc: c.auc.map_or_else(|| NONE.to_owned(), |a| format!("{a:.3}")),
                cells: c.solved.iter().zip(&r.levels).map(|(k, l)| format!("{k} / {}", l.dataset_ids.len())).collect(),
            })
            .collect(),
    }
}

pub(super) fn row_views(board: &Leaderboard) -> Vec<RowView> {
    board
        .rows
        .iter()
        .map(|r| RowView {
            rank: match (r.ground_truth, r.rank) {
                (true, _) => String::new(),
                (false, Some(k)) => k.to_string(),
                (false, None) => NONE.to_owned(),
            },
            method: r.method.clone(),
            submission_id: r.submission_id,
            method_id: None,
            anonymous: false,
            private: false,
            baseline: r.baseline,
            ground_truth: r.ground_truth,
            average_rank: r.average_rank.map_or_else(|| NONE.to_owned(), fmt_rank),
            cells: r
                .values
                .iter()
                .map(|(_, c)| CellView { value: fmt_opt(c.value), rank: c.rank, other: None })
                .collect(),
            hardware: String::new(),
            hardware_full: String::new(),
            reference_seconds: String::new(),
            reference_per_dataset: None,
            sandbox_timed: false,
        })
        .collect()
}

/// How a companion value is written in a cell.
type ShowValue = fn(f64) -> String;

/// The other time metric of `key`, shown beside it in the cells.
pub(super) fn companion_metric(key: &str) -> Option<(&'static Metric, ShowValue)> {
    fn normalised(v: f64) -> String {
        format!("×{}", fmt_num(v))
    }
    fn seconds(v: f64) -> String {
        format!("{} s", fmt_num(v))
    }
    fn worst(v: f64) -> String {
        format!("worst ×{}", fmt_num(v))
    }
    fn worst_seconds(v: f64) -> String {
        format!("worst {} s", fmt_num(v))
    }
    match key {
        // An online suite's amortised time with its worst case beside it.
        "step_mean_normalised" => Some((metrics::ranked_metric("step_max_normalised")?, worst)),
        "step_mean_seconds" => Some((metrics::ranked_metric("step_max_seconds")?, worst_seconds)),
        "seconds" => Some((metrics::ranked_metric("normalized_seconds")?, normalised)),
        "normalized_seconds" => Some((metrics::ranked_metric("seconds")?, seconds)),
        _ => None,
    }
}

/// Fills in what each row shows of its submission: its method's page, its
/// privacy, its hardware and its reference seconds (`boards::References`:
/// per dataset where it has them, else one on the suite's first dataset).
pub(super) fn add_listings(rows: &mut [RowView], listings: &HashMap<i64, crate::app::boards::Listing>) {
    for row in rows.iter_mut().filter(|r| !r.ground_truth) {
        let Some(l) = row.submission_id.and_then(|id| listings.get(&id)) else { continue };
        row.method_id = l.method_id;
        row.anonymous = l.anonymous;
        row.private = !l.public;
        row.reference_seconds = fmt_opt(l.references.one);
        row.sandbox_timed = l.timed_by == TimedBy::Sandbox;
        row.reference_per_dataset = match (l.references.normalisation(), l.timed_by) {
            (Normalisation::PerDataset, TimedBy::Sandbox) => Some("WASI reference"),
            (Normalisation::PerDataset, TimedBy::Server) => Some("server's Gauss-Newton"),
            (Normalisation::PerDataset, TimedBy::Submitter) => Some("mapbench solve --reference"),
            _ => None,
        };
        if row.sandbox_timed {
            row.hardware = "server, WASI sandbox".to_owned();
            row.hardware_full =
                "timed by the scoring server, which ran the module in its sandbox on each dataset".to_owned();
        } else if l.baseline {
            row.hardware = "server".to_owned();
            row.hardware_full = "the scoring server (baselines run there)".to_owned();
        } else {
            let hw = l
                .hardware
                .as_deref()
                .map(|t| serde_json::from_str::<Value>(t).unwrap_or_else(|_| Value::String(t.to_owned())))
                .unwrap_or(Value::Null);
            row.hardware = hardware_short(&hw, 60).unwrap_or_else(|| "hardware not given".to_owned());
            row.hardware_full = hardware_short(&hw, 400).unwrap_or_default();
        }
    }
}

/// A planned suite's progress in words, while it is not all prepared.
fn progress_in_words(p: &crate::app::planned::Progress) -> Option<String> {
    if p.ready >= p.planned {
        return None;
    }
    let takes = if p.complete() {
        "it takes submissions now; they are scored once every dataset is prepared".to_owned()
    } else {
        format!("it takes submissions once all {} are there", p.planned)
    };
    Some(format!(
        "{} of {} datasets are ready ({} generated so far): the workers generate and prepare the rest in the \
         background, and the boards rank what is ready; {takes}.",
        p.ready, p.planned, p.generated
    ))
}

pub(super) async fn suite_page(
    State(state): Shared,
    viewer: Viewer,
    headers: axum::http::HeaderMap,
    Path(slug): Path<String>,
    query: Result<Query<MetricQuery>, QueryRejection>,
) -> Result<Response, WebError> {
    let Query(q) = query.map_err(|e| WebError::new(StatusCode::BAD_REQUEST, e.body_text()))?;
    // A metric named is checked before any lookup; none named is the suite's default ("" in the cache's key).
    let named = match q.metric.as_deref() {
        None | Some("") => "",
        Some(_) => pick_metric(q.metric.as_deref(), false)?.key,
    };
    // Anybody who is not signed in sees the same page: it is kept until the
    // database's revision moves (any process's change to what it shows).
    let cache_key = viewer.account.is_none().then(|| (slug.clone(), named));
    let revision = match cache_key {
        Some(_) => state.pages.revision(&state.pool).await?,
        None => 0,
    };
    if let Some(key) = &cache_key
        && let Some(page) = state.pages.get(key, revision)
    {
        return Ok(page.response(&headers));
    }
    let suite = api::find_suite(&state, &slug).await?;
    let metric = pick_metric(q.metric.as_deref(), suite.online)?;
    let mut metrics = vec![metric];
    metrics.extend(companion_metric(metric.key).map(|(other, _)| other));
    let boards =
        crate::app::boards::load_boards(&state.pool, &suite, metrics, viewer.id(), crate::app::boards::Layout::ByLevel)
            .await?;
    let page = LeaderboardPage::new(Nav::from(&viewer), suite, metric, boards)?;
    let Some(key) = cache_key else { return Ok(page.into_response()) };
    let html = page.render().map_err(|e| WebError::from(HttpError::internal(format!("rendering: {e}"))))?;
    Ok(state.pages.put(key, revision, html).response(&headers))
}

impl LeaderboardPage {
    /// The page of a suite's boards, ranked by `metric` (first) and by its
    /// companion time metric (second, when it has one).
    pub(super) fn new(
        nav: Nav,
        suite: db::Suite,
        metric: &'static Metric,
        boards: crate::app::boards::Boards,
    ) -> Result<Self, WebError> {
        let crate::app::boards::Boards { boards, by_level, robustness, outliers, listings, datasets, dim } = boards;
        let mut boards = boards.into_iter();
        let board = boards.next().ok_or_else(|| WebError::new(StatusCode::INTERNAL_SERVER_ERROR, "no leaderboard"))?;
        let mut rows = row_views(&board);
        if let (Some((_, show)), Some(other_board)) = (companion_metric(metric.key), boards.next()) {
            // The same rows ranked by the other time: only its values are used.
            for (row, r) in rows.iter_mut().zip(&board.rows) {
                let Some(o) = other_board
                    .rows
                    .iter()
                    .find(|o| o.submission_id == r.submission_id && o.ground_truth == r.ground_truth)
                else {
                    continue;
                };
                for (cell, (slug, _)) in row.cells.iter_mut().zip(&r.values) {
                    cell.other = o.values.iter().find(|(s, _)| s == slug).and_then(|(_, c)| c.value).map(show);
                }
            }
        }
        add_listings(&mut rows, &listings);
        let levels = robustness.as_ref().map(|r| r.levels.as_slice()).unwrap_or_default();
        let columns = board
            .columns
            .iter()
            .enumerate()
            .map(|(k, slug)| {
                if by_level && let Some(level) = levels.get(k) {
                    return ColumnView {
                        slug: match level.dataset_ids.len() {
                            1 => format!("{slug} (1 problem)"),
                            n => format!("{slug} ({n} problems)"),
                        },
                        dataset: false,
                        degree: None,
                        noise: Some(format!("σ {}", fmt_num(level.noise_level))),
                    };
                }
                let d = datasets.iter().find(|d| &d.slug == slug);
                ColumnView {
                    slug: slug.clone(),
                    dataset: d.is_some(),
                    degree: d.map(|d| format!("deg {:.2}", d.avg_degree)),
                    noise: d.and_then(|d| d.noise_level).map(|n| format!("σ {}", fmt_num(n))),
                }
            })
            .collect();
        let quota = crate::app::intake::limits_submissions(&suite, &datasets)
            .then(|| format!("{} per account in {} hours", suite.quota_count, fmt_num(suite.quota_hours)));
        let takes = (suite.accepts != Accepts::Files).then(|| accepts_in_words(suite.accepts, suite.problems_hidden));
        let progress = crate::app::planned::Progress::of(&suite, &datasets).and_then(|p| progress_in_words(&p));
        Ok(LeaderboardPage {
            nav,
            takes,
            json_url: format!("/api/v1/suites/{}/leaderboard?metric={}", suite.slug, metric.key),
            csv_url: format!("/api/v1/suites/{}/leaderboard?metric={}&format=csv", suite.slug, metric.key),
            slug: suite.slug,
            name: suite.name,
            description: suite.description,
            metric,
            metric_label: metric.label_in(dim),
            solved_epsilon: fmt_num(suite.solved_epsilon),
            metrics: metrics::ranked_metrics()
                .filter(|m| metrics::offered_on(m, suite.online, &datasets))
                .map(|m| MetricOption { key: m.key, label: m.label_in(dim), selected: m.key == metric.key })
                .collect(),
            columns,
            ranked_rows: rows.iter().filter(|r| !r.ground_truth).count(),
            rows,
            robustness: robustness.map(|r| robustness_view(&r)),
            outlier_curves: outliers.iter().map(outlier_curves_view).collect(),
            challenge: suite.kind == SuiteKind::Challenge,
            quota,
            progress,
            by_level,
        })
    }
}
