//! Submissions (the row is `model::Submission`): intake, quotas, publication, listings.

use super::{Conn, Tx, now_ms, on, queue};
use crate::model::{AccountId, Kind, Status, Submission};

/// A submission with its owner's account and name.
pub(super) const SELECT_SUBMISSION: &str = "SELECT s.*, m.account_id AS owner_id, a.name AS owner FROM submissions s
     LEFT JOIN methods m ON m.id = s.method_id LEFT JOIN accounts a ON a.id = m.account_id";

/// A researcher's submission, validated, with its files.
#[derive(Debug, Clone)]
pub struct NewSubmission {
    pub suite_id: i64,
    /// 'files' or 'code' (then `files` holds the module and `posteriors` is empty).
    pub kind: Kind,
    pub token_id: Option<i64>,
    pub account_id: AccountId,
    pub method: String,
    pub bibtex: Option<String>,
    pub anonymous: bool,
    /// Published as soon as it is scored.
    pub publish: bool,
    /// Declared: one parameter set for every dataset (only such submissions are ranked).
    pub same_parameters: bool,
    /// The account's quota on this suite, when one applies.
    pub quota: Option<Quota>,
    /// A challenge participant's deadline (Unix ms): the upload is refused
    /// after it (checked again here, since the upload's checks take time),
    /// and when the account has a submission on the suite that did not fail
    /// on the server (one per participant).
    pub challenge_deadline: Option<i64>,
    pub description: String,
    pub paper_url: Option<String>,
    pub code_url: Option<String>,
    pub hardware: Option<String>,
    pub parameters: Option<String>,
    pub reference_seconds: Option<f64>,
    /// The reference seconds per dataset slug, as JSON (`meta.reference_timings`).
    pub reference_timings: Option<String>,
    /// The sha256 of what was uploaded (`model::content_sha256`).
    pub content_sha256: String,
    /// Stored even when the account already has a submission of the same
    /// content on the suite (`meta.allow_duplicate`: a re-run on purpose).
    pub allow_duplicate: bool,
    /// What the upload's checks noticed, as a JSON array (`None`: nothing).
    pub notices: Option<String>,
    pub meta: String,
    /// (dataset id, posterior bytes, reported seconds)
    pub posteriors: Vec<(i64, Vec<u8>, Option<f64>)>,
    /// Other archive files (path, bytes).
    pub files: Vec<(String, Vec<u8>)>,
}

/// At most `count` submissions per account in any `window_ms`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quota {
    pub count: i64,
    pub window_ms: i64,
}

/// What became of a submission to store.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Inserted {
    Stored(i64),
    /// The account's quota is used up until `next_at` (Unix ms).
    OverQuota {
        next_at: i64,
    },
    /// A challenge takes one submission per account: this one, already stored.
    AlreadyEntered {
        submission_id: i64,
    },
    /// The challenge participant's deadline passed.
    Closed,
    /// The account's submission `submission_id` on the suite uploaded the same bytes.
    Duplicate {
        submission_id: i64,
    },
}

/// Stores a submission, its files and its scoring job in one transaction,
/// unless the account's quota is used up (or, on a challenge, its one entry
/// is made, or the account already has a submission of the same content on
/// the suite and did not allow a duplicate). The count and the insert share the
/// transaction (BEGIN IMMEDIATE), so two uploads at once cannot both take
/// the last place. Submissions that failed on the server's side (status
/// 'failed': every upload was checked before it was accepted) do not count.
pub async fn insert_submission(tx: &mut Tx, s: &NewSubmission) -> Result<Inserted, sqlx::Error> {
    let now = now_ms();
    if let Some(q) = s.quota.filter(|q| q.count > 0) {
        let used = quota_used(tx, s.account_id, s.suite_id, q, now).await?;
        if let Some(next_at) = used.next_at {
            return Ok(Inserted::OverQuota { next_at });
        }
    }
    if s.challenge_deadline.is_some_and(|d| now > d) {
        return Ok(Inserted::Closed);
    }
    if s.challenge_deadline.is_some() {
        let entered: Option<i64> = on!(tx, |tx| sqlx::query_scalar(
            "SELECT s.id FROM submissions s JOIN methods m ON m.id = s.method_id
             WHERE m.account_id = $1 AND s.suite_id = $2 AND s.status != 'failed' ORDER BY s.id LIMIT 1",
        )
        .bind(s.account_id)
        .bind(s.suite_id)
        .fetch_optional(&mut *tx)
        .await)?;
        if let Some(submission_id) = entered {
            return Ok(Inserted::AlreadyEntered { submission_id });
        }
    }
    // After the challenge's checks, whose refusal says more.
    if !s.allow_duplicate {
        let same: Option<i64> = on!(tx, |tx| sqlx::query_scalar(
            "SELECT s.id FROM submissions s JOIN methods m ON m.id = s.method_id
             WHERE m.account_id = $1 AND s.suite_id = $2 AND s.content_sha256 = $3 AND s.status != 'failed'
             ORDER BY s.id LIMIT 1",
        )
        .bind(s.account_id)
        .bind(s.suite_id)
        .bind(&s.content_sha256)
        .fetch_optional(&mut *tx)
        .await)?;
        if let Some(submission_id) = same {
            return Ok(Inserted::Duplicate { submission_id });
        }
    }
    // The method, created on its first submission (the no-op update makes RETURNING see an existing row).
    let method_id: i64 = on!(tx, |tx| sqlx::query_scalar(
        "INSERT INTO methods (account_id, name, created_at) VALUES ($1, $2, $3)
         ON CONFLICT (account_id, name) DO UPDATE SET name = excluded.name RETURNING id",
    )
    .bind(s.account_id)
    .bind(&s.method)
    .bind(now)
    .fetch_one(&mut *tx)
    .await)?;
    let id: i64 = on!(tx, |tx| sqlx::query_scalar(
        "INSERT INTO submissions (suite_id, token_id, method, method_id, bibtex, anonymous, published_at,
             same_parameters, description, paper_url, code_url, hardware, parameters, reference_seconds, meta,
             status, created_at, kind, reference_timings, content_sha256, notices)
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15, 'queued', $16, $17, $18, $19, $20)
         RETURNING id",
    )
    .bind(s.suite_id)
    .bind(s.token_id)
    .bind(&s.method)
    .bind(method_id)
    .bind(&s.bibtex)
    .bind(s.anonymous)
    .bind(s.publish.then_some(now))
    .bind(s.same_parameters)
    .bind(&s.description)
    .bind(&s.paper_url)
    .bind(&s.code_url)
    .bind(&s.hardware)
    .bind(&s.parameters)
    .bind(s.reference_seconds)
    .bind(&s.meta)
    .bind(now)
    .bind(s.kind)
    .bind(&s.reference_timings)
    .bind(&s.content_sha256)
    .bind(&s.notices)
    .fetch_one(&mut *tx)
    .await)?;
    for (dataset_id, content, seconds) in &s.posteriors {
        on!(tx, |tx| sqlx::query(
            "INSERT INTO posteriors (submission_id, dataset_id, content, reported_seconds) VALUES ($1, $2, $3, $4)",
        )
        .bind(id)
        .bind(dataset_id)
        .bind(content)
        .bind(seconds)
        .execute(&mut *tx)
        .await
        .map(|r| r.rows_affected()))?;
    }
    for (path, content) in &s.files {
        on!(tx, |tx| sqlx::query("INSERT INTO submission_files (submission_id, path, content) VALUES ($1, $2, $3)")
            .bind(id)
            .bind(path)
            .bind(content)
            .execute(&mut *tx)
            .await
            .map(|r| r.rows_affected()))?;
    }
    queue::enqueue(tx, queue::JobKind::ScoreSubmission(id)).await?;
    Ok(Inserted::Stored(id))
}

/// An account's use of a suite's quota, now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QuotaUse {
    /// Places taken in the window: submissions that did not fail on the
    /// server's side, and the places of deleted ones.
    pub used: i64,
    /// When the next place frees (Unix ms), when none is left.
    pub next_at: Option<i64>,
}

/// How much of quota `q` the account has used on the suite at `now`: the one
/// count that the upload checks and /account shows. Works on a transaction
/// (the upload's) or a connection.
pub async fn quota_used(
    db: &mut Conn,
    account_id: AccountId,
    suite_id: i64,
    q: Quota,
    now: i64,
) -> Result<QuotaUse, sqlx::Error> {
    let recent: Vec<i64> = on!(db, |db| sqlx::query_scalar(
        "SELECT created_at FROM (
             SELECT s.created_at FROM submissions s JOIN methods m ON m.id = s.method_id
             WHERE m.account_id = $1 AND s.suite_id = $2 AND s.created_at > $3 AND s.status != 'failed'
             UNION ALL
             SELECT created_at FROM spent_quota WHERE account_id = $1 AND suite_id = $2 AND created_at > $3
         ) AS taken ORDER BY created_at DESC",
    )
    .bind(account_id)
    .bind(suite_id)
    .bind(now - q.window_ms)
    .fetch_all(db)
    .await)?;
    let used = recent.len() as i64;
    // The place frees up when the count-th newest leaves the window.
    let next_at = (q.count > 0 && used >= q.count).then(|| recent[q.count as usize - 1] + q.window_ms);
    Ok(QuotaUse { used, next_at })
}

/// Deletes a submission and everything of it (its posteriors, files,
/// scores, traces and jobs go with it), keeping the quota place it took.
pub async fn delete_submission(tx: &mut Tx, s: &Submission) -> Result<(), sqlx::Error> {
    if let Some(owner) = s.owner_id
        && s.status != Status::Failed
    {
        on!(tx, |tx| sqlx::query("INSERT INTO spent_quota (account_id, suite_id, created_at) VALUES ($1, $2, $3)")
            .bind(owner)
            .bind(s.suite_id)
            .bind(s.created_at)
            .execute(&mut *tx)
            .await
            .map(|r| r.rows_affected()))?;
    }
    on!(tx, |tx| sqlx::query("DELETE FROM submissions WHERE id = $1")
        .bind(s.id)
        .execute(&mut *tx)
        .await
        .map(|r| r.rows_affected()))?;
    Ok(())
}

/// Every submission of an account, newest first.
pub async fn submissions_of_account(db: &mut Conn, account: AccountId) -> Result<Vec<Submission>, sqlx::Error> {
    on!(db, |db| sqlx::query_as(sqlx::AssertSqlSafe(format!(
        "{SELECT_SUBMISSION} WHERE m.account_id = $1 ORDER BY s.id DESC"
    )))
    .bind(account)
    .fetch_all(db)
    .await)
}

pub async fn submission(db: &mut Conn, id: i64) -> Result<Option<Submission>, sqlx::Error> {
    on!(db, |db| sqlx::query_as(sqlx::AssertSqlSafe(format!("{SELECT_SUBMISSION} WHERE s.id = $1")))
        .bind(id)
        .fetch_optional(db)
        .await)
}

/// A submission's kind (posteriors or a module), `None` when it does not exist.
pub async fn submission_kind(db: &mut Conn, id: i64) -> Result<Option<Kind>, sqlx::Error> {
    on!(db, |db| sqlx::query_scalar("SELECT kind FROM submissions WHERE id = $1").bind(id).fetch_optional(db).await)
}

/// Publishes a submission (`Some(now)`) or makes it private again (`None`).
pub async fn set_published(tx: &mut Tx, id: i64, published_at: Option<i64>) -> Result<(), sqlx::Error> {
    // Through the writers' lock: on PostgreSQL every writer to a table the
    // revision counts takes it first, so none waits on another in reverse order.
    on!(tx, |tx| sqlx::query("UPDATE submissions SET published_at = $1 WHERE id = $2 AND baseline IS NULL")
        .bind(published_at)
        .bind(id)
        .execute(tx)
        .await
        .map(|r| r.rows_affected()))?;
    Ok(())
}

/// The suite's row for a baseline (`key` as stored, `method` as shown),
/// created on first use (in the caller's write transaction, so two
/// preparations cannot both create it).
pub async fn baseline_submission(db: &mut Conn, suite_id: i64, key: &str, method: &str) -> Result<i64, sqlx::Error> {
    let existing: Option<i64> =
        on!(db, |db| sqlx::query_scalar("SELECT id FROM submissions WHERE suite_id = $1 AND baseline = $2")
            .bind(suite_id)
            .bind(key)
            .fetch_optional(&mut *db)
            .await)?;
    if let Some(id) = existing {
        return Ok(id);
    }
    let now = now_ms();
    on!(db, |db| sqlx::query_scalar(
        "INSERT INTO submissions (suite_id, method, baseline, description, meta, status, created_at, finished_at)
         VALUES ($1, $2, $3, 'Computed by the server with its reference solver.', '{}', 'done', $4, $5) RETURNING id",
    )
    .bind(suite_id)
    .bind(method)
    .bind(key)
    .bind(now)
    .bind(now)
    .fetch_one(db)
    .await)
}

pub async fn set_submission_status(
    db: &mut Conn,
    id: i64,
    status: Status,
    error: Option<&str>,
) -> Result<(), sqlx::Error> {
    let finished = status.finished().then(now_ms);
    on!(db, |db| sqlx::query("UPDATE submissions SET status = $1, error = $2, finished_at = $3 WHERE id = $4")
        .bind(status)
        .bind(error)
        .bind(finished)
        .bind(id)
        .execute(db)
        .await
        .map(|r| r.rows_affected()))
    .map(drop)
}

/// Submissions of a suite that `viewer` sees on the leaderboard: done, and
/// visible to them (`Submission::visible_to`); the baselines too.
pub async fn ranked_submissions(
    db: &mut Conn,
    suite_id: i64,
    viewer: Option<AccountId>,
) -> Result<Vec<Submission>, sqlx::Error> {
    let all: Vec<Submission> = on!(db, |db| sqlx::query_as(sqlx::AssertSqlSafe(format!(
        "{SELECT_SUBMISSION} WHERE s.suite_id = $1 AND s.status = 'done' ORDER BY s.id"
    )))
    .bind(suite_id)
    .fetch_all(db)
    .await)?;
    Ok(all.into_iter().filter(|s| s.visible_to(viewer)).collect())
}

/// The newest researchers' submissions of every suite (the admin page).
pub async fn recent_submissions(db: &mut Conn, limit: i64) -> Result<Vec<Submission>, sqlx::Error> {
    on!(db, |db| sqlx::query_as(sqlx::AssertSqlSafe(format!(
        "{SELECT_SUBMISSION} WHERE s.baseline IS NULL ORDER BY s.id DESC LIMIT $1"
    )))
    .bind(limit)
    .fetch_all(db)
    .await)
}

/// Every submission of a method, newest first (the caller filters by visibility).
pub async fn submissions_of_method(db: &mut Conn, method_id: i64) -> Result<Vec<Submission>, sqlx::Error> {
    on!(db, |db| sqlx::query_as(sqlx::AssertSqlSafe(format!(
        "{SELECT_SUBMISSION} WHERE s.method_id = $1 ORDER BY s.id DESC"
    )))
    .bind(method_id)
    .fetch_all(db)
    .await)
}
