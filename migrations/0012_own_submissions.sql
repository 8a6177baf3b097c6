-- Own submissions (issue 19). Never edit once landed.
--
-- The sha256 of what a submission uploaded (its posteriors in dataset order,
-- or its module), so that uploading the same again is refused: it would take
-- a quota place and rank twice. NULL for the baselines and for submissions
-- made before this migration.
ALTER TABLE submissions ADD COLUMN content_sha256 TEXT;
CREATE INDEX submissions_by_content ON submissions (content_sha256);

-- An owner may delete a private submission of theirs. The quota place it
-- took stays taken until it leaves the window, as if it were still there:
-- deleting and submitting again is no way round a quota.
CREATE TABLE spent_quota (
    account_id INTEGER NOT NULL REFERENCES accounts (id),
    suite_id   INTEGER NOT NULL REFERENCES suites (id),
    created_at INTEGER NOT NULL
);
CREATE INDEX spent_quota_by_account ON spent_quota (account_id, suite_id, created_at);
