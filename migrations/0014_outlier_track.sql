-- no-transaction
-- The false-loop-closure track (issue 20). Never edit once landed.
--
-- The submissions table is rebuilt (as in 0008) so that a baseline may be one
-- of the robust back-ends the worker runs on an outlier dataset ('huber',
-- 'cauchy', 'dcs', 'gnc-tls'), and, ahead of the online track, one of its
-- reference solvers (so that that track needs no rebuild of its own).
PRAGMA foreign_keys = OFF;
BEGIN;
CREATE TABLE submissions_new (
    id                INTEGER PRIMARY KEY AUTOINCREMENT,
    suite_id          INTEGER NOT NULL REFERENCES suites (id),
    token_id          INTEGER REFERENCES tokens (id),
    method            TEXT    NOT NULL,
    -- NULL for a researcher's submission; the reference solver's key for a baseline row.
    baseline          TEXT CHECK (baseline IN ('initial', 'gauss-seidel', 'gn', 'lm', 'gn-wasi',
                                               'huber', 'cauchy', 'dcs', 'gnc-tls',
                                               'incremental-batch', 'incremental-naive', 'incremental-smoothing')),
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
    reference_timings TEXT,
    content_sha256    TEXT,
    notices           TEXT,
    UNIQUE (suite_id, baseline)
);
INSERT INTO submissions_new (id, suite_id, token_id, method, baseline, description, paper_url, code_url, hardware,
        parameters, reference_seconds, meta, status, error, created_at, finished_at, method_id, bibtex, anonymous,
        published_at, same_parameters, hidden_at, hidden_reason, kind, reference_timings, content_sha256, notices)
    SELECT id, suite_id, token_id, method, baseline, description, paper_url, code_url, hardware,
        parameters, reference_seconds, meta, status, error, created_at, finished_at, method_id, bibtex, anonymous,
        published_at, same_parameters, hidden_at, hidden_reason, kind, reference_timings, content_sha256, notices
    FROM submissions;
INSERT INTO sqlite_sequence (name, seq)
    SELECT 'submissions_new', 0 WHERE NOT EXISTS (SELECT 1 FROM sqlite_sequence WHERE name = 'submissions_new');
UPDATE sqlite_sequence
    SET seq = MAX(seq, COALESCE((SELECT seq FROM sqlite_sequence WHERE name = 'submissions'), 0))
    WHERE name = 'submissions_new';
DROP TABLE submissions;
ALTER TABLE submissions_new RENAME TO submissions;
CREATE INDEX submissions_by_suite ON submissions (suite_id, status);
CREATE INDEX submissions_by_method ON submissions (method_id);
CREATE INDEX submissions_by_content ON submissions (content_sha256);
CREATE TRIGGER revision_submissions_insert AFTER INSERT ON submissions BEGIN UPDATE revision SET n = n + 1; END;
CREATE TRIGGER revision_submissions_update AFTER UPDATE ON submissions BEGIN UPDATE revision SET n = n + 1; END;
CREATE TRIGGER revision_submissions_delete AFTER DELETE ON submissions BEGIN UPDATE revision SET n = n + 1; END;

-- "solved" on an outlier dataset (DESIGN.md section 3): MSE_xy against the
-- clean optimum within this many square metres.
ALTER TABLE suites ADD COLUMN outlier_epsilon REAL NOT NULL DEFAULT 0.1;
-- An outlier dataset's corruption, public (the false edges are not): false
-- closures over true ones, and how they were placed; NULL for other datasets.
ALTER TABLE datasets ADD COLUMN outlier_ratio REAL;
ALTER TABLE datasets ADD COLUMN outlier_kind TEXT CHECK (outlier_kind IN ('random', 'local', 'group'));
COMMIT;
PRAGMA foreign_keys = ON;
