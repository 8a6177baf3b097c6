//! What admins do to submissions: hide (with a reason) and show again,
//! delete, and score again, one submission or a whole suite (after an
//! evaluator upgrade: the datasets' optima and baselines are recomputed and
//! every submission is scored again, each score stored with the evaluator
//! version that made it).
//!
//! A re-run clears the old scores and queues the job in one transaction, so
//! a submission is never half old and half new. A submission that is being
//! scored already is left to its job, except by a suite's re-run, which
//! takes a running job back (it read the references the re-run replaces).

use crate::db::{Conn, Pool, on};

use crate::db::queue::{self, JobKind};
use crate::db::{self, now_ms, write_tx};

/// Why an admin action did not happen.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ModerationError {
    #[error("{0}")]
    NotFound(String),
    #[error("{0}")]
    Conflict(String),
    #[error("database: {0}")]
    Database(String),
}

impl From<sqlx::Error> for ModerationError {
    fn from(e: sqlx::Error) -> Self {
        ModerationError::Database(e.to_string())
    }
}

fn no_submission(id: i64) -> ModerationError {
    ModerationError::NotFound(format!("there is no submission {id}"))
}

/// Hides a researcher's submission from everybody but its owner (and admins), or shows it again.
pub async fn set_hidden(pool: &Pool, id: i64, reason: Option<&str>) -> Result<(), ModerationError> {
    let reason = reason.map(|r| r.trim().chars().filter(|c| *c != '\0').take(500).collect::<String>());
    // Through the writers' lock: on PostgreSQL every writer to a table the
    // revision counts takes it first, so none waits on another in reverse order.
    let mut tx = pool.write_tx().await?;
    let r = on!(tx, |tx| sqlx::query(
        "UPDATE submissions SET hidden_at = $1, hidden_reason = $2 WHERE id = $3 AND baseline IS NULL"
    )
    .bind(reason.as_ref().map(|_| now_ms()))
    .bind(reason.filter(|r| !r.is_empty()))
    .bind(id)
    .execute(tx)
    .await
    .map(|r| r.rows_affected()))?;
    if r == 0 {
        return Err(no_submission(id));
    }
    tx.commit().await?;
    Ok(())
}

/// Deletes a researcher's submission with its files, scores and jobs.
pub async fn delete(pool: &Pool, id: i64) -> Result<(), ModerationError> {
    // Through the writers' lock: on PostgreSQL every writer to a table the
    // revision counts takes it first, so none waits on another in reverse order.
    let mut tx = pool.write_tx().await?;
    let r = on!(tx, |tx| sqlx::query("DELETE FROM submissions WHERE id = $1 AND baseline IS NULL")
        .bind(id)
        .execute(tx)
        .await
        .map(|r| r.rows_affected()))?;
    if r == 0 {
        return Err(no_submission(id));
    }
    tx.commit().await?;
    Ok(())
}

/// Clears a submission's scores and queues it to be scored again; false
/// when it has a job already. With `take_back` (a suite's rerun) a job that is
/// running is taken back from its worker and queued again: it read the
/// references that the rerun replaces. A queued one is left as it is: its
/// claim waits for the datasets' new references.
async fn requeue(tx: &mut Conn, id: i64, take_back: bool) -> Result<bool, sqlx::Error> {
    let taken_back = take_back && queue::take_back_scoring(tx, id).await?;
    if !taken_back && queue::has_open_job(tx, "submission_id", id).await? {
        return Ok(false);
    }
    db::clear_submission_scores(tx, id).await?;
    on!(tx, |tx| sqlx::query(
        "UPDATE submissions SET status = 'queued', error = NULL, finished_at = NULL WHERE id = $1"
    )
    .bind(id)
    .execute(&mut *tx)
    .await
    .map(|r| r.rows_affected()))?;
    if !taken_back {
        queue::enqueue(tx, JobKind::ScoreSubmission(id)).await?;
    }
    Ok(true)
}

/// Scores one researcher's submission again.
pub async fn rerun(pool: &Pool, id: i64) -> Result<(), ModerationError> {
    let mut tx = write_tx(pool).await?;
    let baseline: Option<Option<String>> =
        on!(tx, |tx| sqlx::query_scalar("SELECT baseline FROM submissions WHERE id = $1")
            .bind(id)
            .fetch_optional(&mut *tx)
            .await)?;
    match baseline {
        None => return Err(no_submission(id)),
        Some(Some(_)) => {
            return Err(ModerationError::Conflict(format!(
                "submission {id} is a baseline: re-run its suite to recompute the baselines"
            )));
        }
        Some(None) => {}
    }
    if !requeue(&mut tx, id, false).await? {
        return Err(ModerationError::Conflict(format!("submission {id} is being scored already")));
    }
    tx.commit().await?;
    Ok(())
}

/// What a suite's re-run queued.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, utoipa::ToSchema)]
pub struct SuiteRerun {
    pub datasets: usize,
    pub submissions: usize,
    /// Left to the jobs they already have: a dataset being prepared, a
    /// submission queued (whose claim waits for the new references).
    pub skipped: usize,
}

/// Recomputes every dataset of a suite (optimum, baselines) and scores every
/// researcher's submission again: after an evaluator upgrade.
pub async fn rerun_suite(pool: &Pool, slug: &str) -> Result<SuiteRerun, ModerationError> {
    let mut tx = write_tx(pool).await?;
    let Some(suite) = db::suite_by_slug(&mut tx, slug).await? else {
        return Err(ModerationError::NotFound(format!("there is no suite '{slug}'")));
    };
    let mut out = SuiteRerun { datasets: 0, submissions: 0, skipped: 0 };
    for d in db::datasets_of_suite(&mut tx, suite.id).await? {
        if queue::has_open_job(&mut tx, "dataset_id", d.id).await? {
            out.skipped += 1;
            continue;
        }
        // Not ready: the suite's submissions wait for the new optimum.
        db::mark_dataset_unready(&mut tx, d.id).await?;
        queue::enqueue(&mut tx, JobKind::PrepareDataset(d.id)).await?;
        out.datasets += 1;
    }
    let ids: Vec<i64> =
        on!(tx, |tx| sqlx::query_scalar("SELECT id FROM submissions WHERE suite_id = $1 AND baseline IS NULL")
            .bind(suite.id)
            .fetch_all(&mut *tx)
            .await)?;
    for id in ids {
        if requeue(&mut tx, id, true).await? {
            out.submissions += 1;
        } else {
            out.skipped += 1;
        }
    }
    tx.commit().await?;
    Ok(out)
}

/// How many of a suite's sandbox-timed scores each sandbox version timed
/// (those timed before versions were kept: version 1).
pub async fn sandbox_versions(pool: &Pool, suite_id: i64) -> Result<Vec<(String, i64)>, sqlx::Error> {
    on!(pool, |pool| sqlx::query_as(
        "SELECT COALESCE(e.sandbox_version, '1') AS v, count(*) FROM evaluations e
         JOIN submissions s ON s.id = e.submission_id
         WHERE s.suite_id = $1 AND e.timed_by = 'sandbox' GROUP BY v ORDER BY v",
    )
    .bind(suite_id)
    .fetch_all(pool)
    .await)
}

/// How many of a suite's scores each evaluator version made.
pub async fn evaluator_versions(pool: &Pool, suite_id: i64) -> Result<Vec<(String, i64)>, sqlx::Error> {
    on!(pool, |pool| sqlx::query_as(
        "SELECT e.evaluator_version, count(*) FROM evaluations e JOIN submissions s ON s.id = e.submission_id
         WHERE s.suite_id = $1 GROUP BY e.evaluator_version ORDER BY e.evaluator_version",
    )
    .bind(suite_id)
    .fetch_all(pool)
    .await)
}
