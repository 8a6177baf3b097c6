//! Accounts, methods and browser sessions.

use serde::Serialize;

use super::{Conn, Pool, Tx, now_ms, on};
use crate::model::AccountId;

#[derive(Debug, Clone, PartialEq, Eq, sqlx::FromRow)]
pub struct Account {
    pub id: AccountId,
    pub name: String,
    pub admin: bool,
    /// An admin approved it (`--signup approve`), or it needed no approval:
    /// it may submit to suites with hidden data.
    pub approved: bool,
}

/// The columns of an [`Account`] (accounts `a`).
pub(super) const ACCOUNT_COLUMNS: &str = "a.id, a.name, a.admin, a.approved_at IS NOT NULL AS approved";

/// Names compare case-folded ("Alice" is "alice"): an account name matches
/// `lower(name) = lower($1)`. Names are ASCII (`accounts::check_name`), so
/// both backends fold them alike. Where a database made before names were
/// folded holds both spellings, the exact one is found first.
pub(super) const NAME_MATCHES: &str = "lower(a.name) = lower($1) ORDER BY (a.name = $1) DESC, a.id LIMIT 1";

/// Creates an account, approved or awaiting approval; `None` when the name
/// (case-folded) is taken.
pub async fn insert_account(
    tx: &mut Tx,
    name: &str,
    password_hash: Option<&str>,
    approved: bool,
) -> Result<Option<Account>, sqlx::Error> {
    let now = now_ms();
    // Checked in the insert's transaction (under the writers' lock), so two
    // sign-ups of "Alice" and "alice" cannot both pass.
    let taken: Option<i64> = on!(tx, |tx| sqlx::query_scalar(sqlx::AssertSqlSafe(format!(
        "SELECT a.id FROM accounts a WHERE {NAME_MATCHES}"
    )))
    .bind(name)
    .fetch_optional(&mut *tx)
    .await)?;
    if taken.is_some() {
        return Ok(None);
    }
    let account = on!(tx, |tx| sqlx::query_as(
        "INSERT INTO accounts (name, password_hash, created_at, approved_at) VALUES ($1, $2, $3, $4)
         RETURNING id, name, admin, approved_at IS NOT NULL AS approved",
    )
    .bind(name)
    .bind(password_hash)
    .bind(now)
    .bind(approved.then_some(now))
    .fetch_one(&mut *tx)
    .await)?;
    Ok(Some(account))
}

/// An account by name (case-folded), with its password hash (NULL: it has none).
pub async fn account_by_name(db: &Pool, name: &str) -> Result<Option<(Account, Option<String>)>, sqlx::Error> {
    let row: Option<(i64, String, bool, bool, Option<String>)> = on!(db, |db| sqlx::query_as(sqlx::AssertSqlSafe(
        format!("SELECT {ACCOUNT_COLUMNS}, a.password_hash FROM accounts a WHERE {NAME_MATCHES}")
    ))
    .bind(name)
    .fetch_optional(db)
    .await)?;
    Ok(row.map(|(id, name, admin, approved, hash)| (Account { id: AccountId(id), name, admin, approved }, hash)))
}

/// Accounts waiting for an admin's approval, oldest first: (account, created_at).
pub async fn accounts_awaiting_approval(db: &Pool) -> Result<Vec<(Account, i64)>, sqlx::Error> {
    let rows: Vec<(i64, String, bool, bool, i64)> = on!(db, |db| sqlx::query_as(sqlx::AssertSqlSafe(format!(
        "SELECT {ACCOUNT_COLUMNS}, a.created_at FROM accounts a WHERE a.approved_at IS NULL ORDER BY a.id"
    )))
    .fetch_all(db)
    .await)?;
    Ok(rows
        .into_iter()
        .map(|(id, name, admin, approved, at)| (Account { id: AccountId(id), name, admin, approved }, at))
        .collect())
}

/// Approves an account (case-folded name); false when there is no such account.
pub async fn approve_account(db: &Pool, name: &str) -> Result<bool, sqlx::Error> {
    let Some((account, _)) = account_by_name(db, name).await? else { return Ok(false) };
    on!(db, |db| sqlx::query("UPDATE accounts SET approved_at = COALESCE(approved_at, $1) WHERE id = $2")
        .bind(now_ms())
        .bind(account.id)
        .execute(db)
        .await
        .map(|r| r.rows_affected()))?;
    Ok(true)
}

/// Grants or takes away the admin role; false when there is no such account.
pub async fn set_admin(db: &Pool, name: &str, admin: bool) -> Result<bool, sqlx::Error> {
    let Some((account, _)) = account_by_name(db, name).await? else { return Ok(false) };
    let r = on!(db, |db| sqlx::query("UPDATE accounts SET admin = $1 WHERE id = $2")
        .bind(admin)
        .bind(account.id)
        .execute(db)
        .await
        .map(|r| r.rows_affected()))?;
    Ok(r == 1)
}

/// One of an account's tokens, as its owner sees it (never the token itself).
#[derive(Debug, Clone, sqlx::FromRow, Serialize, utoipa::ToSchema)]
pub struct TokenRow {
    pub id: i64,
    pub label: String,
    pub created_at: i64,
    pub revoked_at: Option<i64>,
}

pub async fn tokens_of_account(db: &Pool, account_id: AccountId) -> Result<Vec<TokenRow>, sqlx::Error> {
    on!(db, |db| sqlx::query_as(
        "SELECT id, label, created_at, revoked_at FROM tokens WHERE account_id = $1 ORDER BY id"
    )
    .bind(account_id)
    .fetch_all(db)
    .await)
}

/// Stores a new token of an account.
pub async fn insert_account_token(db: &Pool, account: &Account, label: &str, hash: &str) -> Result<i64, sqlx::Error> {
    on!(db, |db| sqlx::query_scalar(
        "INSERT INTO tokens (name, hash, account_id, label, created_at) VALUES ($1, $2, $3, $4, $5) RETURNING id",
    )
    .bind(&account.name)
    .bind(hash)
    .bind(account.id)
    .bind(label)
    .bind(now_ms())
    .fetch_one(db)
    .await)
}

#[derive(Debug, Clone, sqlx::FromRow)]
pub struct Method {
    pub id: i64,
    pub account_id: AccountId,
    pub name: String,
    pub created_at: i64,
    /// The owner's account name.
    pub owner: String,
}

pub async fn method(db: &mut Conn, id: i64) -> Result<Option<Method>, sqlx::Error> {
    on!(db, |db| sqlx::query_as(
        "SELECT m.id, m.account_id, m.name, m.created_at, a.name AS owner
         FROM methods m JOIN accounts a ON a.id = m.account_id WHERE m.id = $1",
    )
    .bind(id)
    .fetch_optional(db)
    .await)
}

/// A session to store: its secret's hash, whose it is, the token it was
/// opened with (it ends with that token), the browser's User-Agent.
#[derive(Debug, Clone)]
pub struct NewSession<'a> {
    pub hash: &'a str,
    pub account_id: AccountId,
    pub token_id: Option<i64>,
    pub client: &'a str,
    pub expires_at: i64,
}

/// Stores a session.
pub async fn insert_session(tx: &mut Tx, new: &NewSession<'_>) -> Result<(), sqlx::Error> {
    let now = now_ms();
    // Expired sessions go as new ones come.
    on!(tx, |tx| sqlx::query("DELETE FROM sessions WHERE expires_at < $1")
        .bind(now)
        .execute(&mut *tx)
        .await
        .map(|r| r.rows_affected()))?;
    on!(tx, |tx| sqlx::query(
        "INSERT INTO sessions (hash, account_id, token_id, client, created_at, expires_at)
         VALUES ($1, $2, $3, $4, $5, $6)"
    )
    .bind(new.hash)
    .bind(new.account_id)
    .bind(new.token_id)
    .bind(new.client)
    .bind(now)
    .bind(new.expires_at)
    .execute(&mut *tx)
    .await
    .map(|r| r.rows_affected()))?;
    Ok(())
}

/// The account of a live session: not expired, and opened with a password
/// or with a token that is still live.
pub async fn session_account(db: &Pool, hash: &str) -> Result<Option<Account>, sqlx::Error> {
    on!(db, |db| sqlx::query_as(sqlx::AssertSqlSafe(format!(
        "SELECT {ACCOUNT_COLUMNS} FROM sessions s JOIN accounts a ON a.id = s.account_id
         WHERE s.hash = $1 AND s.expires_at > $2
           AND (s.token_id IS NULL
                OR EXISTS (SELECT 1 FROM tokens t WHERE t.id = s.token_id AND t.revoked_at IS NULL))"
    )))
    .bind(hash)
    .bind(now_ms())
    .fetch_optional(db)
    .await)
}

/// One of an account's live sessions, as /account lists it.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct SessionRow {
    /// The first 16 hex digits of the stored hash: names the session in a
    /// form (neither the secret nor enough to find it by).
    pub key: String,
    pub client: String,
    pub created_at: i64,
    pub expires_at: i64,
    /// The label of the token it was opened with (`None`: a password).
    pub token_label: Option<String>,
    /// Whether it was opened with a token at all.
    pub token_id: Option<i64>,
}

/// The first hex digits of a session's hash that name it in a form.
pub const SESSION_KEY_LEN: usize = 16;

/// An account's live sessions, newest first.
pub async fn sessions_of_account(db: &Pool, account_id: AccountId) -> Result<Vec<SessionRow>, sqlx::Error> {
    on!(db, |db| sqlx::query_as(
        "SELECT substr(s.hash, 1, 16) AS key, s.client, s.created_at, s.expires_at, t.label AS token_label, s.token_id
         FROM sessions s LEFT JOIN tokens t ON t.id = s.token_id
         WHERE s.account_id = $1 AND s.expires_at > $2 AND (s.token_id IS NULL OR t.revoked_at IS NULL)
         ORDER BY s.created_at DESC",
    )
    .bind(account_id)
    .bind(now_ms())
    .fetch_all(db)
    .await)
}

/// Ends one of an account's sessions by its key; false when it has none such.
pub async fn end_session(db: &Pool, account_id: AccountId, key: &str) -> Result<bool, sqlx::Error> {
    if key.len() != SESSION_KEY_LEN || !key.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Ok(false);
    }
    let r = on!(db, |db| sqlx::query("DELETE FROM sessions WHERE account_id = $1 AND substr(hash, 1, 16) = $2")
        .bind(account_id)
        .bind(key.to_ascii_lowercase())
        .execute(db)
        .await
        .map(|r| r.rows_affected()))?;
    Ok(r > 0)
}

pub async fn delete_session(db: &Pool, hash: &str) -> Result<(), sqlx::Error> {
    on!(db, |db| sqlx::query("DELETE FROM sessions WHERE hash = $1")
        .bind(hash)
        .execute(db)
        .await
        .map(|r| r.rows_affected()))
    .map(drop)
}
