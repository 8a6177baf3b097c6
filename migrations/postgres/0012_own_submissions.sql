-- Content hashes and the quota places of deleted submissions, as
-- migrations/0012 for SQLite.
ALTER TABLE submissions ADD COLUMN content_sha256 TEXT;
CREATE INDEX submissions_by_content ON submissions (content_sha256);

CREATE TABLE spent_quota (
    account_id BIGINT NOT NULL REFERENCES accounts (id),
    suite_id   BIGINT NOT NULL REFERENCES suites (id),
    created_at BIGINT NOT NULL
);
CREATE INDEX spent_quota_by_account ON spent_quota (account_id, suite_id, created_at);
