//! Suites: their rows, quotas, and the rules of what they take.

use serde::Serialize;

use super::{Conn, Pool, Tx, now_ms, on};
use crate::model::{Accepts, Kind, SuiteKind};

#[derive(Debug, Clone, sqlx::FromRow, Serialize)]
pub struct Suite {
    pub id: i64,
    pub slug: String,
    pub name: String,
    pub description: String,
    pub kind: SuiteKind,
    pub solved_epsilon: f64,
    /// "solved" on an outlier dataset: MSE_xy within this many m^2 of the clean optimum.
    pub outlier_epsilon: f64,
    pub created_at: i64,
    /// At most this many submissions per account per `quota_hours` when the
    /// suite has hidden truth (0: unlimited).
    pub quota_count: i64,
    pub quota_hours: f64,
    /// What it takes: posteriors, WASI modules, or both.
    pub accepts: Accepts,
    /// Its problems are served to nobody: modules read them in the sandbox.
    pub problems_hidden: bool,
    /// The plan of the datasets a worker generates for it in the background
    /// (JSON, `app::planned::Plan`); `None`: its datasets are what it has.
    pub generator: Option<String>,
    /// Its datasets are fed to modules a step at a time (ONLINE.md), each step
    /// timed by the server; it takes modules only.
    pub online: bool,
}

impl Suite {
    pub fn takes_files(&self) -> bool {
        self.accepts.takes(Kind::Files)
    }

    pub fn takes_code(&self) -> bool {
        self.accepts.takes(Kind::Code)
    }
}

/// A new suite, as the generators or the import command describe it.
#[derive(Debug, Clone)]
pub struct NewSuite<'a> {
    pub slug: &'a str,
    pub name: &'a str,
    pub description: &'a str,
    pub kind: SuiteKind,
}

pub async fn insert_suite(db: &mut Conn, s: &NewSuite<'_>) -> Result<i64, sqlx::Error> {
    on!(db, |db| sqlx::query_scalar(
        "INSERT INTO suites (slug, name, description, kind, created_at) VALUES ($1, $2, $3, $4, $5) RETURNING id",
    )
    .bind(s.slug)
    .bind(s.name)
    .bind(s.description)
    .bind(s.kind)
    .bind(now_ms())
    .fetch_one(db)
    .await)
}

pub async fn suites(db: &Pool) -> Result<Vec<Suite>, sqlx::Error> {
    on!(db, |db| sqlx::query_as("SELECT * FROM suites ORDER BY id").fetch_all(db).await)
}

pub async fn suite_count_in(db: &mut Conn) -> Result<i64, sqlx::Error> {
    on!(db, |db| sqlx::query_scalar("SELECT count(*) FROM suites").fetch_one(db).await)
}

pub async fn suite_count(db: &Pool) -> Result<i64, sqlx::Error> {
    on!(db, |db| sqlx::query_scalar("SELECT count(*) FROM suites").fetch_one(db).await)
}

pub async fn suite_by_slug(db: &mut Conn, slug: &str) -> Result<Option<Suite>, sqlx::Error> {
    on!(db, |db| sqlx::query_as("SELECT * FROM suites WHERE slug = $1").bind(slug).fetch_optional(db).await)
}

/// Sets a suite's submission quota; false when there is no such suite.
pub async fn set_quota(tx: &mut Tx, slug: &str, count: i64, hours: f64) -> Result<bool, sqlx::Error> {
    // Through the writers' lock: on PostgreSQL every writer to a table the
    // revision counts takes it first, so none waits on another in reverse order.
    let r = on!(tx, |tx| sqlx::query("UPDATE suites SET quota_count = $1, quota_hours = $2 WHERE slug = $3")
        .bind(count)
        .bind(hours)
        .bind(slug)
        .execute(tx)
        .await
        .map(|r| r.rows_affected()))?;
    Ok(r == 1)
}

/// Stores a suite's plan (`Suite::generator`).
pub async fn set_suite_generator(db: &mut Conn, suite_id: i64, generator: &str) -> Result<(), sqlx::Error> {
    on!(db, |db| sqlx::query("UPDATE suites SET generator = $1 WHERE id = $2")
        .bind(generator)
        .bind(suite_id)
        .execute(db)
        .await
        .map(|_| ()))
}

pub async fn suite_by_id(db: &mut Conn, id: i64) -> Result<Suite, sqlx::Error> {
    on!(db, |db| sqlx::query_as("SELECT * FROM suites WHERE id = $1").bind(id).fetch_one(db).await)
}
