-- Code submissions (issue 9), as migrations/0008_code_submissions.sql. Never edit once landed.
ALTER TABLE submissions DROP CONSTRAINT submissions_baseline_check;
ALTER TABLE submissions ADD CONSTRAINT submissions_baseline_check
    CHECK (baseline IN ('initial', 'gauss-seidel', 'gn', 'lm', 'gn-wasi'));
ALTER TABLE submissions ADD COLUMN kind TEXT NOT NULL DEFAULT 'files' CHECK (kind IN ('files', 'code'));

ALTER TABLE suites ADD COLUMN accepts TEXT NOT NULL DEFAULT 'files' CHECK (accepts IN ('files', 'code', 'both'));
ALTER TABLE suites ADD COLUMN problems_hidden BOOLEAN NOT NULL DEFAULT FALSE;
ALTER TABLE suites ADD CONSTRAINT suites_problems_hidden_check CHECK (NOT problems_hidden OR accepts = 'code');

ALTER TABLE evaluations ADD COLUMN timed_by TEXT NOT NULL DEFAULT 'submitter'
    CHECK (timed_by IN ('submitter', 'server', 'sandbox'));
UPDATE evaluations SET timed_by = 'server'
    WHERE submission_id IN (SELECT id FROM submissions WHERE baseline IS NOT NULL);

CREATE TABLE code_runs (
    submission_id BIGINT           NOT NULL REFERENCES submissions (id) ON DELETE CASCADE,
    dataset_id    BIGINT           NOT NULL REFERENCES datasets (id),
    seconds       DOUBLE PRECISION NOT NULL,
    error         TEXT,
    log           TEXT             NOT NULL,
    created_at    BIGINT           NOT NULL,
    PRIMARY KEY (submission_id, dataset_id)
);
