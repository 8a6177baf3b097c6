-- Safe to host in public (issue 17). Never edit once landed.
--
-- A session opened with an API token ends with that token: revoking the
-- token deletes the sessions it opened (NULL: opened with a password). The
-- client is the browser's User-Agent, clipped, so that /account can tell a
-- user's sessions apart.
ALTER TABLE sessions ADD COLUMN token_id INTEGER REFERENCES tokens (id);
ALTER TABLE sessions ADD COLUMN client TEXT NOT NULL DEFAULT '';

-- `--signup approve`: an account may submit to hidden suites once an admin
-- has approved it. NULL: awaiting approval. Every account made before this
-- migration is approved.
ALTER TABLE accounts ADD COLUMN approved_at INTEGER;
UPDATE accounts SET approved_at = created_at;

-- Names compare case-folded ("Alice" is "alice"): look-ups by lower(name).
-- (Not a unique index: a database may already hold both spellings; new
-- accounts are refused in the insert's transaction.)
CREATE INDEX accounts_name_folded ON accounts (lower(name));
