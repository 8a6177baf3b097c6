-- The online track (issue 21), as migrations/0016 for SQLite. Never edit once landed.
ALTER TABLE suites ADD COLUMN online BOOLEAN NOT NULL DEFAULT FALSE;
ALTER TABLE suites ADD CONSTRAINT suites_online_check CHECK (NOT online OR accepts = 'code');
ALTER TABLE step_timings ADD COLUMN timed_by TEXT NOT NULL DEFAULT 'submitter'
    CHECK (timed_by IN ('submitter', 'server', 'sandbox'));
ALTER TABLE trace_points ADD COLUMN step BIGINT;
