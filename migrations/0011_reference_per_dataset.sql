-- Times that compare (issue 19). Never edit once landed.
--
-- A submitter may time the reference solver on every dataset, not only the
-- first: `meta.reference_timings`, as given (a JSON object, dataset slug ->
-- seconds); NULL when not given.
ALTER TABLE submissions ADD COLUMN reference_timings TEXT;

-- The initial estimate solves nothing, so it has no time (it was stored as
-- 0 seconds, which ranked it first by time).
UPDATE evaluations SET seconds = NULL
    WHERE submission_id IN (SELECT id FROM submissions WHERE baseline = 'initial');
