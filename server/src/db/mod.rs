//! The database: SQLite (WAL, foreign keys, busy timeout) or PostgreSQL
//! through sqlx, migrated at start (`backend`). Free functions over a pool or
//! a connection, one per question, each query written once for both
//! backends; rows are plain structs, separate from the views.

mod backend;
pub mod queue;

// One file per area; callers name them all as `db::...`.
mod accounts;
mod challenges;
mod code_runs;
mod datasets;
mod evaluations;
mod submissions;
mod suites;
mod tokens;
mod traces;

pub use accounts::*;
pub use challenges::*;
pub use code_runs::*;
pub use datasets::*;
pub use evaluations::*;
pub use submissions::*;
pub use suites::*;
pub use tokens::*;
pub use traces::*;

pub(crate) use backend::on;
pub use backend::{Backend, Conn, Location, MIGRATOR, POSTGRES_MIGRATOR, Pool, Tx, commits, open};

/// A transaction that writes (see [`Pool::write_tx`]).
pub async fn write_tx(db: &Pool) -> Result<Tx, sqlx::Error> {
    db.write_tx().await
}

/// [`Pool::rerunnable_tx`]: a write that a job run again would make again.
pub async fn rerunnable_tx(db: &Pool) -> Result<Tx, sqlx::Error> {
    db.rerunnable_tx().await
}

/// How many migrations the database has applied successfully.
pub async fn applied_migrations(db: &Pool) -> Result<i64, sqlx::Error> {
    on!(db, |db| sqlx::query_scalar("SELECT count(*) FROM _sqlx_migrations WHERE success").fetch_one(db).await)
}

/// The database's revision: it moves with every change to what a leaderboard shows.
pub async fn revision(db: &Pool) -> Result<i64, sqlx::Error> {
    on!(db, |db| sqlx::query_scalar("SELECT n FROM revision WHERE id = 1").fetch_one(db).await)
}

/// Copies the SQLite database to `file` as of one moment (`VACUUM INTO`
/// reads it in one transaction), while other connections and processes write.
pub async fn vacuum_into(db: &Pool, file: &std::path::Path) -> Result<(), sqlx::Error> {
    let Some(pool) = db.as_sqlite() else {
        return Err(sqlx::Error::Protocol("VACUUM INTO copies a SQLite database only".into()));
    };
    let path = file.to_str().ok_or_else(|| sqlx::Error::Protocol(format!("{}: not UTF-8", file.display())))?;
    // A string literal: SQLite's VACUUM INTO takes an expression, quoted here.
    let sql = format!("VACUUM INTO '{}'", path.replace('\'', "''"));
    sqlx::query(sqlx::AssertSqlSafe(sql)).execute(pool).await.map(drop)
}

/// Now, in Unix milliseconds (the schema's unit of time).
pub fn now_ms() -> i64 {
    let d = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
    i64::try_from(d.as_millis()).unwrap_or(i64::MAX)
}
