//! /api/v1/suites/{slug}/leaderboard: a suite's board as JSON or CSV, with its ETag.

use axum::Json;
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::{Routes, Shared};
use crate::app::boards::{self, Listing};
use crate::db::Suite;
use crate::http::session::Viewer;
use crate::http::{HttpError, caching, pick_metric, views};
use crate::leaderboard::{self, Leaderboard};

pub(super) fn routes() -> Routes {
    OpenApiRouter::default().routes(routes!(leaderboard))
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct BoardQuery {
    /// The metric to rank by (default chi2; /docs/metrics lists them).
    pub metric: Option<String>,
    /// "json" (the default) or "csv".
    pub format: Option<String>,
}

/// The leaderboard as JSON; a robustness suite's has its curves under "robustness".
pub fn board_json(
    suite: &Suite,
    board: &Leaderboard,
    robustness: Option<&leaderboard::Robustness>,
    outliers: &[boards::OutlierCurves],
    listings: &std::collections::HashMap<i64, Listing>,
    dim: Option<mapbench_evaluator::Dim>,
) -> views::LeaderboardView {
    let rows = board
        .rows
        .iter()
        .map(|r| {
            let listing = r.submission_id.and_then(|id| listings.get(&id));
            views::BoardRow {
                rank: r.rank,
                method: r.method.clone(),
                submission_id: r.submission_id,
                baseline: r.baseline,
                ground_truth: r.ground_truth,
                average_rank: r.average_rank,
                values: r.values.iter().map(|(slug, cell)| (slug.clone(), *cell)).collect(),
                method_id: listing.and_then(|l| l.method_id),
                anonymous: listing.is_some_and(|l| l.anonymous),
                public: listing.is_none_or(|l| l.public),
                timed_by: listing.map(|l| l.timed_by.as_str()),
                normalised: listing.map(|l| l.references.normalisation()),
            }
        })
        .collect();
    let curves = |r: &leaderboard::Robustness| views::RobustnessView {
        levels: r.levels.iter().map(|l| l.noise_level).collect(),
        datasets_per_level: r.levels.iter().map(|l| l.dataset_ids.len()).collect(),
        curves: r.curves.clone(),
    };
    views::LeaderboardView {
        suite: suite.slug.clone(),
        metric: board.metric.key.to_owned(),
        metric_label: board.metric.label_in(dim),
        lower_is_better: board.metric.lower_is_better,
        datasets: board.columns.clone(),
        rows,
        robustness: robustness.map(curves),
        outliers: outliers
            .iter()
            .map(|o| views::OutlierCurvesView { kind: o.kind.clone(), curves: curves(&o.robustness) })
            .collect(),
    }
}

/// The leaderboard; with the owner's token it also has the owner's private submissions.
#[utoipa::path(get, path = "/api/v1/suites/{slug}/leaderboard", tag = "results", params(("slug" = String, Path), BoardQuery),
    responses((status = 200, description = "JSON, or CSV with ?format=csv; an ETag that changes with the board",
            content((views::LeaderboardView = "application/json"), (String = "text/csv"))),
        (status = 304, description = "the client's If-None-Match names this board: it has not changed"),
        (status = 400, body = views::ErrorBody), (status = 404, body = views::ErrorBody)))]
pub(super) async fn leaderboard(
    State(state): Shared,
    viewer: Viewer,
    headers: HeaderMap,
    Path(slug): Path<String>,
    Query(q): Query<BoardQuery>,
) -> Result<Response, HttpError> {
    let suite = super::find_suite(&state, &slug).await?;
    let metric = pick_metric(q.metric.as_deref(), suite.online)?;
    let csv = match q.format.as_deref() {
        None | Some("" | "json") => false,
        Some("csv") => true,
        Some(other) => {
            return Err(HttpError::new(StatusCode::BAD_REQUEST, format!("unknown format '{other}' (json or csv)")));
        }
    };
    // The revision moves on every change a board shows: the same tag is the same board.
    let revision = state.pages.revision(&state.pool).await?;
    let who = viewer.id().map_or_else(|| "anybody".to_owned(), |id| format!("account{}", id.0));
    let etag = caching::weak_etag(&format!(
        "{revision}-{}-{}-{}-{who}",
        suite.id,
        metric.key,
        if csv { "csv" } else { "json" }
    ));
    let cache = if viewer.id().is_some() { "private, no-cache" } else { "public, no-cache" };
    if caching::matches(&headers, &etag) {
        return Ok(caching::not_modified(&etag, cache));
    }
    let boards::Boards { mut boards, robustness, outliers, listings, dim, .. } =
        boards::load_boards(&state.pool, &suite, vec![metric], viewer.id(), boards::Layout::Datasets).await?;
    let board = boards.pop().ok_or_else(|| HttpError::internal("no leaderboard was ranked"))?;
    let mut response = if csv {
        (
            [
                (header::CONTENT_TYPE, "text/csv; charset=utf-8".to_owned()),
                (header::CONTENT_DISPOSITION, format!("attachment; filename=\"{}-{}.csv\"", suite.slug, metric.key)),
            ],
            leaderboard::to_csv(&board),
        )
            .into_response()
    } else {
        Json(board_json(&suite, &board, robustness.as_ref(), &outliers, &listings, dim)).into_response()
    };
    caching::set(response.headers_mut(), &etag, cache);
    Ok(response)
}
