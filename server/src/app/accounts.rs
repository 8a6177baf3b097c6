//! Accounts: names, passwords (argon2), and who may do what.
//!
//! An account signs in on the web with its password, or with any of its API
//! tokens; `mapbench token create --name NAME` makes an account without a
//! password. Passwords are stored as argon2id PHC strings with a random salt;
//! hashing is CPU work (tens of milliseconds by design), so callers run it
//! on the blocking pool.

//!
//! Each hash holds about 19 MiB while it runs, so [`PasswordGuard`] bounds how
//! many run at once (sized from the machine's memory; past it the answer is
//! 503) and throttles sign-ins that keep failing, per account and per client
//! (429 with Retry-After, before any hashing), so that neither a flood of
//! wrong passwords nor a guessing run costs the server its memory.

use std::collections::HashMap;
use std::net::IpAddr;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use crate::db::Pool;
use argon2::Argon2;
use argon2::password_hash::{PasswordHash, PasswordHasher, PasswordVerifier, SaltString};

use crate::db::{self, Account};

/// Why an account could not be made or used, in words for the form.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AccountError {
    #[error("{0}")]
    Invalid(String),
    #[error("the name '{0}' is taken")]
    Taken(String),
    /// Every hashing slot stayed taken: try again in a moment (503).
    #[error("the server is checking too many passwords at once; try again in {0} s")]
    Busy(u64),
    /// Too many failed sign-ins for this account or from this client (429).
    #[error("too many failed sign-ins; try again in {0} s")]
    Throttled(u64),
    #[error("{0}")]
    Internal(String),
}

/// How new accounts come to be (`mapbench serve --signup`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Signup {
    /// Anybody may sign up, and submit at once.
    #[default]
    Open,
    /// Anybody may sign up; an admin approves an account before it submits to suites with hidden data.
    Approve,
    /// No sign-up: accounts come from `mapbench token create --name`.
    Closed,
}

impl Signup {
    /// Whether an account signed up now may submit to hidden suites at once.
    pub fn approves_at_once(self) -> bool {
        self == Signup::Open
    }
}

/// The memory one argon2 hash holds (the crate's default: m = 19 MiB).
const HASH_BYTES: u64 = 19 << 20;

/// How long a sign-in waits for a hashing slot before it is told to come back.
const SLOT_WAIT: Duration = Duration::from_secs(2);

/// Failed sign-ins that cost nothing more; each further one doubles the wait.
const FREE_FAILURES_PER_ACCOUNT: u32 = 5;
const FREE_FAILURES_PER_CLIENT: u32 = 20;
/// The longest wait, and how long failures are remembered after the last one.
const MAX_WAIT: Duration = Duration::from_secs(15 * 60);
const FORGET_AFTER: Duration = Duration::from_secs(3600);
/// Names and clients remembered at once (a flood of new ones forgets the oldest).
const MAX_REMEMBERED: usize = 20_000;

/// Bounds the password hashes running at once and throttles failing sign-ins.
#[derive(Debug)]
pub struct PasswordGuard {
    slots: tokio::sync::Semaphore,
    size: usize,
    failures: Mutex<HashMap<String, Failures>>,
    /// Hashes running now, and the most that ever ran at once (on /metrics).
    running: AtomicUsize,
    most: AtomicUsize,
}

#[derive(Debug, Clone, Copy)]
struct Failures {
    count: u32,
    last: Instant,
}

impl Failures {
    /// How long until the next try is allowed, if it is not yet.
    fn wait(&self, free: u32, now: Instant) -> Option<Duration> {
        let over = self.count.checked_sub(free)?;
        let wait = Duration::from_secs(1u64 << over.min(20)).min(MAX_WAIT);
        (self.last + wait).checked_duration_since(now).filter(|d| !d.is_zero())
    }
}

impl PasswordGuard {
    /// At most `slots` hashes at once.
    pub fn new(slots: usize) -> Self {
        let size = slots.max(1);
        PasswordGuard {
            slots: tokio::sync::Semaphore::new(size),
            size,
            failures: Mutex::new(HashMap::new()),
            running: AtomicUsize::new(0),
            most: AtomicUsize::new(0),
        }
    }

    /// Slots for a 32nd of the machine's memory, at most four per core.
    pub fn sized_from_memory() -> Self {
        let memory = total_memory().unwrap_or(1 << 30);
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        Self::new(((memory / 32 / HASH_BYTES) as usize).clamp(1, 4 * cores))
    }

    /// How many hashes may run at once.
    pub fn size(&self) -> usize {
        self.size
    }

    /// Hashes running now.
    pub fn running(&self) -> usize {
        self.running.load(Ordering::Relaxed)
    }

    /// The most hashes that ran at once so far.
    pub fn most_at_once(&self) -> usize {
        self.most.load(Ordering::Relaxed)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<String, Failures>> {
        self.failures.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn keys(name: &str, client: Option<IpAddr>) -> [(Option<String>, u32); 2] {
        [
            (Some(format!("account:{}", name.to_ascii_lowercase())), FREE_FAILURES_PER_ACCOUNT),
            (client.map(|c| format!("client:{c}")), FREE_FAILURES_PER_CLIENT),
        ]
    }

    /// Refuses a sign-in that must wait (before any hashing).
    pub fn check(&self, name: &str, client: Option<IpAddr>) -> Result<(), AccountError> {
        let now = Instant::now();
        let failures = self.lock();
        let wait = Self::keys(name, client)
            .into_iter()
            .filter_map(|(key, free)| failures.get(key.as_deref()?)?.wait(free, now))
            .max();
        match wait {
            Some(w) => Err(AccountError::Throttled(w.as_secs_f64().ceil().max(1.0) as u64)),
            None => Ok(()),
        }
    }

    /// Counts a failed sign-in for the account and the client.
    pub fn failed(&self, name: &str, client: Option<IpAddr>) {
        let now = Instant::now();
        let mut failures = self.lock();
        if failures.len() >= MAX_REMEMBERED {
            failures.retain(|_, f| now.duration_since(f.last) < FORGET_AFTER);
            if failures.len() >= MAX_REMEMBERED {
                failures.clear();
            }
        }
        for (key, _) in Self::keys(name, client) {
            let Some(key) = key else { continue };
            let f = failures.entry(key).or_insert(Failures { count: 0, last: now });
            if now.duration_since(f.last) >= FORGET_AFTER {
                f.count = 0;
            }
            f.count += 1;
            f.last = now;
        }
    }

    /// A sign-in succeeded: the account's failures are forgotten (the client's stay).
    pub fn succeeded(&self, name: &str) {
        self.lock().remove(&format!("account:{}", name.to_ascii_lowercase()));
    }

    /// Runs `f` (a hash) on the blocking pool once a slot is free.
    async fn hash<T: Send + 'static>(&self, f: impl FnOnce() -> T + Send + 'static) -> Result<T, AccountError> {
        let _slot = match tokio::time::timeout(SLOT_WAIT, self.slots.acquire()).await {
            Ok(Ok(slot)) => slot,
            Ok(Err(e)) => return Err(AccountError::Internal(format!("hashing slots: {e}"))),
            Err(_) => return Err(AccountError::Busy(SLOT_WAIT.as_secs())),
        };
        let now = self.running.fetch_add(1, Ordering::Relaxed) + 1;
        self.most.fetch_max(now, Ordering::Relaxed);
        let out = blocking(f).await;
        self.running.fetch_sub(1, Ordering::Relaxed);
        out
    }
}

/// MemTotal of /proc/meminfo, in bytes.
fn total_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kib: u64 = line.trim_start_matches("MemTotal:").trim().trim_end_matches("kB").trim().parse().ok()?;
    Some(kib * 1024)
}

impl From<sqlx::Error> for AccountError {
    fn from(e: sqlx::Error) -> Self {
        AccountError::Internal(format!("database: {e}"))
    }
}

/// The shortest password accepted.
pub const MIN_PASSWORD: usize = 10;
const MAX_PASSWORD: usize = 1024;

/// An account name: 2 to 40 letters, digits, '-', '_' or '.', starting with a letter or digit.
pub fn check_name(name: &str) -> Result<(), AccountError> {
    let ok_char = |c: char| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.');
    if !(2..=40).contains(&name.len())
        || !name.chars().all(ok_char)
        || !name.starts_with(|c: char| c.is_ascii_alphanumeric())
    {
        return Err(AccountError::Invalid(
            "an account name is 2 to 40 letters, digits, '-', '_' or '.', starting with a letter or digit".into(),
        ));
    }
    Ok(())
}

pub fn check_password(password: &str) -> Result<(), AccountError> {
    if password.chars().count() < MIN_PASSWORD || password.len() > MAX_PASSWORD {
        return Err(AccountError::Invalid(format!(
            "a password has at least {MIN_PASSWORD} characters (and at most {MAX_PASSWORD} bytes)"
        )));
    }
    Ok(())
}

/// The PHC string of `password` with a fresh random salt (argon2id, the crate's default parameters).
pub fn hash_password(password: &str) -> Result<String, AccountError> {
    let mut salt = [0u8; 16];
    getrandom::fill(&mut salt).map_err(|e| AccountError::Internal(format!("no randomness for a salt: {e}")))?;
    let salt = SaltString::encode_b64(&salt).map_err(|e| AccountError::Internal(format!("salt: {e}")))?;
    Argon2::default()
        .hash_password(password.as_bytes(), &salt)
        .map(|h| h.to_string())
        .map_err(|e| AccountError::Internal(format!("hashing a password: {e}")))
}

/// Whether `password` matches the stored PHC string (a malformed one matches nothing).
pub fn verify_password(stored: &str, password: &str) -> bool {
    PasswordHash::new(stored).is_ok_and(|h| Argon2::default().verify_password(password.as_bytes(), &h).is_ok())
}

async fn blocking<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> Result<T, AccountError> {
    tokio::task::spawn_blocking(f).await.map_err(|e| AccountError::Internal(format!("hashing ended abnormally: {e}")))
}

/// Creates an account with a password (approved at once when `signup` says so).
pub async fn sign_up(
    pool: &Pool,
    guard: &PasswordGuard,
    signup: Signup,
    name: &str,
    password: &str,
) -> Result<Account, AccountError> {
    if signup == Signup::Closed {
        return Err(AccountError::Invalid("this server takes no sign-ups; ask its host for an account".into()));
    }
    check_name(name)?;
    check_password(password)?;
    // A taken name is told before any hashing.
    if db::account_by_name(pool, name).await?.is_some() {
        return Err(AccountError::Taken(name.to_owned()));
    }
    let owned = password.to_owned();
    let hash = guard.hash(move || hash_password(&owned)).await??;
    let mut tx = db::write_tx(pool).await?;
    let account = db::insert_account(&mut tx, name, Some(&hash), signup.approves_at_once()).await?;
    tx.commit().await?;
    account.ok_or_else(|| AccountError::Taken(name.to_owned()))
}

/// The account whose name (case-folded) and password these are. A wrong
/// name costs the same hashing as a wrong password, so the answer's time
/// tells nothing. A failure counts against the account and the client
/// (`client`), and is logged.
pub async fn sign_in(
    pool: &Pool,
    guard: &PasswordGuard,
    name: &str,
    password: &str,
    client: Option<IpAddr>,
) -> Result<Option<Account>, AccountError> {
    guard.check(name, client)?;
    let found = if password.len() > MAX_PASSWORD { None } else { db::account_by_name(pool, name).await? };
    let stored = found.as_ref().and_then(|(_, h)| h.clone());
    let owned = password.to_owned();
    let matches = guard
        .hash(move || match stored {
            Some(h) => verify_password(&h, &owned),
            None => {
                // Burn the same time as a real check.
                let _ = hash_password(&owned);
                false
            }
        })
        .await?;
    match found.filter(|_| matches) {
        Some((account, _)) => {
            guard.succeeded(name);
            Ok(Some(account))
        }
        None => {
            guard.failed(name, client);
            let shown: String = name.chars().take(40).collect();
            tracing::warn!(name = ?shown, client = ?client, "failed sign-in");
            Ok(None)
        }
    }
}

/// Records a browser's session (its secret's hash, never the secret): the
/// account is signed in on that browser until `expires_at`, or until the
/// session's token (if it has one) is revoked.
pub async fn open_session(pool: &Pool, new: &db::NewSession<'_>) -> Result<(), sqlx::Error> {
    let mut tx = db::write_tx(pool).await?;
    db::insert_session(&mut tx, new).await?;
    tx.commit().await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn passwords_hash_with_salt_and_verify() {
        let a = hash_password("correct horse battery").unwrap();
        let b = hash_password("correct horse battery").unwrap();
        assert_ne!(a, b, "a fresh salt each time");
        assert!(a.starts_with("$argon2id$"), "{a}");
        assert!(verify_password(&a, "correct horse battery"));
        assert!(!verify_password(&a, "correct horse battery!"));
        assert!(!verify_password("not a hash", "x"));
    }

    #[test]
    fn failing_sign_ins_wait_longer_and_longer() {
        let guard = PasswordGuard::new(1);
        let client: IpAddr = "192.0.2.1".parse().unwrap();
        for _ in 0..FREE_FAILURES_PER_ACCOUNT {
            assert!(guard.check("Alice", Some(client)).is_ok());
            guard.failed("Alice", Some(client));
        }
        assert_eq!(guard.check("alice", None), Err(AccountError::Throttled(1)), "the account, case-folded");
        assert!(guard.check("bob", Some(client)).is_ok(), "another account from the same client");
        guard.failed("Alice", Some(client));
        assert_eq!(guard.check("ALICE", None), Err(AccountError::Throttled(2)), "the wait doubles");
        guard.succeeded("alice");
        assert!(guard.check("alice", None).is_ok(), "a success forgets the account's failures");
        for k in 0..FREE_FAILURES_PER_CLIENT {
            guard.failed(&format!("name{k}"), Some(client));
        }
        assert!(matches!(guard.check("carol", Some(client)), Err(AccountError::Throttled(_))), "the client");
        assert!(guard.check("carol", Some("192.0.2.2".parse().unwrap())).is_ok());
    }

    #[test]
    fn hashing_slots_come_from_the_memory() {
        let g = PasswordGuard::sized_from_memory();
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        assert!((1..=4 * cores).contains(&g.size()), "{}", g.size());
    }

    #[test]
    fn names_and_passwords_are_checked() {
        for good in ["ada", "a1", "jane.doe", "lab-42_x"] {
            assert!(check_name(good).is_ok(), "{good}");
        }
        for bad in ["a", "-ada", "ada lovelace", "ada<", "", &"x".repeat(41), "ädä"] {
            assert!(check_name(bad).is_err(), "{bad}");
        }
        assert!(check_password("short").is_err());
        assert!(check_password("long enough!").is_ok());
    }
}
