//! Traces (chi2 over time) and step timings of a submission.

use serde::Serialize;

use super::{Conn, on};

/// One scored snapshot of a convergence trace.
#[derive(Debug, Clone, PartialEq, sqlx::FromRow, Serialize, serde::Deserialize, utoipa::ToSchema)]
pub struct TracePoint {
    #[serde(skip)]
    pub dataset_id: i64,
    pub seconds: f64,
    pub chi2: Option<f64>,
    pub mse_xy: Option<f64>,
    pub mse_theta: Option<f64>,
    pub mse_xy_optimum: Option<f64>,
    pub mse_theta_optimum: Option<f64>,
    /// An online run's checkpoint: the step after which its estimate was asked for.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub step: Option<i64>,
}

pub async fn insert_trace(db: &mut Conn, submission_id: i64, points: &[TracePoint]) -> Result<(), sqlx::Error> {
    for (seq, p) in points.iter().enumerate() {
        on!(db, |db| sqlx::query(
            "INSERT INTO trace_points (submission_id, dataset_id, seq, seconds, chi2, mse_xy, mse_theta,
                 mse_xy_optimum, mse_theta_optimum, step) VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10)",
        )
        .bind(submission_id)
        .bind(p.dataset_id)
        .bind(seq as i64)
        .bind(p.seconds)
        .bind(p.chi2)
        .bind(p.mse_xy)
        .bind(p.mse_theta)
        .bind(p.mse_xy_optimum)
        .bind(p.mse_theta_optimum)
        .bind(p.step)
        .execute(&mut *db)
        .await
        .map(|r| r.rows_affected()))?;
    }
    Ok(())
}

/// A submission's traces, in dataset then time order.
pub async fn traces(db: &mut Conn, submission_id: i64) -> Result<Vec<TracePoint>, sqlx::Error> {
    on!(db, |db| sqlx::query_as(
        "SELECT dataset_id, seconds, chi2, mse_xy, mse_theta, mse_xy_optimum, mse_theta_optimum, step FROM trace_points
         WHERE submission_id = $1 ORDER BY dataset_id, seq",
    )
    .bind(submission_id)
    .fetch_all(db)
    .await)
}

/// A dataset's per-step timing as stored.
#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct StepTimingRow {
    pub dataset_id: i64,
    pub steps: i64,
    pub total_seconds: f64,
    pub mean_seconds: f64,
    pub max_seconds: f64,
    pub p99_seconds: f64,
    /// JSON array of every step's seconds.
    pub seconds: String,
    /// Who measured them: the submitter (`<dataset>.steps.csv`) or the sandbox (an online run).
    pub timed_by: crate::model::TimedBy,
}

pub async fn insert_step_timing(db: &mut Conn, submission_id: i64, t: &StepTimingRow) -> Result<(), sqlx::Error> {
    on!(db, |db| sqlx::query(
        "INSERT INTO step_timings (submission_id, dataset_id, steps, total_seconds, mean_seconds, max_seconds,
             p99_seconds, seconds, timed_by) VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9)",
    )
    .bind(submission_id)
    .bind(t.dataset_id)
    .bind(t.steps)
    .bind(t.total_seconds)
    .bind(t.mean_seconds)
    .bind(t.max_seconds)
    .bind(t.p99_seconds)
    .bind(&t.seconds)
    .bind(t.timed_by)
    .execute(db)
    .await
    .map(|r| r.rows_affected()))
    .map(drop)
}

pub async fn step_timings(db: &mut Conn, submission_id: i64) -> Result<Vec<StepTimingRow>, sqlx::Error> {
    on!(db, |db| sqlx::query_as(
        "SELECT dataset_id, steps, total_seconds, mean_seconds, max_seconds, p99_seconds, seconds, timed_by
         FROM step_timings
         WHERE submission_id = $1",
    )
    .bind(submission_id)
    .fetch_all(db)
    .await)
}

/// The step times of a suite's baselines among `keys` on each dataset:
/// (method name, dataset slug, the JSON array of every step's seconds), in
/// the order of `keys`' rows' ids.
pub async fn baseline_step_times(
    db: &mut Conn,
    suite_id: i64,
    keys: &[&str],
) -> Result<Vec<(String, String, String)>, sqlx::Error> {
    let mut out = Vec::new();
    for key in keys {
        let rows: Vec<(String, String, String)> = on!(db, |db| sqlx::query_as(
            "SELECT s.method, d.slug, t.seconds FROM step_timings t
             JOIN submissions s ON s.id = t.submission_id JOIN datasets d ON d.id = t.dataset_id
             WHERE s.suite_id = $1 AND s.baseline = $2 ORDER BY d.id",
        )
        .bind(suite_id)
        .bind(*key)
        .fetch_all(&mut *db)
        .await)?;
        out.extend(rows);
    }
    Ok(out)
}

/// One of a submission's archive files by its path, if it has it.
pub async fn submission_file(db: &mut Conn, submission_id: i64, path: &str) -> Result<Option<Vec<u8>>, sqlx::Error> {
    on!(db, |db| sqlx::query_scalar("SELECT content FROM submission_files WHERE submission_id = $1 AND path = $2")
        .bind(submission_id)
        .bind(path)
        .fetch_optional(db)
        .await)
}

/// Keeps `content` as a submission's file `path`, replacing one of that path
/// (a baseline's weights when its dataset is prepared again).
pub async fn put_submission_file(
    db: &mut Conn,
    submission_id: i64,
    path: &str,
    content: &[u8],
) -> Result<(), sqlx::Error> {
    on!(db, |db| sqlx::query(
        "INSERT INTO submission_files (submission_id, path, content) VALUES ($1, $2, $3)
         ON CONFLICT (submission_id, path) DO UPDATE SET content = excluded.content",
    )
    .bind(submission_id)
    .bind(path)
    .bind(content)
    .execute(&mut *db)
    .await
    .map(|_| ()))
}

/// A submission's other archive files (steps, traces), as uploaded.
pub async fn submission_files(db: &mut Conn, submission_id: i64) -> Result<Vec<(String, Vec<u8>)>, sqlx::Error> {
    on!(db, |db| sqlx::query_as("SELECT path, content FROM submission_files WHERE submission_id = $1 ORDER BY path")
        .bind(submission_id)
        .fetch_all(db)
        .await)
}
