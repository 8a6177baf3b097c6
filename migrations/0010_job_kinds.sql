-- no-transaction
-- Job kinds without a table rebuild (issue 18): the kind is any word the
-- server knows (db::queue::JobKind), no longer a CHECK that lists them, and a
-- job has exactly one subject (a dataset, a submission or a challenge set)
-- whichever its kind, so that a new kind is code only. The last rebuild of
-- the jobs table: with foreign keys off, in one transaction of its own, as
-- in 0007. Never edit once landed.
PRAGMA foreign_keys = OFF;
BEGIN;
CREATE TABLE jobs_new (
    id               INTEGER PRIMARY KEY AUTOINCREMENT,
    kind             TEXT    NOT NULL CHECK (kind <> ''),
    dataset_id       INTEGER REFERENCES datasets (id),
    submission_id    INTEGER REFERENCES submissions (id) ON DELETE CASCADE,
    challenge_set_id INTEGER REFERENCES challenge_sets (id),
    state            TEXT    NOT NULL DEFAULT 'queued' CHECK (state IN ('queued', 'running', 'done', 'failed')),
    attempts         INTEGER NOT NULL DEFAULT 0,
    run_after        INTEGER NOT NULL,
    lease_owner      TEXT,
    lease_expires_at INTEGER,
    last_error       TEXT,
    created_at       INTEGER NOT NULL,
    finished_at      INTEGER,
    started_at       INTEGER,
    CHECK ((dataset_id IS NOT NULL) + (submission_id IS NOT NULL) + (challenge_set_id IS NOT NULL) = 1)
);
INSERT INTO jobs_new (id, kind, dataset_id, submission_id, challenge_set_id, state, attempts, run_after,
        lease_owner, lease_expires_at, last_error, created_at, finished_at, started_at)
    SELECT id, kind, dataset_id, submission_id, challenge_set_id, state, attempts, run_after, lease_owner,
        lease_expires_at, last_error, created_at, finished_at, started_at FROM jobs;
DROP TABLE jobs;
ALTER TABLE jobs_new RENAME TO jobs;
CREATE INDEX jobs_by_state ON jobs (state, run_after);
CREATE INDEX jobs_by_dataset ON jobs (dataset_id);
CREATE INDEX jobs_by_submission ON jobs (submission_id);
COMMIT;
PRAGMA foreign_keys = ON;
