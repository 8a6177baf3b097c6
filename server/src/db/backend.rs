//! The two databases behind one set of queries: SQLite, embedded under the
//! data dir (the default: one machine), and PostgreSQL (one database that
//! worker processes on many machines share).
//!
//! Every query is written once, in SQL that both understand (`$1`
//! parameters, `TRUE`/`FALSE`, `ON CONFLICT`, `RETURNING`), and run on
//! whichever backend the pool holds through [`on!`]: the macro repeats the
//! body once per backend, so each runs on sqlx's native driver with its own
//! types (a SQLite INTEGER 0/1 and a PostgreSQL BOOLEAN both decode as bool).

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use sqlx::pool::PoolConnection;
use sqlx::postgres::{PgConnectOptions, PgPoolOptions};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{PgConnection, PgPool, Postgres, Sqlite, SqliteConnection, SqlitePool, Transaction};

/// The migrations of `migrations/` (SQLite), run at every start.
pub static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../migrations");

/// The same schema for PostgreSQL (`migrations/postgres/`), version for version.
pub static POSTGRES_MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../migrations/postgres");

/// Where the database is: what `--database-url` / `DATABASE_URL` names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Location {
    /// A SQLite file (created when missing).
    Sqlite(std::path::PathBuf),
    /// A PostgreSQL server's database, as a `postgres://` URL.
    Postgres(String),
}

impl Location {
    /// Reads a database URL: `sqlite://PATH` (or `sqlite:PATH`), or
    /// `postgres://...` / `postgresql://...`.
    pub fn parse(url: &str) -> Result<Location, String> {
        if url.starts_with("postgres://") || url.starts_with("postgresql://") {
            return Ok(Location::Postgres(url.to_owned()));
        }
        let path = url.strip_prefix("sqlite://").or_else(|| url.strip_prefix("sqlite:"));
        match path {
            Some(p) if !p.is_empty() && !p.contains('?') => Ok(Location::Sqlite(p.into())),
            Some(_) => Err(format!("{url:?}: expected sqlite://PATH, a file path without options")),
            None => Err(format!("{url:?}: expected sqlite://PATH or postgres://USER:PASSWORD@HOST:PORT/DATABASE")),
        }
    }

    /// The location without a password, for logs and messages.
    pub fn redacted(&self) -> String {
        match self {
            Location::Sqlite(p) => format!("sqlite://{}", p.display()),
            Location::Postgres(url) => match (url.find("://"), url.rfind('@')) {
                (Some(scheme), Some(at)) if at > scheme => {
                    let user = &url[scheme + 3..at];
                    let user = user.split(':').next().unwrap_or_default();
                    format!("{}{user}@{}", &url[..scheme + 3], &url[at + 1..])
                }
                _ => url.clone(),
            },
        }
    }
}

/// A pool of connections to one of the backends. SQLite's comes with this
/// process's [`WriteGate`] and a pool of one connection of its own for the
/// writes [`Pool::rerunnable_tx`] makes.
#[derive(Debug, Clone)]
pub enum Pool {
    Sqlite(SqlitePool, WriteGate, SqlitePool),
    Postgres(PgPool),
}

/// The turn of this process's SQLite writers: a write transaction waits here, in order, before it asks SQLite for the write
/// lock. SQLite's own wait for a locked database polls: it sleeps 1, 2, 5,
/// 10 ms and more between tries, however soon the lock is free, which under
/// a few concurrent uploads was most of a submission's time from upload to
/// scored (BENCHMARKS.md section 15). Other processes on the same file still
/// meet at SQLite's lock, with its busy timeout.
pub type WriteGate = std::sync::Arc<tokio::sync::Mutex<()>>;

/// How long a SQLite writer waits for the lock: SQLite's busy timeout, and
/// the same bound on the wait at the [`WriteGate`] (a writer that waited
/// this long fails, as SQLite's "database is locked" would, and never hangs).
const WRITE_WAIT: Duration = Duration::from_secs(30);

/// This process's turn to write to SQLite, within [`WRITE_WAIT`].
async fn turn(gate: &WriteGate) -> Result<tokio::sync::OwnedMutexGuard<()>, sqlx::Error> {
    tokio::time::timeout(WRITE_WAIT, gate.clone().lock_owned()).await.map_err(|_| {
        sqlx::Error::Protocol(format!(
            "waited {} s for this process's other SQLite writers: the database is locked",
            WRITE_WAIT.as_secs()
        ))
    })
}

/// One value per backend: what [`on!`] matches on.
#[derive(Debug)]
pub enum Backend<S, P> {
    Sqlite(S),
    Postgres(P),
}

/// Runs `body` with `c` bound to the backend's executor (a pool, or a
/// connection), once per backend: `on!(db, |c| sqlx::query("...").execute(c).await)`.
macro_rules! on {
    ($db:expr, |$c:ident| $body:expr) => {
        match $db.backend() {
            $crate::db::Backend::Sqlite($c) => $body,
            $crate::db::Backend::Postgres($c) => $body,
        }
    };
}
pub(crate) use on;

/// Opens the database (creating a SQLite file when it is missing) and runs
/// the migrations that it has not applied yet.
pub async fn open(location: &Location) -> Result<Pool, sqlx::Error> {
    match location {
        Location::Sqlite(path) => open_sqlite(path).await,
        Location::Postgres(url) => {
            let options: PgConnectOptions = url.parse()?;
            let pool = PgPoolOptions::new()
                .max_connections(8)
                .acquire_timeout(Duration::from_secs(30))
                .connect_with(options)
                .await?;
            // Several processes may start at once: sqlx's migrator takes an advisory lock.
            POSTGRES_MIGRATOR.run(&pool).await?;
            Ok(Pool::Postgres(pool))
        }
    }
}

async fn open_sqlite(path: &std::path::Path) -> Result<Pool, sqlx::Error> {
    let options = SqliteConnectOptions::new()
        .filename(path)
        .create_if_missing(true)
        .journal_mode(SqliteJournalMode::Wal)
        // FULL: a submission answered with 202 survives a power loss too.
        .synchronous(SqliteSynchronous::Full)
        .foreign_keys(true)
        // No checkpoint at commit: SQLite's automatic one runs inside the commit
        // that fills the WAL to 1000 pages (every 15 or so uploads of an M3500
        // posterior), about 20 ms during which this process's writers wait at
        // the write gate. The checkpointer below does it beside them instead.
        .pragma("wal_autocheckpoint", "0")
        .busy_timeout(WRITE_WAIT);
    let counted = |connections: u32| {
        SqlitePoolOptions::new().max_connections(connections).after_connect(|conn, _| {
            Box::pin(async move {
                conn.lock_handle().await?.set_commit_hook(|| {
                    COMMITS.fetch_add(1, Ordering::AcqRel);
                    true
                });
                Ok(())
            })
        })
    };
    let pool = counted(8).connect_with(options.clone()).await?;
    MIGRATOR.run(&pool).await?;
    // One connection: this process's writers take turns at the gate anyway.
    let rerunnable = counted(1).connect_with(options.synchronous(SqliteSynchronous::Normal)).await?;
    spawn_checkpointer(pool.clone());
    Ok(Pool::Sqlite(pool, WriteGate::default(), rerunnable))
}

/// How often the checkpointer looks for commits to copy into the database file.
const CHECKPOINT_EVERY: Duration = Duration::from_millis(200);

/// Copies the WAL's committed pages into the database file (a passive
/// checkpoint: it takes no write lock, and it stops short of pages a reader
/// still needs), whenever this process has committed since the last time, so
/// that the WAL restarts from its beginning instead of growing; until the
/// pool closes. Another process's commits are checkpointed by that process's
/// own checkpointer, and SQLite checkpoints a database whose last connection closes.
fn spawn_checkpointer(pool: SqlitePool) {
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(CHECKPOINT_EVERY);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut seen = commits();
        while !pool.is_closed() {
            tick.tick().await;
            let now = commits();
            if now == seen {
                continue;
            }
            match sqlx::query("PRAGMA wal_checkpoint(PASSIVE)").execute(&pool).await {
                Ok(_) => seen = now,
                Err(sqlx::Error::PoolClosed) => break,
                Err(e) => tracing::warn!("checkpointing the SQLite WAL: {e}"),
            }
        }
    });
}

/// Write transactions committed by this process, through every pool that
/// [`open`] made. On SQLite each connection's commit hook counts them (every
/// commit, a single statement's too); on PostgreSQL [`Tx::commit`] does:
/// every write to a table that moves the revision goes through
/// [`Pool::write_tx`] or [`Pool::rerunnable_tx`] (single statements outside one are the queue's, and
/// the sessions', accounts' and tokens', which no cached page shows). While this count stands still, nothing this process does has
/// moved the [`revision`](super::revision), so the page cache need not read
/// it (other processes' commits it polls for).
///
/// SQLite calls the hook just before the commit becomes visible to other
/// connections, so a read racing a commit may see the new count and the old
/// revision; the poll bounds how long that is believed.
static COMMITS: AtomicU64 = AtomicU64::new(0);

/// See [`COMMITS`].
pub fn commits() -> u64 {
    COMMITS.load(Ordering::Acquire)
}

/// The key of the advisory lock that PostgreSQL write transactions take
/// (any number the schema's own locks do not use).
const WRITE_LOCK: i64 = 0x6d61_7062_656e_6368; // "mapbench"

impl Pool {
    pub fn backend(&self) -> Backend<&SqlitePool, &PgPool> {
        match self {
            Pool::Sqlite(p, ..) => Backend::Sqlite(p),
            Pool::Postgres(p) => Backend::Postgres(p),
        }
    }

    pub fn is_postgres(&self) -> bool {
        matches!(self, Pool::Postgres(_))
    }

    /// The SQLite pool, for tests that read the file directly.
    pub fn as_sqlite(&self) -> Option<&SqlitePool> {
        match self {
            Pool::Sqlite(p, ..) => Some(p),
            Pool::Postgres(_) => None,
        }
    }

    /// A connection of the pool, outside any transaction.
    pub async fn acquire(&self) -> Result<Conn, sqlx::Error> {
        Ok(match self {
            Pool::Sqlite(p, ..) => Conn::Sqlite(p.acquire().await?),
            Pool::Postgres(p) => Conn::Postgres(p.acquire().await?),
        })
    }

    /// A transaction that writes. Writers take turns: SQLite's write lock is
    /// taken at BEGIN (IMMEDIATE), so that a writer waits for the others (the
    /// busy timeout) instead of failing when a read inside it would have to
    /// be upgraded to a write after another process wrote; PostgreSQL's
    /// writers take one advisory lock, held to the end of the transaction,
    /// which gives the quota's count-then-insert the same guarantee.
    pub async fn write_tx(&self) -> Result<Tx, sqlx::Error> {
        self.begin_write(true).await
    }

    /// A write transaction whose commit does not wait for the disk: for the
    /// worker's writes that a job run again would write again (a claim, a
    /// submission's scores). A power loss or a crash of the machine (on
    /// PostgreSQL, of the database server too; never a crash of this
    /// process) may undo such a commit. The job is then queued, or running on
    /// a lease that runs out, so it runs again and nothing is lost. A
    /// posterior's scores are the same numbers; a module's run is measured
    /// anew (its times, and so a time limit's verdict). The next
    /// [`write_tx`](Pool::write_tx) commit also flushes every commit before
    /// it (the log on disk is one sequence). What a caller was promised (an
    /// upload answered 202, a token, an account, a challenge's draw) commits
    /// through `write_tx`, which waits for the disk. SQLite: synchronous
    /// NORMAL on a connection of its own; PostgreSQL: synchronous_commit off
    /// for this transaction.
    pub async fn rerunnable_tx(&self) -> Result<Tx, sqlx::Error> {
        self.begin_write(false).await
    }

    /// [`write_tx`](Pool::write_tx) (`durable`) or [`rerunnable_tx`](Pool::rerunnable_tx).
    async fn begin_write(&self, durable: bool) -> Result<Tx, sqlx::Error> {
        Ok(match self {
            Pool::Sqlite(p, gate, rerunnable) => {
                let turn = turn(gate).await?;
                let pool = if durable { p } else { rerunnable };
                Tx(Conn::SqliteTx(pool.begin_with("BEGIN IMMEDIATE").await?), Some(turn))
            }
            Pool::Postgres(p) => {
                let mut tx = p.begin().await?;
                sqlx::query("SELECT pg_advisory_xact_lock($1)").bind(WRITE_LOCK).execute(&mut *tx).await?;
                if !durable {
                    sqlx::query("SET LOCAL synchronous_commit = off").execute(&mut *tx).await?;
                }
                Tx(Conn::PostgresTx(tx), None)
            }
        })
    }

    /// The migrations this backend's schema has.
    pub fn migrator(&self) -> &'static sqlx::migrate::Migrator {
        match self {
            Pool::Sqlite(..) => &MIGRATOR,
            Pool::Postgres(_) => &POSTGRES_MIGRATOR,
        }
    }

    pub async fn close(&self) {
        match self {
            Pool::Sqlite(p, _, rerunnable) => {
                rerunnable.close().await;
                p.close().await;
            }
            Pool::Postgres(p) => p.close().await,
        }
    }
}

/// A connection: a pool's, or one in a transaction ([`Tx`] derefs to it).
#[derive(Debug)]
pub enum Conn {
    Sqlite(PoolConnection<Sqlite>),
    Postgres(PoolConnection<Postgres>),
    SqliteTx(Transaction<'static, Sqlite>),
    PostgresTx(Transaction<'static, Postgres>),
}

impl Conn {
    pub fn is_postgres(&self) -> bool {
        matches!(self, Conn::Postgres(_) | Conn::PostgresTx(_))
    }

    pub fn backend(&mut self) -> Backend<&mut SqliteConnection, &mut PgConnection> {
        match self {
            Conn::Sqlite(c) => Backend::Sqlite(&mut **c),
            Conn::SqliteTx(t) => Backend::Sqlite(&mut **t),
            Conn::Postgres(c) => Backend::Postgres(&mut **c),
            Conn::PostgresTx(t) => Backend::Postgres(&mut **t),
        }
    }
}

/// A write transaction ([`Pool::write_tx`], [`Pool::rerunnable_tx`]), with its writer's turn on
/// SQLite (given up after the transaction: fields drop in order); dropped
/// without [`commit`](Tx::commit), it rolls back.
#[derive(Debug)]
pub struct Tx(Conn, Option<tokio::sync::OwnedMutexGuard<()>>);

impl Tx {
    pub async fn commit(self) -> Result<(), sqlx::Error> {
        let Tx(conn, _turn) = self;
        match conn {
            Conn::SqliteTx(t) => t.commit().await,
            Conn::PostgresTx(t) => {
                t.commit().await?;
                COMMITS.fetch_add(1, Ordering::AcqRel);
                Ok(())
            }
            // write_tx and rerunnable_tx make only the two above.
            Conn::Sqlite(_) | Conn::Postgres(_) => Ok(()),
        }
    }
}

impl std::ops::Deref for Tx {
    type Target = Conn;
    fn deref(&self) -> &Conn {
        &self.0
    }
}

impl std::ops::DerefMut for Tx {
    fn deref_mut(&mut self) -> &mut Conn {
        &mut self.0
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[tokio::test]
    async fn the_checkpointer_keeps_the_wal_from_growing() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("db.sqlite");
        let Pool::Sqlite(pool, ..) = open(&Location::Sqlite(path.clone())).await.unwrap() else { unreachable!() };
        sqlx::query("CREATE TABLE scratch (b BLOB)").execute(&pool).await.unwrap();
        let blob = vec![7u8; 256 << 10];
        let wal = || std::fs::metadata(dir.path().join("db.sqlite-wal")).map_or(0, |m| m.len());
        // Five batches of 2.5 MB, each after the checkpointer's turn: the WAL is
        // reused from its start each time, where without checkpoints it would
        // hold all 12.5 MB (SQLite's own checkpoint at commit is off).
        let batch = 10 * blob.len() as u64;
        let mut largest = 0;
        for _ in 0..5 {
            for _ in 0..10 {
                sqlx::query("INSERT INTO scratch (b) VALUES ($1)").bind(&blob).execute(&pool).await.unwrap();
            }
            largest = largest.max(wal());
            tokio::time::sleep(3 * CHECKPOINT_EVERY).await;
        }
        assert!(largest >= batch, "the batches went through the WAL ({largest} bytes)");
        assert!(largest < 2 * batch, "the WAL grew to {largest} bytes for batches of {batch}");
        let rows: i64 = sqlx::query_scalar("SELECT count(*) FROM scratch").fetch_one(&pool).await.unwrap();
        assert_eq!(rows, 50);
    }

    /// What each kind of write transaction waits for: `write_tx` for the disk
    /// (SQLite's synchronous FULL, 2), `rerunnable_tx` not (NORMAL, 1). Both
    /// commits are seen by the other pool and counted, and the pool's other
    /// connections stay FULL after a rerunnable commit.
    #[tokio::test]
    async fn a_rerunnable_write_skips_the_flush_and_a_durable_one_does_not() {
        let dir = tempfile::tempdir().unwrap();
        let db = open(&Location::Sqlite(dir.path().join("db.sqlite"))).await.unwrap();
        let Pool::Sqlite(pool, ..) = &db else { unreachable!() };
        sqlx::query("CREATE TABLE scratch (n INTEGER)").execute(pool).await.unwrap();
        for (rerunnable, want) in [(true, 1), (false, 2), (true, 1), (false, 2)] {
            let before = commits();
            let mut tx = match rerunnable {
                true => db.rerunnable_tx().await.unwrap(),
                false => db.write_tx().await.unwrap(),
            };
            let Backend::Sqlite(c) = tx.backend() else { unreachable!() };
            let level: i64 = sqlx::query_scalar("PRAGMA synchronous").fetch_one(&mut *c).await.unwrap();
            assert_eq!(level, want, "rerunnable: {rerunnable}");
            sqlx::query("INSERT INTO scratch (n) VALUES (1)").execute(c).await.unwrap();
            tx.commit().await.unwrap();
            assert!(commits() > before, "the commit was counted");
        }
        let rows: i64 = sqlx::query_scalar("SELECT count(*) FROM scratch").fetch_one(pool).await.unwrap();
        assert_eq!(rows, 4);
        let level: i64 = sqlx::query_scalar("PRAGMA synchronous").fetch_one(pool).await.unwrap();
        assert_eq!(level, 2, "the shared pool's connections wait for the disk");
    }

    #[test]
    fn database_urls_name_a_backend_or_are_refused() {
        assert_eq!(Location::parse("sqlite://data/x.db"), Ok(Location::Sqlite("data/x.db".into())));
        assert_eq!(Location::parse("sqlite:/abs/x.db"), Ok(Location::Sqlite("/abs/x.db".into())));
        let pg = "postgres://mb:secret@db.internal:5432/mapbench";
        assert_eq!(Location::parse(pg), Ok(Location::Postgres(pg.into())));
        assert!(Location::parse("postgresql://h/d").is_ok());
        for bad in ["mysql://h/d", "data/x.db", "sqlite://", "sqlite://x.db?mode=ro"] {
            assert!(Location::parse(bad).is_err(), "{bad}");
        }
        assert_eq!(Location::parse(pg).unwrap().redacted(), "postgres://mb@db.internal:5432/mapbench");
    }
}
