//! An owner publishes a submission (shown to everybody once scored),
//! withdraws it (private again), or deletes a private one; and sees their
//! own submissions with what is left of each suite's quota.

use crate::db::{self, Pool};
use crate::model::{AccountId, Submission};

/// Publishes (`publish`) or withdraws submission `id` of `owner`, and returns
/// it as it is now; `None` when `owner` has no submission `id` (anybody
/// else's, private or public, is not theirs to publish; nor is a baseline).
pub async fn set(pool: &Pool, owner: AccountId, id: i64, publish: bool) -> Result<Option<Submission>, sqlx::Error> {
    let mut conn = pool.acquire().await?;
    let Some(s) = db::submission(&mut conn, id).await?.filter(|s| s.owner_id == Some(owner)) else {
        return Ok(None);
    };
    drop(conn);
    // Publishing again keeps the first publication time.
    let at = if publish { Some(s.published_at.unwrap_or_else(db::now_ms)) } else { None };
    let mut tx = db::write_tx(pool).await?;
    db::set_published(&mut tx, id, at).await?;
    tx.commit().await?;
    tracing::info!(submission = id, publish, "publication changed by its owner");
    let mut conn = pool.acquire().await?;
    db::submission(&mut conn, id).await
}

/// Why a submission was not deleted.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NotDeleted {
    /// `owner` has no submission of that id (anybody else's is not theirs to delete).
    NotYours,
    /// Published: withdraw it first (deleting a published row would change
    /// boards others have seen without a trace).
    Published,
    /// Still queued or being scored: delete it once it is done.
    Unfinished,
    /// A challenge entry: a participant's one submission stays.
    ChallengeEntry,
}

/// Deletes a private, finished submission of `owner`'s, with its files,
/// scores and traces; the quota place it took stays taken until it leaves
/// the window. Returns the deleted submission.
pub async fn delete(pool: &Pool, owner: AccountId, id: i64) -> Result<Result<Submission, NotDeleted>, sqlx::Error> {
    let mut tx = db::write_tx(pool).await?;
    let Some(s) = db::submission(&mut tx, id).await?.filter(|s| s.owner_id == Some(owner)) else {
        return Ok(Err(NotDeleted::NotYours));
    };
    let suite = db::suite_by_id(&mut tx, s.suite_id).await?;
    let refused = if s.published_at.is_some() {
        Some(NotDeleted::Published)
    } else if !s.status.finished() {
        Some(NotDeleted::Unfinished)
    } else if suite.kind == crate::model::SuiteKind::Challenge {
        Some(NotDeleted::ChallengeEntry)
    } else {
        None
    };
    if let Some(r) = refused {
        return Ok(Err(r));
    }
    db::delete_submission(&mut tx, &s).await?;
    tx.commit().await?;
    tracing::info!(submission = id, account = owner.0, "submission deleted by its owner");
    Ok(Ok(s))
}

/// An account's own submissions and quotas.
#[derive(Debug)]
pub struct Own {
    /// Newest first.
    pub submissions: Vec<Submission>,
    /// The slug of each submission's suite, by suite id.
    pub suite_slugs: std::collections::HashMap<i64, String>,
    /// Every suite with a quota for the account, in suite order.
    pub quotas: Vec<SuiteQuota>,
}

/// One suite's quota, as the account has used it now.
#[derive(Debug, Clone)]
pub struct SuiteQuota {
    pub suite: String,
    pub quota: db::Quota,
    pub used: db::QuotaUse,
}

/// `account`'s submissions, and each quota's places left (`db::quota_used`,
/// the count the upload checks).
pub async fn own(pool: &Pool, account: AccountId) -> Result<Own, sqlx::Error> {
    let suites = db::suites(pool).await?;
    let mut conn = pool.acquire().await?;
    let submissions = db::submissions_of_account(&mut conn, account).await?;
    let now = db::now_ms();
    let mut quotas = Vec::new();
    for suite in &suites {
        let datasets = db::datasets_of_suite(&mut conn, suite.id).await?;
        if let Some(quota) = super::intake::quota_of(suite, &datasets) {
            let used = db::quota_used(&mut conn, account, suite.id, quota, now).await?;
            quotas.push(SuiteQuota { suite: suite.slug.clone(), quota, used });
        }
    }
    let suite_slugs = suites.into_iter().map(|s| (s.id, s.slug)).collect();
    Ok(Own { submissions, suite_slugs, quotas })
}
