-- no-transaction
-- Code submissions (issue 9): a WASI module the worker runs on each dataset
-- in a sandbox, timed by the server. Never edit once landed.
--
-- The submissions table is rebuilt to let a baseline be 'gn-wasi' (the
-- reference Gauss-Newton compiled to WASI, run in the same sandbox) and to
-- take a kind; with foreign keys off, in one transaction of its own, as 0007.
PRAGMA foreign_keys = OFF;
BEGIN;
CREATE TABLE submissions_new (
    id                INTEGER PRIMARY KEY AUTOINCREMENT,
    suite_id          INTEGER NOT NULL REFERENCES suites (id),
    token_id          INTEGER REFERENCES tokens (id),
    method            TEXT    NOT NULL,
    -- NULL for a researcher's submission; the reference solver's key for a baseline row.
    baseline          TEXT CHECK (baseline IN ('initial', 'gauss-seidel', 'gn', 'lm', 'gn-wasi')),
    description       TEXT    NOT NULL DEFAULT '',
    paper_url         TEXT,
    code_url          TEXT,
    -- JSON, as the submitter gave them.
    hardware          TEXT,
    parameters        TEXT,
    reference_seconds REAL,
    -- The whole metadata object as uploaded (JSON).
    meta              TEXT    NOT NULL,
    status            TEXT    NOT NULL CHECK (status IN ('queued', 'running', 'done', 'failed')),
    error             TEXT,
    created_at        INTEGER NOT NULL,
    finished_at       INTEGER,
    method_id         INTEGER REFERENCES methods (id),
    bibtex            TEXT,
    anonymous         INTEGER NOT NULL DEFAULT 0,
    published_at      INTEGER,
    same_parameters   INTEGER NOT NULL DEFAULT 0,
    hidden_at         INTEGER,
    hidden_reason     TEXT,
    -- 'files': posteriors uploaded; 'code': a WASI module (submission_files
    -- 'solver.wasm') that the worker runs on every dataset.
    kind              TEXT    NOT NULL DEFAULT 'files' CHECK (kind IN ('files', 'code')),
    UNIQUE (suite_id, baseline)
);
INSERT INTO submissions_new (id, suite_id, token_id, method, baseline, description, paper_url, code_url, hardware,
        parameters, reference_seconds, meta, status, error, created_at, finished_at, method_id, bibtex, anonymous,
        published_at, same_parameters, hidden_at, hidden_reason)
    SELECT id, suite_id, token_id, method, baseline, description, paper_url, code_url, hardware,
        parameters, reference_seconds, meta, status, error, created_at, finished_at, method_id, bibtex, anonymous,
        published_at, same_parameters, hidden_at, hidden_reason FROM submissions;
-- The new table's id counter carries on from the old one's (ids of deleted
-- submissions are not given out again).
INSERT INTO sqlite_sequence (name, seq)
    SELECT 'submissions_new', 0 WHERE NOT EXISTS (SELECT 1 FROM sqlite_sequence WHERE name = 'submissions_new');
UPDATE sqlite_sequence
    SET seq = MAX(seq, COALESCE((SELECT seq FROM sqlite_sequence WHERE name = 'submissions'), 0))
    WHERE name = 'submissions_new';
DROP TABLE submissions;
ALTER TABLE submissions_new RENAME TO submissions;
CREATE INDEX submissions_by_suite ON submissions (suite_id, status);
CREATE INDEX submissions_by_method ON submissions (method_id);
CREATE TRIGGER revision_submissions_insert AFTER INSERT ON submissions BEGIN UPDATE revision SET n = n + 1; END;
CREATE TRIGGER revision_submissions_update AFTER UPDATE ON submissions BEGIN UPDATE revision SET n = n + 1; END;
CREATE TRIGGER revision_submissions_delete AFTER DELETE ON submissions BEGIN UPDATE revision SET n = n + 1; END;

-- What a suite takes: posteriors ('files'), modules ('code') or either
-- ('both'). A suite whose problems are hidden serves no problem file (nor
-- any map drawn over one): it takes modules only, which read the problems
-- inside the sandbox.
ALTER TABLE suites ADD COLUMN accepts TEXT NOT NULL DEFAULT 'files' CHECK (accepts IN ('files', 'code', 'both'));
ALTER TABLE suites ADD COLUMN problems_hidden INTEGER NOT NULL DEFAULT 0
    CHECK (problems_hidden = 0 OR accepts = 'code');

-- Who measured an evaluation's seconds: the submitter (self-reported), the
-- server running its native solver (a baseline), or the server running a
-- module in the sandbox (a code submission, the 'gn-wasi' baseline).
ALTER TABLE evaluations ADD COLUMN timed_by TEXT NOT NULL DEFAULT 'submitter'
    CHECK (timed_by IN ('submitter', 'server', 'sandbox'));
UPDATE evaluations SET timed_by = 'server'
    WHERE submission_id IN (SELECT id FROM submissions WHERE baseline IS NOT NULL);

-- One run of a module on one dataset: the server's wall seconds, why it
-- failed (NULL: its posterior was stored and scored), and the start of its
-- stderr.
CREATE TABLE code_runs (
    submission_id INTEGER NOT NULL REFERENCES submissions (id) ON DELETE CASCADE,
    dataset_id    INTEGER NOT NULL REFERENCES datasets (id),
    seconds       REAL    NOT NULL,
    error         TEXT,
    log           TEXT    NOT NULL,
    created_at    INTEGER NOT NULL,
    PRIMARY KEY (submission_id, dataset_id)
);
COMMIT;
PRAGMA foreign_keys = ON;
