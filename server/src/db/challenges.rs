//! Challenge suites: their rules and participants' instance sets.

use super::{Conn, now_ms, on};
use crate::model::AccountId;

/// A challenge suite's settings, as stored.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct ChallengeRow {
    /// The generator's settings (JSON).
    pub generator: String,
    pub instances: i64,
    pub deadline_hours: f64,
}

pub async fn insert_challenge(
    db: &mut Conn,
    suite_id: i64,
    generator: &str,
    instances: i64,
    deadline_hours: f64,
) -> Result<(), sqlx::Error> {
    on!(db, |db| sqlx::query(
        "INSERT INTO challenges (suite_id, generator, instances, deadline_hours) VALUES ($1, $2, $3, $4)"
    )
    .bind(suite_id)
    .bind(generator)
    .bind(instances)
    .bind(deadline_hours)
    .execute(db)
    .await
    .map(|r| r.rows_affected()))
    .map(drop)
}

pub async fn challenge(db: &mut Conn, suite_id: i64) -> Result<Option<ChallengeRow>, sqlx::Error> {
    on!(db, |db| sqlx::query_as("SELECT generator, instances, deadline_hours FROM challenges WHERE suite_id = $1")
        .bind(suite_id)
        .fetch_optional(db)
        .await)
}

/// A participant's instance set, as stored.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct ChallengeSetRow {
    pub id: i64,
    pub suite_id: i64,
    pub account_id: AccountId,
    pub requested_at: i64,
    /// `None` while a worker draws it.
    pub issued_at: Option<i64>,
    pub deadline_at: Option<i64>,
    pub error: Option<String>,
}

pub async fn challenge_set(
    db: &mut Conn,
    suite_id: i64,
    account_id: AccountId,
) -> Result<Option<ChallengeSetRow>, sqlx::Error> {
    on!(db, |db| sqlx::query_as("SELECT * FROM challenge_sets WHERE suite_id = $1 AND account_id = $2")
        .bind(suite_id)
        .bind(account_id)
        .fetch_optional(db)
        .await)
}

pub async fn challenge_set_by_id(db: &mut Conn, id: i64) -> Result<Option<ChallengeSetRow>, sqlx::Error> {
    on!(db, |db| sqlx::query_as("SELECT * FROM challenge_sets WHERE id = $1").bind(id).fetch_optional(db).await)
}

/// Records that a participant asks for their set; `None` when they have asked already.
pub async fn request_challenge_set(
    db: &mut Conn,
    suite_id: i64,
    account_id: AccountId,
) -> Result<Option<i64>, sqlx::Error> {
    on!(db, |db| sqlx::query_scalar(
        "INSERT INTO challenge_sets (suite_id, account_id, requested_at) VALUES ($1, $2, $3)
         ON CONFLICT (suite_id, account_id) DO NOTHING RETURNING id"
    )
    .bind(suite_id)
    .bind(account_id)
    .bind(now_ms())
    .fetch_optional(db)
    .await)
}

/// A set drawn: its clock starts (`issued_at`), or why it could not be (`error`).
pub async fn finish_challenge_set(
    db: &mut Conn,
    id: i64,
    issued_at: Option<i64>,
    deadline_at: Option<i64>,
    error: Option<&str>,
) -> Result<(), sqlx::Error> {
    on!(db, |db| sqlx::query("UPDATE challenge_sets SET issued_at = $1, deadline_at = $2, error = $3 WHERE id = $4")
        .bind(issued_at)
        .bind(deadline_at)
        .bind(error)
        .bind(id)
        .execute(db)
        .await
        .map(drop))
}
