-- The online track (issue 21). Never edit once landed.
--
-- A suite may be online: its datasets are fed to modules a step at a time
-- (ONLINE.md) and every step is timed by the server. A step timing says who
-- timed it (a submitter's `<dataset>.steps.csv`, or the sandbox), and a trace
-- point of an online run says after which step its estimate was asked for.
ALTER TABLE suites ADD COLUMN online INTEGER NOT NULL DEFAULT 0 CHECK (online = 0 OR accepts = 'code');
ALTER TABLE step_timings ADD COLUMN timed_by TEXT NOT NULL DEFAULT 'submitter'
    CHECK (timed_by IN ('submitter', 'server', 'sandbox'));
ALTER TABLE trace_points ADD COLUMN step INTEGER;
