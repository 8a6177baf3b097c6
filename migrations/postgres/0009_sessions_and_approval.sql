-- Sessions that end with their token, account approval and case-folded
-- names, as migrations/0009 for SQLite.
ALTER TABLE sessions ADD COLUMN token_id BIGINT REFERENCES tokens (id);
ALTER TABLE sessions ADD COLUMN client TEXT NOT NULL DEFAULT '';

ALTER TABLE accounts ADD COLUMN approved_at BIGINT;
UPDATE accounts SET approved_at = created_at;

CREATE INDEX accounts_name_folded ON accounts (lower(name));
