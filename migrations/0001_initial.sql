-- mapbench's first schema. Times are Unix milliseconds (INTEGER).
-- Never edit this file once it has landed: add a new migration.

-- Datasets ranked together. A submission covers a whole suite.
CREATE TABLE suites (
    id             INTEGER PRIMARY KEY,
    slug           TEXT    NOT NULL UNIQUE,
    name           TEXT    NOT NULL,
    description    TEXT    NOT NULL DEFAULT '',
    -- 'robustness' suites also report the fraction solved per noise level.
    kind           TEXT    NOT NULL DEFAULT 'standard' CHECK (kind IN ('standard', 'robustness')),
    -- "solved": chi2 <= (1 + solved_epsilon) * chi2_optimum.
    solved_epsilon REAL    NOT NULL DEFAULT 0.01,
    created_at     INTEGER NOT NULL
);

-- One problem. The problem file (canonical g2o, as served) lives under the
-- data dir; its truth and optimum live under the truth dir, named by slug,
-- and never appear in this database.
CREATE TABLE datasets (
    id             INTEGER PRIMARY KEY,
    suite_id       INTEGER NOT NULL REFERENCES suites (id),
    slug           TEXT    NOT NULL UNIQUE,
    -- Column order within the suite.
    position       INTEGER NOT NULL,
    description    TEXT    NOT NULL DEFAULT '',
    -- Training datasets publish their ground truth.
    training       INTEGER NOT NULL DEFAULT 0,
    -- The format the problem was imported from (it is served as g2o).
    source_format  TEXT    NOT NULL,
    problem_file   TEXT    NOT NULL,
    problem_sha256 TEXT    NOT NULL,
    problem_bytes  INTEGER NOT NULL,
    has_truth      INTEGER NOT NULL,
    -- Robustness suites: the noise level the problem was drawn at (rotation sigma, radians).
    noise_level    REAL,
    dim            INTEGER NOT NULL,
    poses          INTEGER NOT NULL,
    landmarks      INTEGER NOT NULL,
    edges          INTEGER NOT NULL,
    avg_degree     REAL    NOT NULL,
    chi2_initial   REAL    NOT NULL,
    chi2_truth     REAL,
    -- Set by the worker once the optimum is computed.
    chi2_optimum   REAL,
    -- The evaluator's ProblemStats, as JSON.
    stats          TEXT    NOT NULL,
    -- When the optimum and the baselines were done (or preparation gave up).
    ready_at       INTEGER,
    prepare_error  TEXT,
    created_at     INTEGER NOT NULL,
    UNIQUE (suite_id, position)
);

-- API tokens, stored as the hex SHA-256 of the token (tokens are 256 random bits).
CREATE TABLE tokens (
    id         INTEGER PRIMARY KEY,
    name       TEXT    NOT NULL,
    hash       TEXT    NOT NULL UNIQUE,
    created_at INTEGER NOT NULL,
    revoked_at INTEGER
);

-- A method's results on one suite, or one of the server's own baselines.
CREATE TABLE submissions (
    id                INTEGER PRIMARY KEY AUTOINCREMENT,
    suite_id          INTEGER NOT NULL REFERENCES suites (id),
    token_id          INTEGER REFERENCES tokens (id),
    method            TEXT    NOT NULL,
    -- NULL for a researcher's submission; the reference solver's key for a baseline row.
    baseline          TEXT CHECK (baseline IN ('initial', 'gauss-seidel', 'gn', 'lm')),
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
    UNIQUE (suite_id, baseline)
);

-- The posterior of one submission on one dataset, as uploaded.
CREATE TABLE posteriors (
    submission_id    INTEGER NOT NULL REFERENCES submissions (id) ON DELETE CASCADE,
    dataset_id       INTEGER NOT NULL REFERENCES datasets (id),
    content          BLOB    NOT NULL,
    reported_seconds REAL,
    PRIMARY KEY (submission_id, dataset_id)
);

-- Other files of an archive (per-step timings, convergence traces), kept as uploaded.
CREATE TABLE submission_files (
    submission_id INTEGER NOT NULL REFERENCES submissions (id) ON DELETE CASCADE,
    path          TEXT    NOT NULL,
    content       BLOB    NOT NULL,
    PRIMARY KEY (submission_id, path)
);

-- The scores of one posterior on one dataset.
CREATE TABLE evaluations (
    submission_id     INTEGER NOT NULL REFERENCES submissions (id) ON DELETE CASCADE,
    dataset_id        INTEGER NOT NULL REFERENCES datasets (id),
    -- The evaluator's Evaluation, exactly as `mapbench score --json` prints it.
    scores            TEXT    NOT NULL,
    -- chi2 <= (1 + eps) * chi2_optimum; NULL without an optimum.
    solved            INTEGER,
    -- Reported by the submitter (measured by the worker for baselines).
    seconds           REAL,
    evaluator_version TEXT    NOT NULL,
    created_at        INTEGER NOT NULL,
    PRIMARY KEY (submission_id, dataset_id)
);

-- The work queue. A job is claimed with a lease; an expired lease (a crashed
-- worker) makes it claimable again. Results and completion commit together.
CREATE TABLE jobs (
    id               INTEGER PRIMARY KEY AUTOINCREMENT,
    kind             TEXT    NOT NULL CHECK (kind IN ('prepare_dataset', 'score_submission')),
    dataset_id       INTEGER REFERENCES datasets (id),
    submission_id    INTEGER REFERENCES submissions (id) ON DELETE CASCADE,
    state            TEXT    NOT NULL DEFAULT 'queued' CHECK (state IN ('queued', 'running', 'done', 'failed')),
    attempts         INTEGER NOT NULL DEFAULT 0,
    run_after        INTEGER NOT NULL,
    lease_owner      TEXT,
    lease_expires_at INTEGER,
    last_error       TEXT,
    created_at       INTEGER NOT NULL,
    finished_at      INTEGER,
    CHECK ((kind = 'prepare_dataset') = (dataset_id IS NOT NULL)),
    CHECK ((kind = 'score_submission') = (submission_id IS NOT NULL))
);

CREATE INDEX jobs_by_state ON jobs (state, run_after);
CREATE INDEX jobs_by_dataset ON jobs (dataset_id);
CREATE INDEX jobs_by_submission ON jobs (submission_id);
CREATE INDEX evaluations_by_dataset ON evaluations (dataset_id);
CREATE INDEX datasets_by_suite ON datasets (suite_id, position);
CREATE INDEX submissions_by_suite ON submissions (suite_id, status);
