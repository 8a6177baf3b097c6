-- The revision counter that every change to what a leaderboard shows moves
-- forward, as migrations/0005 for SQLite; here one trigger per statement
-- rather than per row. Never edit once landed.
CREATE TABLE revision (
    id BIGINT PRIMARY KEY CHECK (id = 1),
    n  BIGINT NOT NULL
);
INSERT INTO revision (id, n) VALUES (1, 0);

CREATE FUNCTION bump_revision() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
    UPDATE revision SET n = n + 1 WHERE id = 1;
    RETURN NULL;
END
$$;

CREATE TRIGGER revision_evaluations AFTER INSERT OR DELETE ON evaluations
    FOR EACH STATEMENT EXECUTE FUNCTION bump_revision();
CREATE TRIGGER revision_submissions AFTER INSERT OR UPDATE OR DELETE ON submissions
    FOR EACH STATEMENT EXECUTE FUNCTION bump_revision();
CREATE TRIGGER revision_datasets AFTER INSERT OR UPDATE ON datasets
    FOR EACH STATEMENT EXECUTE FUNCTION bump_revision();
CREATE TRIGGER revision_suites AFTER INSERT OR UPDATE ON suites
    FOR EACH STATEMENT EXECUTE FUNCTION bump_revision();
