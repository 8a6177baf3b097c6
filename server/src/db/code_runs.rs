//! Code runs: what a code submission's module did on each dataset.

use super::{Conn, now_ms, on};
use crate::model::Accepts;

/// One run of a module on one dataset.
#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct CodeRun {
    pub submission_id: i64,
    pub dataset_id: i64,
    /// Wall seconds, measured by the server.
    pub seconds: f64,
    /// Why it produced no scored posterior (`None`: it did).
    pub error: Option<String>,
    /// The start of its stderr.
    pub log: String,
}

/// Stores a run, replacing an earlier one of the same module on the same dataset.
pub async fn insert_code_run(db: &mut Conn, r: &CodeRun) -> Result<(), sqlx::Error> {
    on!(db, |db| sqlx::query(
        "INSERT INTO code_runs (submission_id, dataset_id, seconds, error, log, created_at)
         VALUES ($1, $2, $3, $4, $5, $6)
         ON CONFLICT (submission_id, dataset_id)
         DO UPDATE SET seconds = excluded.seconds, error = excluded.error, log = excluded.log,
             created_at = excluded.created_at",
    )
    .bind(r.submission_id)
    .bind(r.dataset_id)
    .bind(r.seconds)
    .bind(&r.error)
    .bind(&r.log)
    .bind(now_ms())
    .execute(db)
    .await
    .map(|r| r.rows_affected()))
    .map(drop)
}

/// A submission's runs, in suite order.
pub async fn code_runs(db: &mut Conn, submission_id: i64) -> Result<Vec<CodeRun>, sqlx::Error> {
    on!(db, |db| sqlx::query_as(
        "SELECT r.submission_id, r.dataset_id, r.seconds, r.error, r.log
         FROM code_runs r JOIN datasets d ON d.id = r.dataset_id
         WHERE r.submission_id = $1 ORDER BY d.position",
    )
    .bind(submission_id)
    .fetch_all(db)
    .await)
}

/// Sets what a suite takes, and whether its problems are hidden.
pub async fn set_suite_accepts(
    db: &mut Conn,
    suite_id: i64,
    accepts: Accepts,
    problems_hidden: bool,
    online: bool,
) -> Result<(), sqlx::Error> {
    on!(db, |db| sqlx::query("UPDATE suites SET accepts = $1, problems_hidden = $2, online = $3 WHERE id = $4")
        .bind(accepts)
        .bind(problems_hidden)
        .bind(online)
        .bind(suite_id)
        .execute(db)
        .await
        .map(|r| r.rows_affected()))
    .map(drop)
}
