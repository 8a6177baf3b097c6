-- no-transaction
-- Suites generated in the background (issue 20, section 6). Never edit once landed.
--
-- A suite may carry the plan of the datasets a worker generates for it
-- (`suites.generator`, JSON: the generator and its knobs, never a seed), and
-- a job may have a suite for its subject: 'fill_suite' generates the next
-- batch of a planned suite's missing datasets. The jobs table is rebuilt (as
-- in 0010) for the new subject.
PRAGMA foreign_keys = OFF;
BEGIN;
CREATE TABLE jobs_new (
    id               INTEGER PRIMARY KEY AUTOINCREMENT,
    kind             TEXT    NOT NULL CHECK (kind <> ''),
    dataset_id       INTEGER REFERENCES datasets (id),
    submission_id    INTEGER REFERENCES submissions (id) ON DELETE CASCADE,
    challenge_set_id INTEGER REFERENCES challenge_sets (id),
    suite_id         INTEGER REFERENCES suites (id),
    state            TEXT    NOT NULL DEFAULT 'queued' CHECK (state IN ('queued', 'running', 'done', 'failed')),
    attempts         INTEGER NOT NULL DEFAULT 0,
    run_after        INTEGER NOT NULL,
    lease_owner      TEXT,
    lease_expires_at INTEGER,
    last_error       TEXT,
    created_at       INTEGER NOT NULL,
    finished_at      INTEGER,
    started_at       INTEGER,
    CHECK ((dataset_id IS NOT NULL) + (submission_id IS NOT NULL) + (challenge_set_id IS NOT NULL)
           + (suite_id IS NOT NULL) = 1)
);
INSERT INTO jobs_new (id, kind, dataset_id, submission_id, challenge_set_id, state, attempts, run_after,
        lease_owner, lease_expires_at, last_error, created_at, finished_at, started_at)
    SELECT id, kind, dataset_id, submission_id, challenge_set_id, state, attempts, run_after, lease_owner,
        lease_expires_at, last_error, created_at, finished_at, started_at FROM jobs;
INSERT INTO sqlite_sequence (name, seq)
    SELECT 'jobs_new', 0 WHERE NOT EXISTS (SELECT 1 FROM sqlite_sequence WHERE name = 'jobs_new');
UPDATE sqlite_sequence
    SET seq = MAX(seq, COALESCE((SELECT seq FROM sqlite_sequence WHERE name = 'jobs'), 0))
    WHERE name = 'jobs_new';
DROP TABLE jobs;
ALTER TABLE jobs_new RENAME TO jobs;
CREATE INDEX jobs_by_state ON jobs (state, run_after);
CREATE INDEX jobs_by_dataset ON jobs (dataset_id);
CREATE INDEX jobs_by_submission ON jobs (submission_id);
ALTER TABLE suites ADD COLUMN generator TEXT;
COMMIT;
PRAGMA foreign_keys = ON;
