//! Accounts: names, passwords (argon2), and who may do what.
//!
//! An account signs in on the web with its password, or with any of its API
//! tokens; `mapbench token create --name NAME` makes an account without a
//! password. Passwords are stored as argon2id PHC strings with a random salt;
//! hashing is CPU work (tens of milliseconds by design), so callers run it
//! on the blocking pool.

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
    #[error("{0}")]
    Internal(String),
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

/// Creates an account with a password.
pub async fn sign_up(pool: &Pool, name: &str, password: &str) -> Result<Account, AccountError> {
    check_name(name)?;
    check_password(password)?;
    let owned = password.to_owned();
    let hash = blocking(move || hash_password(&owned)).await??;
    db::insert_account(pool, name, Some(&hash)).await?.ok_or_else(|| AccountError::Taken(name.to_owned()))
}

/// The account whose name and password these are. A wrong name costs the
/// same hashing as a wrong password, so the answer's time tells nothing.
pub async fn sign_in(pool: &Pool, name: &str, password: &str) -> Result<Option<Account>, AccountError> {
    if password.len() > MAX_PASSWORD {
        return Ok(None);
    }
    let found = db::account_by_name(pool, name).await?;
    let stored = found.as_ref().and_then(|(_, h)| h.clone());
    let owned = password.to_owned();
    let matches = blocking(move || match stored {
        Some(h) => verify_password(&h, &owned),
        None => {
            // Burn the same time as a real check.
            let _ = hash_password(&owned);
            false
        }
    })
    .await?;
    Ok(found.filter(|_| matches).map(|(a, _)| a))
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
