-- Accounts with passwords and roles, submission quotas, the one-parameter-set
-- rule and moderation (issue 6). Never edit once landed.

-- An argon2 PHC string; NULL for an account that signs in with tokens only
-- (one made by `mapbench token create`).
ALTER TABLE accounts ADD COLUMN password_hash TEXT;
-- Granted by `mapbench admin grant NAME`: hides, deletes and re-runs submissions.
ALTER TABLE accounts ADD COLUMN admin INTEGER NOT NULL DEFAULT 0;

-- What the owner calls a token ("laptop", "CI"), shown when listing tokens.
ALTER TABLE tokens ADD COLUMN label TEXT NOT NULL DEFAULT '';

-- Anti-tuning: on a suite with hidden truth an account may make at most
-- quota_count submissions per quota_hours (submissions that fail on the
-- server's side do not count). Suites without hidden truth are unlimited.
ALTER TABLE suites ADD COLUMN quota_count INTEGER NOT NULL DEFAULT 3;
ALTER TABLE suites ADD COLUMN quota_hours REAL NOT NULL DEFAULT 72;

-- The submitter declares one parameter set for every dataset of the suite;
-- only such submissions are ranked. Earlier submissions were made under the
-- same rule (the form and the docs asked for it), and the baselines use one.
ALTER TABLE submissions ADD COLUMN same_parameters INTEGER NOT NULL DEFAULT 0;
UPDATE submissions SET same_parameters = 1;
-- Hidden by an admin: shown to admins only, ranked nowhere, its owner told why.
ALTER TABLE submissions ADD COLUMN hidden_at INTEGER;
ALTER TABLE submissions ADD COLUMN hidden_reason TEXT;
