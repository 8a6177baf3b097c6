//! A submission's page: scores, convergence and step plots, maps.

use askama::Template;
use askama_web::WebTemplate;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use serde_json::Value;

use crate::app::boards::{self, Normalisation, References, SuiteReferences};
use crate::db::{self, TracePoint};
use crate::http::AppState;
use crate::http::api::{self};
use crate::http::session::Viewer;
use crate::http::views::{DatasetResult, StepTiming, SubmissionView};
use crate::metrics::{self};
use crate::model::{self, TimedBy};
use crate::plots::map::{ClosureClass, Map, Reference, Vertex};
use crate::plots::{Axis, Chart, Series};
use crate::text::{NONE, fmt_num};
use mapbench_evaluator::Dim;

use super::{Nav, Shared, WebError, fmt_opt, fmt_time};

/// The per-dataset score columns of a submission page: (JSON key, heading
/// in the dimension `dim`): the metrics with a column, then the evaluator's version.
pub(super) fn score_columns(dim: Option<Dim>) -> impl Iterator<Item = (&'static str, String)> {
    let scores = metrics::ALL.iter().filter_map(move |m| Some((m.key, m.column_in(dim)?)));
    scores.chain([("evaluator_version", "evaluator".to_owned())])
}

/// What a result's posterior lost to being written with few digits
/// (`scoring::score` adds the digits and the likely chi2 at full precision).
fn precision_note(r: &DatasetResult) -> Option<String> {
    let digits = r.scores.get("significant_digits")?.as_u64()?;
    let full = r.scores.get("chi2_full_precision")?.as_f64()?;
    let chi2 = r.scores.get("chi2").and_then(Value::as_f64).map_or_else(|| NONE.to_owned(), |c| format!("{c:.6}"));
    Some(format!(
        "{}: the posterior was written with {digits} significant digits, which cannot hold a minimum exactly: \
         its chi2 is {chi2}, and at full precision the same map would likely reach {full:.6}. Write 17 digits \
         (%.17g) to be scored on what the method reached.",
        r.dataset,
    ))
}

/// The dimension of a submission's results (each says its problem's "dim"),
/// when they agree on one.
fn dim_of(results: &[DatasetResult]) -> Option<Dim> {
    let dims: Vec<Option<i64>> = results.iter().map(|r| r.scores.get("dim").and_then(Value::as_i64)).collect();
    match dims.first().copied().flatten() {
        Some(d) if dims.iter().all(|x| *x == Some(d)) => match d {
            2 => Some(Dim::Two),
            3 => Some(Dim::Three),
            _ => None,
        },
        _ => None,
    }
}

#[derive(Debug)]
pub(super) struct ResultView {
    dataset: String,
    cells: Vec<String>,
}

/// A plot of a submission page: an SVG made by `plots` (rendered with `|safe`).
#[derive(Debug)]
pub(super) struct PlotView {
    /// An anchor-friendly identifier ("chi2-linear").
    kind: &'static str,
    svg: String,
}

/// A dataset's per-step timing (the paper's Fig. 6).
#[derive(Debug)]
pub(super) struct StepsView {
    steps: String,
    mean: String,
    max: String,
    p99: String,
    total: String,
    /// max / mean: how far the worst step is above the amortised cost.
    peak_ratio: String,
    plots: Vec<PlotView>,
    /// Markers on every step (up to [`STEP_MARKERS`] steps), else the line only.
    markers: bool,
}

/// A dataset's plots on a submission page.
#[derive(Debug)]
pub(super) struct DatasetPlots {
    dataset: String,
    /// Snapshots in the trace.
    snapshots: usize,
    chi2_plots: Vec<PlotView>,
    mse_plots: Vec<PlotView>,
    /// "chi2 of the ground truth: 1234.5" (the reference line), when known.
    truth_line: Option<String>,
    steps: Option<StepsView>,
}

/// Steps up to which each step gets a marker (and its exact values in the SVG).
pub(super) const STEP_MARKERS: usize = 2000;

pub(super) fn finite(x: Option<f64>) -> Option<f64> {
    x.filter(|x| x.is_finite())
}

/// A number of a result's scores (`DatasetResult::scores`).
pub(super) fn score_at(r: &DatasetResult, key: &str) -> Option<f64> {
    finite(r.scores.get(key).and_then(Value::as_f64))
}

/// (seconds, value) of every trace point that has the value; (step, value)
/// where the points are an online run's checkpoints (each has its step).
pub(super) fn trace_points(trace: &[TracePoint], value: fn(&TracePoint) -> Option<f64>) -> Vec<(f64, f64)> {
    let by_step = by_step(trace);
    trace
        .iter()
        .filter_map(|p| {
            let x = if by_step { p.step.map(|k| k as f64) } else { Some(p.seconds) };
            Some((finite(x)?, finite(value(p))?))
        })
        .collect()
}

/// Whether a trace is an online run's checkpoints, drawn against the step.
fn by_step(trace: &[TracePoint]) -> bool {
    !trace.is_empty() && trace.iter().all(|p| p.step.is_some())
}

/// The x axis of a trace's plots, and the words of their titles.
fn trace_axis(by_step: bool) -> (Axis, &'static str) {
    match by_step {
        true => (Axis::linear("step"), "step"),
        false => (Axis::linear("time (s)"), "time"),
    }
}

/// The online references' step times on one dataset (name, seconds of each
/// step), drawn beside a submission's (the paper's Fig. 6).
pub(super) type ReferenceSteps = Vec<(String, Vec<f64>)>;

/// chi2 vs time, linear and log y, with the ground truth's (and the optimum's) chi2 as reference lines.
pub(super) fn chi2_plots(
    method: &str,
    dataset: &str,
    points: &[(f64, f64)],
    truth: Option<f64>,
    optimum: Option<f64>,
    by_step: bool,
) -> Vec<PlotView> {
    let chart = |kind: &'static str, y: Axis, title: String| {
        let mut c = Chart::new(title, trace_axis(by_step).0, y)
            .with_series(Series::line_points(method.to_owned(), points.to_vec()).with_key(dataset.to_owned()));
        if let Some(t) = truth {
            c = c.with_ref_line(t, "chi2 of the ground truth");
        }
        // On the log axis only: on the linear one both lines sit near 0, one label over the other.
        if let Some(o) = optimum.filter(|_| kind == "chi2-log") {
            c = c.with_ref_line(o, "chi2 of the optimum");
        }
        PlotView { kind, svg: c.render() }
    };
    let x = trace_axis(by_step).1;
    vec![
        chart("chi2-linear", Axis::linear("chi2"), format!("{dataset}: chi2 vs {x}")),
        chart("chi2-log", Axis::log10("chi2 (log)"), format!("{dataset}: chi2 vs {x} (log chi2)")),
    ]
}

/// MSE_xy vs time, linear and log y.
pub(super) fn mse_plots(method: &str, dataset: &str, points: &[(f64, f64)], by_step: bool) -> Vec<PlotView> {
    let chart = |kind: &'static str, y: Axis, title: String| PlotView {
        kind,
        svg: Chart::new(title, trace_axis(by_step).0, y)
            .with_series(Series::line_points(method.to_owned(), points.to_vec()).with_key(dataset.to_owned()))
            .render(),
    };
    let x = trace_axis(by_step).1;
    vec![
        chart("mse-linear", Axis::linear("MSE xy (m²)"), format!("{dataset}: MSE xy vs {x}")),
        chart("mse-log", Axis::log10("MSE xy (m², log)"), format!("{dataset}: MSE xy vs {x} (log MSE)")),
    ]
}

/// The cost of each step against its index (the paper's Fig. 6), linear and log y.
/// On an online suite the references' steps are drawn on the same axes.
pub(super) fn step_plots(
    method: &str,
    dataset: &str,
    seconds: &[f64],
    markers: bool,
    references: &[(String, Vec<f64>)],
) -> Vec<PlotView> {
    let indexed = |s: &[f64]| -> Vec<(f64, f64)> { s.iter().enumerate().map(|(i, &t)| (i as f64, t)).collect() };
    let points = indexed(seconds);
    let chart = |kind: &'static str, y: Axis, title: String| {
        let series = if markers {
            Series::line_points(method.to_owned(), points.clone())
        } else {
            Series::line(method.to_owned(), points.clone())
        };
        let mut chart = Chart::new(title, Axis::linear("step"), y).with_series(series.with_key(dataset.to_owned()));
        for (name, s) in references.iter().filter(|(name, _)| name != method) {
            chart = chart.with_series(Series::line(name.clone(), indexed(s)).with_key(format!("{dataset}/{name}")));
        }
        PlotView { kind, svg: chart.render() }
    };
    vec![
        chart("steps-linear", Axis::linear("seconds per step"), format!("{dataset}: time per step")),
        chart("steps-log", Axis::log10("seconds per step (log)"), format!("{dataset}: time per step (log)")),
    ]
}

pub(super) fn steps_view(
    method: &str,
    dataset: &str,
    steps: &StepTiming,
    references: &[(String, Vec<f64>)],
) -> StepsView {
    let seconds: Vec<f64> =
        steps.seconds.as_array().map(|a| a.iter().filter_map(Value::as_f64).collect()).unwrap_or_default();
    let markers = seconds.len() <= STEP_MARKERS;
    let (mean, max) = (finite(Some(steps.mean_seconds)), finite(Some(steps.max_seconds)));
    StepsView {
        steps: steps.steps.to_string(),
        mean: fmt_opt(mean),
        max: fmt_opt(max),
        p99: fmt_opt(finite(Some(steps.p99_seconds))),
        total: fmt_opt(finite(Some(steps.total_seconds))),
        peak_ratio: match (mean, max) {
            (Some(m), Some(x)) if m > 0.0 => fmt_num(x / m),
            _ => NONE.to_owned(),
        },
        plots: if seconds.is_empty() { Vec::new() } else { step_plots(method, dataset, &seconds, markers, references) },
        markers,
    }
}

/// `references`: the online references' steps on this dataset, drawn beside its own.
pub(super) fn dataset_plots(
    method: &str,
    r: &DatasetResult,
    references: &[(String, Vec<f64>)],
) -> Option<DatasetPlots> {
    let dataset = r.dataset.clone();
    let trace = &r.trace;
    let chi2 = trace_points(trace, |p| p.chi2);
    let mse = trace_points(trace, |p| p.mse_xy);
    let truth = score_at(r, "chi2_truth");
    let steps = r.steps.as_ref().map(|s| steps_view(method, &dataset, s, references));
    let step = by_step(trace);
    let chi2_plots = if chi2.len() >= 2 {
        chi2_plots(method, &dataset, &chi2, truth, score_at(r, "chi2_optimum"), step)
    } else {
        Vec::new()
    };
    let mse_plots = if mse.len() >= 2 { mse_plots(method, &dataset, &mse, step) } else { Vec::new() };
    if chi2_plots.is_empty() && mse_plots.is_empty() && steps.is_none() {
        return None;
    }
    Some(DatasetPlots {
        truth_line: truth.filter(|_| !chi2_plots.is_empty()).map(fmt_num),
        snapshots: trace.len(),
        dataset,
        chi2_plots,
        mse_plots,
        steps,
    })
}

/// A submission's hardware, in short: "CPU model, N cores" from the JSON the
/// `submit` command attaches, or the text as given (cut to `max` characters).
pub(super) fn hardware_short(v: &Value, max: usize) -> Option<String> {
    let s = match v {
        Value::Object(m) => {
            let cpu = m.get("cpu").and_then(Value::as_str).map(str::trim).filter(|c| !c.is_empty());
            let cores = m.get("cores").and_then(Value::as_u64).map(|c| format!("{c} cores"));
            let parts: Vec<String> = cpu.map(str::to_owned).into_iter().chain(cores).collect();
            if parts.is_empty() { serde_json::to_string(v).ok()? } else { parts.join(", ") }
        }
        Value::String(s) if !s.trim().is_empty() => s.trim().to_owned(),
        Value::Null | Value::String(_) => return None,
        other => other.to_string(),
    };
    Some(match s.char_indices().nth(max) {
        Some((i, _)) => format!("{}…", &s[..i]),
        None => s,
    })
}

/// The fields of the hardware JSON that [`hardware_short`] does not show
/// already, as (key, value) for a small table: nothing is said twice. A text,
/// or an object without a CPU or cores (shown whole in short), has none.
pub(super) fn hardware_details(v: &Value) -> Vec<(String, String)> {
    const SHORT: [&str; 2] = ["cpu", "cores"];
    match v {
        Value::Object(m) if SHORT.iter().any(|k| m.contains_key(*k)) => m
            .iter()
            .filter(|(k, _)| !SHORT.contains(&k.as_str()))
            .map(|(k, v)| {
                (
                    k.clone(),
                    match v {
                        Value::String(s) => s.clone(),
                        other => other.to_string(),
                    },
                )
            })
            .collect(),
        _ => Vec::new(),
    }
}

#[derive(Debug, Template, WebTemplate)]
#[template(path = "submission.html")]
pub(super) struct SubmissionPage {
    pub(super) id: i64,
    pub(super) suite: String,
    pub(super) method: String,
    pub(super) baseline: bool,
    pub(super) description: String,
    pub(super) paper_url: Option<String>,
    pub(super) code_url: Option<String>,
    pub(super) status: String,
    pub(super) pending: bool,
    pub(super) error: Option<String>,
    pub(super) created_at: Option<String>,
    pub(super) finished_at: Option<String>,
    pub(super) headings: Vec<String>,
    /// Datasets whose posterior was written with few digits, and what chi2
    /// full precision would likely have reached.
    pub(super) precision_notes: Vec<String>,
    /// What the upload's checks noticed (the owner's only, as the API's 202 said).
    pub(super) upload_notices: Vec<String>,
    pub(super) results: Vec<ResultView>,
    /// An outlier dataset's scores (its true edges, the declared weights), where a result has them.
    pub(super) outlier_headings: Vec<String>,
    pub(super) outlier_results: Vec<ResultView>,
    /// The hardware, in short ("server" for a baseline).
    pub(super) hardware: Option<String>,
    pub(super) hardware_details: Vec<(String, String)>,
    pub(super) reference_seconds: Option<String>,
    /// Each dataset's time divides by a reference timed on that dataset.
    pub(super) reference_per_dataset: bool,
    /// Where the reference seconds come from.
    pub(super) reference_note: &'static str,
    pub(super) plots: Vec<DatasetPlots>,
    /// Posteriors over the public truth of training datasets.
    pub(super) maps: Vec<MapView>,
    pub(super) nav: Nav,
    /// The method's page (none for a baseline, or an anonymous submission but to its owner).
    pub(super) method_id: Option<i64>,
    /// The owning account's name, unless anonymous (to anybody but the owner).
    pub(super) owner: Option<String>,
    pub(super) bibtex: Option<String>,
    pub(super) anonymous: bool,
    /// The owner asked for it to be public.
    published: bool,
    /// Everybody sees it (published and scored).
    public: bool,
    /// The viewer owns it: the page shows the publish and withdraw forms.
    pub(super) yours: bool,
    /// Scored but left off the leaderboard, and why.
    pub(super) unranked_because: Option<String>,
    /// The server ran a module and measured the times (a code submission, the WASI baseline).
    pub(super) sandbox_timed: bool,
    /// The module's run on each dataset.
    pub(super) runs: Vec<RunView>,
}

/// One run of a module, as the submission page shows it.
#[derive(Debug)]
pub(super) struct RunView {
    dataset: String,
    seconds: String,
    error: Option<String>,
    log: Option<String>,
}

/// A link target only if it is a plain web URL (the intake checks this too).
pub(super) fn web_url(url: Option<&str>) -> Option<String> {
    url.filter(|u| u.starts_with("https://") || u.starts_with("http://")).map(str::to_owned)
}

/// A cell of a result's row: its own fields (solved, seconds), or one of its scores.
pub(super) fn score_cell(r: &DatasetResult, key: &str) -> String {
    let yes_no = |b: bool| if b { "yes" } else { "no" }.to_owned();
    match key {
        "solved" => r.solved.map_or_else(|| NONE.to_owned(), yes_no),
        "seconds" => fmt_opt(finite(r.seconds)),
        _ => match r.scores.get(key) {
            Some(Value::Bool(b)) => yes_no(*b),
            Some(Value::String(s)) => s.clone(),
            Some(v) => fmt_opt(v.as_f64()),
            None => NONE.to_owned(),
        },
    }
}

impl SubmissionPage {
    /// The page of the API's answer for a submission, whose times divide by
    /// `references` (as on the leaderboard).
    /// The page without online references (the snapshots' pages).
    #[cfg(test)]
    pub(super) fn from_view(v: &SubmissionView, references: &References) -> Self {
        Self::with_online_references(v, references, &[])
    }

    /// The page, with the online references' steps (by dataset slug) drawn beside the submission's.
    pub(super) fn with_online_references(
        v: &SubmissionView,
        references: &References,
        online: &[(String, ReferenceSteps)],
    ) -> Self {
        let baseline = v.baseline;
        let sandbox_timed = v.timed_by == TimedBy::Sandbox;
        let results = v
            .results
            .iter()
            .map(|r| {
                let mut cells: Vec<String> = score_columns(None).map(|(key, _)| score_cell(r, key)).collect();
                let normalised = match (finite(r.seconds), references.on(&r.dataset)) {
                    (Some(s), Some(rs)) if rs > 0.0 => Some(s / rs),
                    _ => None,
                };
                cells.push(fmt_opt(normalised));
                ResultView { dataset: r.dataset.clone(), cells }
            })
            .collect();
        let mut headings: Vec<String> = score_columns(dim_of(&v.results)).map(|(_, h)| h).collect();
        headings.push("normalised time".to_owned());
        let outlier_headings: Vec<String> = metrics::OUTLIER_KEYS
            .iter()
            .filter_map(|k| metrics::metric(k))
            .map(|m| m.label_in(dim_of(&v.results)))
            .collect();
        let outlier_results: Vec<ResultView> = v
            .results
            .iter()
            .filter(|r| r.scores.contains_key("chi2_inliers"))
            .map(|r| ResultView {
                dataset: r.dataset.clone(),
                cells: metrics::OUTLIER_KEYS.iter().map(|k| score_cell(r, k)).collect(),
            })
            .collect();
        let runs = v
            .runs
            .iter()
            .map(|r| RunView {
                dataset: r.dataset.clone(),
                seconds: fmt_opt(finite(Some(r.seconds))),
                error: r.error.clone(),
                log: r.log.clone().filter(|l| !l.is_empty()),
            })
            .collect();
        SubmissionPage {
            hardware: if baseline || sandbox_timed {
                Some("server (the scoring machine)".to_owned())
            } else {
                hardware_short(&v.hardware, 120)
            },
            hardware_details: if baseline || sandbox_timed { Vec::new() } else { hardware_details(&v.hardware) },
            reference_seconds: references.one.map(fmt_num),
            reference_per_dataset: references.normalisation() == Normalisation::PerDataset,
            reference_note: match (references.normalisation(), v.timed_by) {
                (Normalisation::PerDataset, TimedBy::Server) => {
                    "per dataset: the server's Gauss-Newton baseline on each dataset"
                }
                (Normalisation::PerDataset, TimedBy::Sandbox) => {
                    "per dataset: the WASI reference solver on each dataset, in the same sandbox"
                }
                (Normalisation::PerDataset, TimedBy::Submitter) => {
                    "per dataset: mapbench solve --reference on each dataset, on the submitter's machine"
                }
                _ => "mapbench solve --reference on the suite's first dataset, on the submitter's machine",
            },
            sandbox_timed,
            runs,
            plots: v
                .results
                .iter()
                .filter_map(|r| {
                    let of = online.iter().find(|(slug, _)| *slug == r.dataset).map_or(&[][..], |(_, s)| &s[..]);
                    dataset_plots(&v.method, r, of)
                })
                .collect(),
            maps: Vec::new(),
            nav: Nav::default(),
            method_id: v.method_id,
            owner: v.owner.clone(),
            bibtex: v.bibtex.clone(),
            anonymous: v.anonymous,
            published: v.published,
            public: v.public,
            yours: v.yours,
            unranked_because: v.unranked_because.clone(),
            method: v.method.clone(),
            baseline,
            results,
            outlier_headings,
            outlier_results,
            headings,
            precision_notes: v.results.iter().filter_map(precision_note).collect(),
            upload_notices: v.notices.clone(),
            id: v.id,
            suite: v.suite.clone(),
            description: v.description.clone(),
            paper_url: web_url(v.paper_url.as_deref()),
            code_url: web_url(v.code_url.as_deref()),
            pending: !v.status.finished(),
            status: v.status.as_str().to_owned(),
            error: v.error.clone().filter(|e| !e.is_empty()),
            created_at: Some(fmt_time(v.created_at)),
            finished_at: v.finished_at.map(fmt_time),
        }
    }
}

/// On an online suite, the online references' step times on each dataset
/// (by slug); empty elsewhere.
async fn online_references(pool: &db::Pool, suite: &str) -> Result<Vec<(String, ReferenceSteps)>, sqlx::Error> {
    let mut conn = pool.acquire().await?;
    let Some(suite) = db::suite_by_slug(&mut conn, suite).await? else { return Ok(Vec::new()) };
    if !suite.online {
        return Ok(Vec::new());
    }
    let keys: Vec<&str> = crate::code::OnlineReference::ALL.iter().map(|r| r.key()).collect();
    let mut out: Vec<(String, ReferenceSteps)> = Vec::new();
    for (method, dataset, seconds) in db::baseline_step_times(&mut conn, suite.id, &keys).await? {
        let seconds: Vec<f64> = serde_json::from_str(&seconds).unwrap_or_default();
        match out.iter_mut().find(|(slug, _)| *slug == dataset) {
            Some((_, refs)) => refs.push((method, seconds)),
            None => out.push((dataset, vec![(method, seconds)])),
        }
    }
    Ok(out)
}

/// What a submission's times divide by, on each dataset (`boards::References`).
pub(super) async fn references_of(pool: &db::Pool, v: &SubmissionView) -> Result<References, sqlx::Error> {
    let suite_references = match v.timed_by {
        TimedBy::Submitter => SuiteReferences::default(),
        TimedBy::Server | TimedBy::Sandbox => {
            let mut conn = pool.acquire().await?;
            let suite = db::suite_by_slug(&mut conn, &v.suite).await?;
            drop(conn);
            match suite {
                Some(suite) => boards::suite_references(pool, &suite).await?,
                None => SuiteReferences::default(),
            }
        }
    };
    Ok(References::of(v.timed_by, v.reference_seconds, v.reference_timings.clone(), &suite_references))
}

pub(super) async fn submission_page(
    State(state): Shared,
    viewer: Viewer,
    Path(id): Path<String>,
) -> Result<SubmissionPage, WebError> {
    let id = api::submission_id(&id)?;
    let v = api::submission_json(&state, &viewer, id).await?;
    let references = references_of(&state.pool, &v).await?;
    let online = online_references(&state.pool, &v.suite).await?;
    // A map for each result the answer shows (its rules say which).
    let shown: Vec<String> = v.results.iter().map(|r| r.dataset.clone()).collect();
    let maps = map_views(&state, id, &v.suite, &shown).await?;
    // Rendering the plots (every trace point and step) is CPU work: off the executor.
    let mut page =
        tokio::task::spawn_blocking(move || SubmissionPage::with_online_references(&v, &references, &online))
            .await
            .map_err(|e| {
                WebError::new(StatusCode::INTERNAL_SERVER_ERROR, format!("rendering ended abnormally: {e}"))
            })?;
    page.maps = maps;
    page.nav = Nav::from(&viewer);
    Ok(page)
}

/// What a map is drawn against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum MapKind {
    /// Aligned onto the ground truth of a training dataset (it is public).
    Truth,
    /// Aligned onto the optimum of a dataset that has no ground truth.
    Optimum,
    /// As submitted, coloured by each vertex's share of chi2: the truth of
    /// this dataset is hidden, and a map aligned onto it (or coloured by its
    /// per-vertex errors) would reveal it.
    Residuals,
}

/// A submission's map of one dataset.
#[derive(Debug)]
pub(super) struct MapView {
    pub(super) dataset: String,
    pub(super) svg: String,
    /// A 3D dataset's side view (x-z), beside the top view in `svg`.
    pub(super) side: Option<String>,
    pub(super) spatial: bool,
    pub(super) kind: MapKind,
}

/// Which plane a map shows: the top view (x-y), or a 3D problem's side view (x-z).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum View {
    Top,
    Side,
}

impl View {
    /// The coordinate drawn upwards, its axis title, and the chart title's words.
    fn vertical(self) -> (usize, &'static str, &'static str) {
        match self {
            View::Top => (1, "y (m)", ""),
            View::Side => (2, "z (m)", ", from the side (x-z)"),
        }
    }
}

impl MapView {
    /// The template's switch (askama compares strings more simply than enums).
    fn kind_key(&self) -> &'static str {
        match self.kind {
            MapKind::Truth => "truth",
            MapKind::Optimum => "optimum",
            MapKind::Residuals => "residuals",
        }
    }
}

/// The maps of a submission, one per dataset: over the truth where it is
/// public, over the optimum where there is no truth, and by the map's own
/// residuals where the truth is hidden.
pub(super) async fn map_views(
    state: &AppState,
    submission_id: i64,
    suite_slug: &str,
    shown: &[String],
) -> Result<Vec<MapView>, WebError> {
    let mut conn = state.pool.acquire().await?;
    let Some(suite) = db::suite_by_slug(&mut conn, suite_slug).await? else { return Ok(Vec::new()) };
    if suite.problems_hidden {
        // A map draws the problem's shape: none where the problems are hidden.
        return Ok(Vec::new());
    }
    let mut datasets = db::datasets_of_suite(&mut conn, suite.id).await?;
    datasets.retain(|d| shown.contains(&d.slug));
    let posteriors = db::posteriors(&mut conn, submission_id).await?;
    // A training dataset with false closures draws the method's rejections.
    let mut weights = std::collections::HashMap::new();
    for d in datasets.iter().filter(|d| d.outlier_ratio.is_some() && d.publishes_inliers(suite.problems_hidden)) {
        if let Some(w) = db::submission_file(&mut conn, submission_id, &format!("{}.weights.csv", d.slug)).await? {
            weights.insert(d.id, w);
        }
    }
    drop(conn);
    let paths = state.paths.clone();
    let problems_hidden = suite.problems_hidden;
    // Parsing and aligning are CPU work: off the executor.
    tokio::task::spawn_blocking(move || {
        datasets
            .iter()
            .filter_map(|d| {
                let p = posteriors.iter().find(|p| p.dataset_id == d.id)?;
                map_view(&paths, d, problems_hidden, &p.content, weights.get(&d.id).map(Vec::as_slice))
            })
            .collect()
    })
    .await
    .map_err(|e| WebError::new(StatusCode::INTERNAL_SERVER_ERROR, format!("rendering ended abnormally: {e}")))
}

/// One dataset's map, or none when a file is missing or does not read (the
/// scores say what went wrong; a map is an extra). Where the dataset's inlier
/// set is public (a training dataset with false closures), its loop closures
/// are drawn true or false, and kept or rejected by `weights` (the
/// submission's `<dataset>.weights.csv`) when it has them.
pub(super) fn map_view(
    paths: &crate::config::Paths,
    d: &model::Dataset,
    problems_hidden: bool,
    posterior: &[u8],
    weights: Option<&[u8]>,
) -> Option<MapView> {
    use crate::truth::{Hidden, read};
    use mapbench_evaluator::Named;
    use mapbench_evaluator::evaluation::{aligned_map, loop_closures, residual_map};
    let name = format!("{}.g2o", d.slug);
    let problem = crate::parsed::problem(&paths.problem(&d.problem_file)).ok()?;
    let estimate = mapbench_evaluator::read_estimate(&name, posterior, None).ok()?;
    let posterior = Named { name: &name, estimate: &estimate };
    let spatial = d.dim == 3;
    let closures = loop_closures(&problem);
    let classes = if d.publishes_inliers(problems_hidden) {
        let edges = mapbench_evaluator::outliers::edge_count(&problem);
        let inliers = crate::truth::read_inliers(paths, &d.slug, edges).ok().flatten();
        let weights = weights.and_then(|b| mapbench_evaluator::outliers::read_weights("weights", b, edges).ok());
        inliers
            .map_or_else(Vec::new, |i| mapbench_evaluator::outliers::closure_classes(&problem, &i, weights.as_deref()))
    } else {
        Vec::new()
    };
    let views = |chart: &dyn Fn(View) -> String| (chart(View::Top), spatial.then(|| chart(View::Side)));
    let (kind, (svg, side)) = if d.publishes_truth(problems_hidden) {
        let truth = read(paths, &d.slug, Hidden::Truth).ok()??;
        let map = aligned_map(&problem, posterior, Named { name: "truth", estimate: &truth }).ok()?;
        (MapKind::Truth, views(&|v| aligned_chart(&d.slug, &map, &closures, &classes, "ground truth", v)))
    } else if !d.has_truth {
        let optimum = read(paths, &d.slug, Hidden::Optimum).ok()??;
        let map = aligned_map(&problem, posterior, Named { name: "optimum", estimate: &optimum }).ok()?;
        (MapKind::Optimum, views(&|v| aligned_chart(&d.slug, &map, &closures, &classes, "optimum", v)))
    } else {
        let map = residual_map(&problem, posterior).ok()?;
        (MapKind::Residuals, views(&|v| residual_chart(&d.slug, &map, &closures, &classes, v)))
    };
    Some(MapView { dataset: d.slug.clone(), svg, side, spatial, kind })
}

/// A submission's map of one dataset in `view`: `at` picks a vertex's
/// position (3 coordinates) and its colour's value.
fn map_chart<V>(
    title: String,
    rows: &[V],
    at: impl Fn(&V) -> (u64, bool, [f64; 3], f64),
    value_title: &str,
    reference: Option<Reference>,
    (closures, classes): (&[(u32, u32)], &[ClosureClass]),
    view: View,
) -> String {
    let (up, up_title, _) = view.vertical();
    Map {
        title,
        x_title: "x (m)".into(),
        y_title: up_title.into(),
        vertices: rows
            .iter()
            .map(|r| {
                let (id, pose, p, value) = at(r);
                Vertex { id, pose, at: (p[0], p[up]), value }
            })
            .collect(),
        value_title: value_title.into(),
        reference,
        closures: closures.to_vec(),
        closure_classes: classes.to_vec(),
    }
    .render()
}

/// The posterior aligned onto the reference (dashed underneath), coloured by
/// each vertex's position error, with the problem's loop closures.
pub(super) fn aligned_chart(
    slug: &str,
    map: &[mapbench_evaluator::accuracy::AlignedVertex],
    closures: &[(u32, u32)],
    classes: &[ClosureClass],
    reference: &str,
    view: View,
) -> String {
    let (up, _, seen) = view.vertical();
    let under =
        Reference { name: reference.into(), at: map.iter().map(|v| (v.reference[0], v.reference[up])).collect() };
    map_chart(
        format!("{slug}: the posterior aligned onto the {reference}{seen}"),
        map,
        |v| (v.id, v.pose, v.estimate, v.error),
        "position error (m)",
        Some(under),
        (closures, classes),
        view,
    )
}

/// The posterior as submitted, coloured by each vertex's share of chi2, with
/// the problem's loop closures; nothing of a reference.
pub(super) fn residual_chart(
    slug: &str,
    map: &[mapbench_evaluator::evaluation::ResidualVertex],
    closures: &[(u32, u32)],
    classes: &[ClosureClass],
    view: View,
) -> String {
    let (_, _, seen) = view.vertical();
    map_chart(
        format!("{slug}: the posterior by its share of chi2{seen}"),
        map,
        |v| (v.id, v.pose, v.position, v.chi2),
        "share of chi2",
        None,
        (closures, classes),
        view,
    )
}
