-- no-transaction
-- Challenge suites (issue 8): problems generated fresh for each participant.
-- Never edit once landed.
--
-- The suites table is rebuilt to let its kind be 'challenge' (SQLite cannot
-- change a CHECK in place): with foreign keys off, in one transaction of its
-- own, the way SQLite's documentation gives for such changes.
PRAGMA foreign_keys = OFF;
BEGIN;
CREATE TABLE suites_new (
    id             INTEGER PRIMARY KEY,
    slug           TEXT    NOT NULL UNIQUE,
    name           TEXT    NOT NULL,
    description    TEXT    NOT NULL DEFAULT '',
    -- 'robustness' suites also report the fraction solved per noise level;
    -- 'challenge' suites give each participant problems of their own (table challenges).
    kind           TEXT    NOT NULL DEFAULT 'standard' CHECK (kind IN ('standard', 'robustness', 'challenge')),
    solved_epsilon REAL    NOT NULL DEFAULT 0.01,
    created_at     INTEGER NOT NULL,
    quota_count    INTEGER NOT NULL DEFAULT 3,
    quota_hours    REAL    NOT NULL DEFAULT 72
);
INSERT INTO suites_new (id, slug, name, description, kind, solved_epsilon, created_at, quota_count, quota_hours)
    SELECT id, slug, name, description, kind, solved_epsilon, created_at, quota_count, quota_hours FROM suites;
DROP TABLE suites;
ALTER TABLE suites_new RENAME TO suites;
CREATE TRIGGER revision_suites_insert AFTER INSERT ON suites BEGIN UPDATE revision SET n = n + 1; END;
CREATE TRIGGER revision_suites_update AFTER UPDATE ON suites BEGIN UPDATE revision SET n = n + 1; END;

-- How a challenge makes each participant's instance set: the generator's
-- settings (JSON), how many problems, and the hours a participant has from
-- the first download to upload.
CREATE TABLE challenges (
    suite_id       INTEGER PRIMARY KEY REFERENCES suites (id),
    generator      TEXT    NOT NULL,
    instances      INTEGER NOT NULL CHECK (instances > 0),
    deadline_hours REAL    NOT NULL CHECK (deadline_hours > 0)
);

-- One participant's instance set, asked for on their first call and drawn
-- by a worker (a 'draw_instances' job: only workers write the truth). Its
-- problems are datasets of the challenge suite owned by the account; their
-- truth, like every truth, lives under the truth dir, and the seed it was
-- drawn from is never stored. The clock starts when the set is drawn.
CREATE TABLE challenge_sets (
    id           INTEGER PRIMARY KEY,
    suite_id     INTEGER NOT NULL REFERENCES suites (id),
    account_id   INTEGER NOT NULL REFERENCES accounts (id),
    requested_at INTEGER NOT NULL,
    -- NULL while it is being drawn.
    issued_at    INTEGER,
    deadline_at  INTEGER,
    -- Why the server could not draw it (the job gave up).
    error        TEXT,
    UNIQUE (suite_id, account_id)
);

-- The jobs table, rebuilt to take a third kind: drawing a challenge set.
CREATE TABLE jobs_new (
    id               INTEGER PRIMARY KEY AUTOINCREMENT,
    kind             TEXT    NOT NULL CHECK (kind IN ('prepare_dataset', 'score_submission', 'draw_instances')),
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
    CHECK ((kind = 'prepare_dataset') = (dataset_id IS NOT NULL)),
    CHECK ((kind = 'score_submission') = (submission_id IS NOT NULL)),
    CHECK ((kind = 'draw_instances') = (challenge_set_id IS NOT NULL))
);
INSERT INTO jobs_new (id, kind, dataset_id, submission_id, state, attempts, run_after, lease_owner,
        lease_expires_at, last_error, created_at, finished_at, started_at)
    SELECT id, kind, dataset_id, submission_id, state, attempts, run_after, lease_owner, lease_expires_at,
        last_error, created_at, finished_at, started_at FROM jobs;
DROP TABLE jobs;
ALTER TABLE jobs_new RENAME TO jobs;
CREATE INDEX jobs_by_state ON jobs (state, run_after);
CREATE INDEX jobs_by_dataset ON jobs (dataset_id);
CREATE INDEX jobs_by_submission ON jobs (submission_id);

-- The participant a challenge instance belongs to: only they (and the
-- server's baselines) see it. NULL for every other dataset.
ALTER TABLE datasets ADD COLUMN account_id INTEGER REFERENCES accounts (id);
CREATE INDEX datasets_by_account ON datasets (account_id);
COMMIT;
PRAGMA foreign_keys = ON;
