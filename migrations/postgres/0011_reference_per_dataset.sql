-- Per-dataset reference seconds and an untimed initial estimate, as
-- migrations/0011 for SQLite.
ALTER TABLE submissions ADD COLUMN reference_timings TEXT;

UPDATE evaluations SET seconds = NULL
    WHERE submission_id IN (SELECT id FROM submissions WHERE baseline = 'initial');
