//! API tokens: 256 random bits, shown once, stored as their SHA-256. A slow
//! password hash (argon2) buys nothing for a token this long.

use crate::db::Pool;
use crate::model::AccountId;
use sha2::{Digest, Sha256};

/// Tokens start with this, so that one pasted in the wrong place is recognisable.
const PREFIX: &str = "mb_";

/// A new random token.
pub fn generate() -> Result<String, getrandom::Error> {
    let mut bytes = [0u8; 32];
    getrandom::fill(&mut bytes)?;
    Ok(format!("{PREFIX}{}", hex::encode(bytes)))
}

/// What the database stores of a token.
pub fn hash(token: &str) -> String {
    hex::encode(Sha256::digest(token.as_bytes()))
}

/// Creates a token for the account `name` (created when it does not exist);
/// returns the token (the only time it is seen).
pub async fn create(db: &Pool, name: &str) -> anyhow::Result<String> {
    let token = generate().map_err(|e| anyhow::anyhow!("no randomness for a token: {e}"))?;
    let mut tx = crate::db::write_tx(db).await?;
    crate::db::insert_token(&mut tx, name, &hash(&token)).await?;
    tx.commit().await?;
    Ok(token)
}

/// Creates another token for `account`, labelled (for its list); returns the token.
pub async fn create_for(db: &Pool, account: &crate::db::Account, label: &str) -> Result<String, sqlx::Error> {
    let token = generate().map_err(|e| sqlx::Error::Protocol(format!("no randomness for a token: {e}")))?;
    let label: String = label.trim().chars().filter(|&c| !crate::text::refused(c)).take(100).collect();
    crate::db::insert_account_token(db, account, &label, &hash(&token)).await?;
    Ok(token)
}

/// Who holds the token, when it is a live token.
pub async fn verify(db: &Pool, token: &str) -> Result<Option<crate::db::Caller>, sqlx::Error> {
    let token = token.trim();
    if !token.starts_with(PREFIX) || token.len() > 128 {
        return Ok(None);
    }
    crate::db::token_by_hash(db, &hash(token)).await
}

/// Revokes `account`'s own token `token_id` (its sessions end with it);
/// false when the account has no such live token.
pub async fn revoke(db: &Pool, account: AccountId, token_id: i64) -> Result<bool, sqlx::Error> {
    let mut tx = crate::db::write_tx(db).await?;
    let revoked = crate::db::revoke_token(&mut tx, account, token_id).await?;
    tx.commit().await?;
    Ok(revoked)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_are_distinct_and_hash_stably() {
        let a = generate().unwrap();
        let b = generate().unwrap();
        assert_ne!(a, b);
        assert_eq!(a.len(), PREFIX.len() + 64);
        assert_eq!(hash(&a), hash(&a));
        assert_ne!(hash(&a), hash(&b));
        // The stored form is not the token.
        assert!(!hash(&a).contains(&a[PREFIX.len()..]));
    }
}
