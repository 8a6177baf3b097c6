//! API tokens and who holds them.

use super::{Account, NAME_MATCHES, Pool, Tx, now_ms, on};
use crate::model::AccountId;

/// Stores a token for the account `name`, creating the account when it does not exist.
pub async fn insert_token(tx: &mut Tx, name: &str, hash: &str) -> Result<i64, sqlx::Error> {
    let now = now_ms();
    // The account of that name, case-folded, or a new one (approved: the host made it).
    let found: Option<i64> = on!(tx, |tx| sqlx::query_scalar(sqlx::AssertSqlSafe(format!(
        "SELECT a.id FROM accounts a WHERE {NAME_MATCHES}"
    )))
    .bind(name)
    .fetch_optional(&mut *tx)
    .await)?;
    let account_id: AccountId = match found {
        Some(id) => AccountId(id),
        None => on!(tx, |tx| sqlx::query_scalar(
            "INSERT INTO accounts (name, created_at, approved_at) VALUES ($1, $2, $2) RETURNING id",
        )
        .bind(name)
        .bind(now)
        .fetch_one(&mut *tx)
        .await)?,
    };
    let id = on!(tx, |tx| sqlx::query_scalar(
        "INSERT INTO tokens (name, hash, account_id, created_at) VALUES ($1, $2, $3, $4) RETURNING id"
    )
    .bind(name)
    .bind(hash)
    .bind(account_id)
    .bind(now)
    .fetch_one(&mut *tx)
    .await)?;
    Ok(id)
}

/// Who holds a live token.
#[derive(Debug, Clone, PartialEq, Eq, sqlx::FromRow)]
pub struct Caller {
    /// `None` for a signed-in browser (no token).
    pub token_id: Option<i64>,
    pub account_id: AccountId,
    pub account: String,
    pub admin: bool,
    /// See [`Account::approved`].
    pub approved: bool,
}

impl Caller {
    /// A signed-in browser's account, submitting without a token.
    pub fn of_session(account: &Account) -> Self {
        Caller {
            token_id: None,
            account_id: account.id,
            account: account.name.clone(),
            admin: account.admin,
            approved: account.approved,
        }
    }

    pub fn account(&self) -> Account {
        Account { id: self.account_id, name: self.account.clone(), admin: self.admin, approved: self.approved }
    }
}

/// The holder of the live token with this hash.
pub async fn token_by_hash(db: &Pool, hash: &str) -> Result<Option<Caller>, sqlx::Error> {
    on!(db, |db| sqlx::query_as(
        "SELECT t.id AS token_id, a.id AS account_id, a.name AS account, a.admin,
                a.approved_at IS NOT NULL AS approved
         FROM tokens t JOIN accounts a ON a.id = t.account_id WHERE t.hash = $1 AND t.revoked_at IS NULL",
    )
    .bind(hash)
    .fetch_optional(db)
    .await)
}

/// Revokes one of an account's live tokens, and ends the sessions opened
/// with it; false when it has no such live token.
pub async fn revoke_token(tx: &mut Tx, account_id: AccountId, token_id: i64) -> Result<bool, sqlx::Error> {
    let r = on!(tx, |tx| sqlx::query(
        "UPDATE tokens SET revoked_at = $1 WHERE id = $2 AND account_id = $3 AND revoked_at IS NULL"
    )
    .bind(now_ms())
    .bind(token_id)
    .bind(account_id)
    .execute(&mut *tx)
    .await
    .map(|r| r.rows_affected()))?;
    if r != 1 {
        return Ok(false);
    }
    on!(tx, |tx| sqlx::query("DELETE FROM sessions WHERE token_id = $1")
        .bind(token_id)
        .execute(&mut *tx)
        .await
        .map(|r| r.rows_affected()))?;
    Ok(true)
}
