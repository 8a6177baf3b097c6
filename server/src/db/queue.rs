//! The work queue, behind these few functions, on SQLite (workers of one
//! machine) or PostgreSQL (workers of many: claims use FOR UPDATE SKIP LOCKED).
//!
//! A job is a row. It is enqueued in the transaction that creates its subject,
//! claimed with one UPDATE ... RETURNING that sets a lease, and completed in
//! the transaction that stores its results, which checks that the lease is
//! still this worker's: a worker that lost its lease (it stalled past the
//! expiry and another claimed the job) commits nothing. A job whose lease
//! expired (its worker crashed) is claimable again; attempts are counted.

use std::time::Duration;

use crate::db::{Conn, Pool, now_ms, on};
// A job's state takes a submission's four words (`jobs.state`).
use crate::model::Status;

/// What a job does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JobKind {
    /// Compute a dataset's optimum and score the baselines on it.
    PrepareDataset(i64),
    /// Score a submission's posteriors.
    ScoreSubmission(i64),
    /// Draw a challenge participant's instance set (`challenge_sets.id`).
    DrawInstances(i64),
    /// Generate the next batch of a planned suite's missing datasets (`suites.id`; `app::planned`).
    FillSuite(i64),
}

/// A claimed job.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Claim {
    pub job_id: i64,
    pub kind: JobKind,
    /// 1 on the first claim.
    pub attempts: i64,
    /// This claim's lease: completion must present it.
    pub lease: String,
}

/// After this many claims a job that never completed (it crashed its worker
/// every time) is failed instead of claimed again.
pub const MAX_ATTEMPTS: i64 = 3;

/// Claims after which a job that never reported back (its process died each
/// time: killed, or crashed by the job itself) is given up. Higher than
/// [`MAX_ATTEMPTS`]: a host restarting its server should not fail anybody's
/// submission, while a job that takes the process down every time must stop.
pub const MAX_CLAIMS: i64 = 10;

/// Whether a queued or running job concerns this subject (`column`: dataset_id or submission_id).
pub async fn has_open_job(tx: &mut Conn, column: &str, id: i64) -> Result<bool, sqlx::Error> {
    let sql = format!("SELECT EXISTS (SELECT 1 FROM jobs WHERE {column} = $1 AND state IN ('queued', 'running'))");
    on!(tx, |tx| sqlx::query_scalar(sqlx::AssertSqlSafe(sql)).bind(id).fetch_one(tx).await)
}

/// Every kind's word in `jobs.kind`. The table takes any word with exactly
/// one subject (migration 0010), so a new kind is a variant and a word here;
/// a worker claims only the words it knows, and leaves a newer server's jobs
/// to a worker of that version.
const KINDS: [&str; 4] = [PREPARE_DATASET, SCORE_SUBMISSION, DRAW_INSTANCES, FILL_SUITE];
const PREPARE_DATASET: &str = "prepare_dataset";
const SCORE_SUBMISSION: &str = "score_submission";
const DRAW_INSTANCES: &str = "draw_instances";
const FILL_SUITE: &str = "fill_suite";

impl JobKind {
    fn word(self) -> &'static str {
        match self {
            JobKind::PrepareDataset(_) => PREPARE_DATASET,
            JobKind::ScoreSubmission(_) => SCORE_SUBMISSION,
            JobKind::DrawInstances(_) => DRAW_INSTANCES,
            JobKind::FillSuite(_) => FILL_SUITE,
        }
    }
}

pub async fn enqueue(db: &mut Conn, kind: JobKind) -> Result<i64, sqlx::Error> {
    let name = kind.word();
    let (dataset, submission, set, suite) = match kind {
        JobKind::PrepareDataset(d) => (Some(d), None, None, None),
        JobKind::ScoreSubmission(s) => (None, Some(s), None, None),
        JobKind::DrawInstances(c) => (None, None, Some(c), None),
        JobKind::FillSuite(s) => (None, None, None, Some(s)),
    };
    let now = now_ms();
    on!(db, |db| {
        sqlx::query_scalar(
            "INSERT INTO jobs (kind, dataset_id, submission_id, challenge_set_id, suite_id, run_after, created_at)
         VALUES ($1, $2, $3, $4, $5, $6, $7) RETURNING id",
        )
        .bind(name)
        .bind(dataset)
        .bind(submission)
        .bind(set)
        .bind(suite)
        .bind(now)
        .bind(now)
        .fetch_one(db)
        .await
    })
}

/// A fresh lease name: the worker's name and 64 random bits.
fn lease_name(worker: &str) -> String {
    let nonce = getrandom::u64().unwrap_or_else(|_| now_ms().unsigned_abs());
    format!("{worker}/{nonce:016x}")
}

#[derive(sqlx::FromRow)]
struct ClaimRow {
    id: i64,
    kind: String,
    dataset_id: Option<i64>,
    submission_id: Option<i64>,
    challenge_set_id: Option<i64>,
    suite_id: Option<i64>,
    attempts: i64,
}

fn to_claim(row: ClaimRow, lease: String) -> Option<Claim> {
    let kind = match (row.kind.as_str(), row.dataset_id, row.submission_id, row.challenge_set_id, row.suite_id) {
        (PREPARE_DATASET, Some(d), ..) => JobKind::PrepareDataset(d),
        (SCORE_SUBMISSION, _, Some(s), ..) => JobKind::ScoreSubmission(s),
        (DRAW_INSTANCES, _, _, Some(c), _) => JobKind::DrawInstances(c),
        (FILL_SUITE, .., Some(s)) => JobKind::FillSuite(s),
        _ => return None,
    };
    Some(Claim { job_id: row.id, kind, attempts: row.attempts, lease })
}

/// The claimable jobs: queued and due, or running with an expired lease.
/// A submission that can be scored goes first (scoring takes milliseconds,
/// preparing a suite of a thousand datasets minutes: nobody's upload waits
/// behind a suite filling in the background), then the other jobs in the
/// order they came; a submission is scored only once every
/// dataset it has a posterior for is ready (its optimum is known), so that
/// a challenge participant's new instances hold up nobody else's scores. A
/// code submission, which has no posteriors until it runs, waits for every
/// dataset of its suite.
const CLAIMABLE: &str =
    "((j.state = 'queued' AND j.run_after <= $1) OR (j.state = 'running' AND j.lease_expires_at < $1))
     AND NOT (j.kind = 'score_submission' AND EXISTS (
         SELECT 1 FROM posteriors p JOIN datasets d ON d.id = p.dataset_id
         WHERE p.submission_id = j.submission_id AND d.ready_at IS NULL))
     AND NOT (j.kind = 'score_submission' AND EXISTS (
         SELECT 1 FROM submissions s JOIN datasets d ON d.suite_id = s.suite_id
         WHERE s.id = j.submission_id AND s.kind = 'code' AND d.ready_at IS NULL))";

/// Claims the next job, if any, for `lease_for`, in the caller's write
/// transaction (the worker marks a submission it claims as running in the
/// same one: `jobs::Worker::claim`).
pub async fn claim(db: &mut Conn, worker: &str, lease_for: Duration) -> Result<Option<Claim>, sqlx::Error> {
    claim_where(db, worker, lease_for, None).await
}

/// Claims one particular job, if it is claimable, in the caller's write
/// transaction (the import command prepares its own dataset).
pub async fn claim_job(
    db: &mut Conn,
    worker: &str,
    lease_for: Duration,
    job_id: i64,
) -> Result<Option<Claim>, sqlx::Error> {
    claim_where(db, worker, lease_for, Some(job_id)).await
}

async fn claim_where(
    db: &mut Conn,
    worker: &str,
    lease_for: Duration,
    job_id: Option<i64>,
) -> Result<Option<Claim>, sqlx::Error> {
    let lease = lease_name(worker);
    let now = now_ms();
    // SQLite has one writer at a time, so the select and the update cannot
    // interleave with another claim. PostgreSQL's claims run side by side:
    // each locks the row it picks, and passes over rows another claim holds.
    let lock = if db.is_postgres() { "FOR UPDATE OF j SKIP LOCKED" } else { "" };
    let known = KINDS.map(|k| format!("'{k}'")).join(", ");
    let sql = format!(
        "UPDATE jobs SET state = 'running', attempts = attempts + 1, lease_owner = $2, lease_expires_at = $3,
             started_at = $1
         WHERE id = (SELECT j.id FROM jobs j WHERE {CLAIMABLE} AND j.kind IN ({known}) AND ($4 IS NULL OR j.id = $4)
                     ORDER BY j.kind <> 'score_submission', j.id LIMIT 1 {lock})
         RETURNING id, kind, dataset_id, submission_id, challenge_set_id, suite_id, attempts"
    );
    let row: Option<ClaimRow> = on!(db, |db| sqlx::query_as(sqlx::AssertSqlSafe(sql))
        .bind(now)
        .bind(&lease)
        .bind(now + lease_for.as_millis() as i64)
        .bind(job_id)
        .fetch_optional(db)
        .await)?;
    Ok(row.and_then(|r| to_claim(r, lease)))
}

/// Extends a lease; `false` when it is no longer this claim's.
pub async fn renew(db: &Pool, claim: &Claim, lease_for: Duration) -> Result<bool, sqlx::Error> {
    let r = on!(db, |db| sqlx::query(
        "UPDATE jobs SET lease_expires_at = $1 WHERE id = $2 AND lease_owner = $3 AND state = 'running'"
    )
    .bind(now_ms() + lease_for.as_millis() as i64)
    .bind(claim.job_id)
    .bind(&claim.lease)
    .execute(db)
    .await
    .map(|r| r.rows_affected()))?;
    Ok(r == 1)
}

/// Takes a submission's running score job back from its worker: queued again
/// at once, that claim not counted against its attempts. A suite's rerun does
/// this, since the running job read the references that the rerun replaces.
/// The worker's results are then dropped at its commit ([`complete`] finds
/// the lease gone). True when there was such a job.
pub async fn take_back_scoring(db: &mut Conn, submission_id: i64) -> Result<bool, sqlx::Error> {
    let r = on!(db, |db| sqlx::query(
        "UPDATE jobs SET state = 'queued', attempts = CASE WHEN attempts > 0 THEN attempts - 1 ELSE 0 END,
             run_after = $1, lease_owner = NULL, lease_expires_at = NULL
         WHERE submission_id = $2 AND kind = $3 AND state = 'running'",
    )
    .bind(now_ms())
    .bind(submission_id)
    .bind(SCORE_SUBMISSION)
    .execute(db)
    .await
    .map(|r| r.rows_affected()))?;
    Ok(r > 0)
}

/// Ends the job in the caller's transaction, which also holds its results:
/// `false` (and the caller rolls back) when the lease is no longer this claim's.
pub async fn complete(db: &mut Conn, claim: &Claim, state: Ended<'_>) -> Result<bool, sqlx::Error> {
    let (state, error) = match state {
        Ended::Done => (Status::Done, None),
        Ended::Failed(e) => (Status::Failed, Some(e)),
    };
    let r = on!(db, |db| sqlx::query(
        "UPDATE jobs SET state = $1, last_error = coalesce($2, last_error), finished_at = $3, lease_owner = NULL,
             lease_expires_at = NULL
         WHERE id = $4 AND lease_owner = $5 AND state = 'running'",
    )
    .bind(state)
    .bind(error)
    .bind(now_ms())
    .bind(claim.job_id)
    .bind(&claim.lease)
    .execute(db)
    .await
    .map(|r| r.rows_affected()))?;
    Ok(r == 1)
}

/// How a job ended.
#[derive(Debug, Clone, Copy)]
pub enum Ended<'a> {
    Done,
    Failed(&'a str),
}

/// Gives a job back after a failure that may pass (the server's, not the
/// input's): queued again after a backoff that doubles with each attempt.
pub async fn retry_later(db: &Pool, claim: &Claim, error: &str) -> Result<(), sqlx::Error> {
    let backoff = 1000i64 << claim.attempts.clamp(0, 10);
    on!(db, |db| sqlx::query(
        "UPDATE jobs SET state = 'queued', run_after = $1, last_error = $2, lease_owner = NULL, lease_expires_at = NULL
         WHERE id = $3 AND lease_owner = $4 AND state = 'running'",
    )
    .bind(now_ms() + backoff)
    .bind(error)
    .bind(claim.job_id)
    .bind(&claim.lease)
    .execute(db)
    .await
    .map(|r| r.rows_affected()))
    .map(drop)
}

/// Gives a job back without counting the attempt (a worker shutting down
/// cleanly mid-job): it is claimable again at once.
pub async fn release(db: &Pool, claim: &Claim) -> Result<(), sqlx::Error> {
    on!(db, |db| sqlx::query(
        "UPDATE jobs SET state = 'queued', attempts = CASE WHEN attempts > 0 THEN attempts - 1 ELSE 0 END, run_after = $1, lease_owner = NULL,
             lease_expires_at = NULL
         WHERE id = $2 AND lease_owner = $3 AND state = 'running'",
    )
    .bind(now_ms())
    .bind(claim.job_id)
    .bind(&claim.lease)
    .execute(db)
    .await.map(|r| r.rows_affected()))
    .map(drop)
}

/// Counts of jobs by state (for tests and the health check).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, utoipa::ToSchema)]
pub struct Counts {
    pub queued: i64,
    pub running: i64,
    pub done: i64,
    pub failed: i64,
}

pub async fn counts(db: &Pool) -> Result<Counts, sqlx::Error> {
    let rows: Vec<(Status, i64)> =
        on!(db, |db| sqlx::query_as("SELECT state, count(*) FROM jobs GROUP BY state").fetch_all(db).await)?;
    let mut c = Counts::default();
    for (state, n) in rows {
        match state {
            Status::Queued => c.queued = n,
            Status::Running => c.running = n,
            Status::Done => c.done = n,
            Status::Failed => c.failed = n,
        }
    }
    Ok(c)
}

/// Jobs by (kind, state), for /metrics.
pub async fn counts_by_kind(db: &Pool) -> Result<Vec<(String, Status, i64)>, sqlx::Error> {
    on!(db, |db| sqlx::query_as("SELECT kind, state, count(*) FROM jobs GROUP BY kind, state ORDER BY kind, state")
        .fetch_all(db)
        .await)
}

/// The seconds scoring took, over every submission scored: the latest
/// attempt's start to the job's end. Returns (sum, count, the count in each
/// bucket: at most `bounds[0]`, then above each bound and at most the next,
/// and last above every bound).
pub async fn scoring_seconds(db: &Pool, bounds: &[f64]) -> Result<(f64, u64, Vec<u64>), sqlx::Error> {
    let rows: Vec<(f64,)> = on!(db, |db| sqlx::query_as(
        "SELECT CAST(finished_at - started_at AS DOUBLE PRECISION) / 1000 FROM jobs
         WHERE kind = 'score_submission' AND state = 'done' AND started_at IS NOT NULL AND finished_at IS NOT NULL",
    )
    .fetch_all(db)
    .await)?;
    let mut buckets = vec![0u64; bounds.len() + 1];
    let mut sum = 0.0;
    for (seconds,) in &rows {
        sum += seconds;
        buckets[bounds.partition_point(|b| b < seconds)] += 1;
    }
    Ok((sum, rows.len() as u64, buckets))
}

/// The job of a dataset's preparation.
pub async fn prepare_job_state(db: &Pool, dataset_id: i64) -> Result<Option<(i64, Status)>, sqlx::Error> {
    on!(db, |db| sqlx::query_as(
        "SELECT id, state FROM jobs WHERE kind = 'prepare_dataset' AND dataset_id = $1 ORDER BY id DESC LIMIT 1",
    )
    .bind(dataset_id)
    .fetch_optional(db)
    .await)
}
