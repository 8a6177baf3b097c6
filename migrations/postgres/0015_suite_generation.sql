-- Suites generated in the background (issue 20, section 6), as migrations/0015 for SQLite. Never edit once landed.
ALTER TABLE jobs ADD COLUMN suite_id BIGINT REFERENCES suites (id);
ALTER TABLE jobs DROP CONSTRAINT jobs_subject_check;
ALTER TABLE jobs ADD CONSTRAINT jobs_subject_check
    CHECK (num_nonnulls(dataset_id, submission_id, challenge_set_id, suite_id) = 1);
ALTER TABLE suites ADD COLUMN generator TEXT;
