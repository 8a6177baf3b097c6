//! An owner publishes a submission (shown to everybody once scored), or
//! withdraws it (private again).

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
