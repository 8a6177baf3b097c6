-- Passwords and roles, quotas, the one-parameter-set rule and moderation, as
-- migrations/0004 for SQLite. Never edit once landed.

ALTER TABLE accounts ADD COLUMN password_hash TEXT;
ALTER TABLE accounts ADD COLUMN admin BOOLEAN NOT NULL DEFAULT FALSE;

ALTER TABLE tokens ADD COLUMN label TEXT NOT NULL DEFAULT '';

ALTER TABLE suites ADD COLUMN quota_count BIGINT NOT NULL DEFAULT 3;
ALTER TABLE suites ADD COLUMN quota_hours DOUBLE PRECISION NOT NULL DEFAULT 72;

ALTER TABLE submissions ADD COLUMN same_parameters BOOLEAN NOT NULL DEFAULT FALSE;
ALTER TABLE submissions ADD COLUMN hidden_at BIGINT;
ALTER TABLE submissions ADD COLUMN hidden_reason TEXT;
