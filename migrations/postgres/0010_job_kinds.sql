-- Job kinds without a table change (issue 18): the kind is any word the
-- server knows (db::queue::JobKind), no longer a CHECK that lists them, and a
-- job has exactly one subject (a dataset, a submission or a challenge set)
-- whichever its kind, so that a new kind is code only. Never edit once landed.
ALTER TABLE jobs DROP CONSTRAINT jobs_kind_check;
ALTER TABLE jobs DROP CONSTRAINT jobs_check;
ALTER TABLE jobs DROP CONSTRAINT jobs_check1;
ALTER TABLE jobs DROP CONSTRAINT jobs_draw_check;
ALTER TABLE jobs ADD CONSTRAINT jobs_kind_check CHECK (kind <> '');
ALTER TABLE jobs ADD CONSTRAINT jobs_subject_check
    CHECK (num_nonnulls(dataset_id, submission_id, challenge_set_id) = 1);
