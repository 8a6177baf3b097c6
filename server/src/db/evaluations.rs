//! Evaluations: the scores of a submission on a dataset, and the posteriors kept.

use super::{Conn, now_ms, on};
use crate::model::TimedBy;

#[derive(Debug, Clone, sqlx::FromRow)]
pub struct EvaluationRow {
    pub submission_id: i64,
    pub dataset_id: i64,
    pub scores: String,
    pub solved: Option<bool>,
    pub seconds: Option<f64>,
    pub evaluator_version: String,
    /// Who measured `seconds`.
    pub timed_by: TimedBy,
    /// The version of the sandbox that timed it, where the sandbox did (`Sandbox::version`).
    pub sandbox_version: Option<String>,
}

/// Inserts one evaluation. The primary key (submission, dataset) makes a second
/// scoring of the same posterior an error rather than a duplicate.
pub async fn insert_evaluation(db: &mut Conn, e: &EvaluationRow) -> Result<(), sqlx::Error> {
    on!(db, |db| sqlx::query(
        "INSERT INTO evaluations (submission_id, dataset_id, scores, solved, seconds, evaluator_version, created_at,
             timed_by, sandbox_version)
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9)",
    )
    .bind(e.submission_id)
    .bind(e.dataset_id)
    .bind(&e.scores)
    .bind(e.solved)
    .bind(e.seconds)
    .bind(&e.evaluator_version)
    .bind(now_ms())
    .bind(e.timed_by)
    .bind(&e.sandbox_version)
    .execute(db)
    .await
    .map(|r| r.rows_affected()))
    .map(drop)
}

/// What a submission's scores on a dataset are: the tables a rerun clears.
/// (Its posterior stays: a rerun scores it again.)
pub const SCORE_TABLES: [&str; 4] = ["evaluations", "trace_points", "step_timings", "code_runs"];

/// Removes a submission's scores ([`SCORE_TABLES`]) on one dataset.
pub async fn clear_scores(db: &mut Conn, submission_id: i64, dataset_id: i64) -> Result<(), sqlx::Error> {
    delete_scores_where(db, "submission_id = $1 AND dataset_id = $2", &[submission_id, dataset_id]).await
}

/// Removes a submission's scores ([`SCORE_TABLES`]) on every dataset.
pub async fn clear_submission_scores(db: &mut Conn, submission_id: i64) -> Result<(), sqlx::Error> {
    delete_scores_where(db, "submission_id = $1", &[submission_id]).await
}

/// Clears the scores ([`SCORE_TABLES`]) of every baseline row of a suite on
/// one dataset. A dataset prepared again (a suite's rerun)
/// replaces its baseline rows, and a row that the preparation does not make
/// again (a run in the sandbox that failed, an online reference left out, a
/// robust baseline on a dataset without inliers now) keeps no score against
/// the old references and the old evaluator.
pub async fn clear_baseline_scores(db: &mut Conn, suite_id: i64, dataset_id: i64) -> Result<(), sqlx::Error> {
    let baselines = "dataset_id = $1 AND submission_id IN (SELECT id FROM submissions WHERE suite_id = $2 AND baseline IS NOT NULL)";
    delete_scores_where(db, baselines, &[dataset_id, suite_id]).await
}

/// Deletes the rows that `condition` picks ($1, $2, ... bound to `args` in
/// turn) from every one of [`SCORE_TABLES`].
async fn delete_scores_where(db: &mut Conn, condition: &str, args: &[i64]) -> Result<(), sqlx::Error> {
    for table in SCORE_TABLES {
        let sql = format!("DELETE FROM {table} WHERE {condition}");
        on!(db, |db| {
            let mut query = sqlx::query(sqlx::AssertSqlSafe(sql.as_str()));
            for &arg in args {
                query = query.bind(arg);
            }
            query.execute(&mut *db).await.map(drop)
        })?;
    }
    Ok(())
}

/// Stores a posterior the server computed (a baseline's, or a module's run),
/// in place of one stored before.
pub async fn insert_posterior(
    db: &mut Conn,
    submission_id: i64,
    dataset_id: i64,
    content: &[u8],
    seconds: Option<f64>,
) -> Result<(), sqlx::Error> {
    on!(db, |db| sqlx::query(
        "INSERT INTO posteriors (submission_id, dataset_id, content, reported_seconds) VALUES ($1, $2, $3, $4)
         ON CONFLICT (submission_id, dataset_id)
         DO UPDATE SET content = excluded.content, reported_seconds = excluded.reported_seconds",
    )
    .bind(submission_id)
    .bind(dataset_id)
    .bind(content)
    .bind(seconds)
    .execute(db)
    .await
    .map(|r| r.rows_affected()))
    .map(drop)
}

/// Removes every posterior of a submission (a code submission's, before its module runs again).
pub async fn delete_posteriors(db: &mut Conn, submission_id: i64) -> Result<(), sqlx::Error> {
    on!(db, |db| sqlx::query("DELETE FROM posteriors WHERE submission_id = $1")
        .bind(submission_id)
        .execute(db)
        .await
        .map(|r| r.rows_affected()))
    .map(drop)
}

pub async fn evaluations_of_submission(db: &mut Conn, submission_id: i64) -> Result<Vec<EvaluationRow>, sqlx::Error> {
    on!(db, |db| sqlx::query_as(
        "SELECT e.submission_id, e.dataset_id, e.scores, e.solved, e.seconds, e.evaluator_version, e.timed_by,
             e.sandbox_version
         FROM evaluations e JOIN datasets d ON d.id = e.dataset_id
         WHERE e.submission_id = $1 ORDER BY d.position",
    )
    .bind(submission_id)
    .fetch_all(db)
    .await)
}

pub async fn evaluations_of_suite(db: &mut Conn, suite_id: i64) -> Result<Vec<EvaluationRow>, sqlx::Error> {
    on!(db, |db| sqlx::query_as(
        "SELECT e.submission_id, e.dataset_id, e.scores, e.solved, e.seconds, e.evaluator_version, e.timed_by,
             e.sandbox_version
         FROM evaluations e JOIN submissions s ON s.id = e.submission_id
         WHERE s.suite_id = $1 AND s.status = 'done'",
    )
    .bind(suite_id)
    .fetch_all(db)
    .await)
}

#[derive(Debug, Clone, sqlx::FromRow)]
pub struct Posterior {
    pub dataset_id: i64,
    pub content: Vec<u8>,
    pub reported_seconds: Option<f64>,
}

pub async fn posteriors(db: &mut Conn, submission_id: i64) -> Result<Vec<Posterior>, sqlx::Error> {
    on!(db, |db| sqlx::query_as(
        "SELECT dataset_id, content, reported_seconds FROM posteriors WHERE submission_id = $1"
    )
    .bind(submission_id)
    .fetch_all(db)
    .await)
}
