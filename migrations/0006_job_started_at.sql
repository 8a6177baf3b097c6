-- When a job's latest attempt started: with finished_at, the seconds a worker
-- spent on it (the scoring histogram of /metrics). NULL for jobs finished
-- before this migration, and for jobs not yet claimed.
ALTER TABLE jobs ADD COLUMN started_at INTEGER;
