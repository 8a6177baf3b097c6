-- When a job's latest attempt started, as migrations/0006 for SQLite.
ALTER TABLE jobs ADD COLUMN started_at BIGINT;
