-- A counter that every change to what a leaderboard shows moves forward,
-- whichever process makes it (a worker, an import, the server), so that a
-- server may keep rendered pages until it moves. Never edit once landed.
CREATE TABLE revision (
    id INTEGER PRIMARY KEY CHECK (id = 1),
    n  INTEGER NOT NULL
);
INSERT INTO revision (id, n) VALUES (1, 0);

CREATE TRIGGER revision_evaluations_insert AFTER INSERT ON evaluations BEGIN UPDATE revision SET n = n + 1; END;
CREATE TRIGGER revision_evaluations_delete AFTER DELETE ON evaluations BEGIN UPDATE revision SET n = n + 1; END;
CREATE TRIGGER revision_submissions_insert AFTER INSERT ON submissions BEGIN UPDATE revision SET n = n + 1; END;
CREATE TRIGGER revision_submissions_update AFTER UPDATE ON submissions BEGIN UPDATE revision SET n = n + 1; END;
CREATE TRIGGER revision_submissions_delete AFTER DELETE ON submissions BEGIN UPDATE revision SET n = n + 1; END;
CREATE TRIGGER revision_datasets_insert AFTER INSERT ON datasets BEGIN UPDATE revision SET n = n + 1; END;
CREATE TRIGGER revision_datasets_update AFTER UPDATE ON datasets BEGIN UPDATE revision SET n = n + 1; END;
CREATE TRIGGER revision_suites_insert AFTER INSERT ON suites BEGIN UPDATE revision SET n = n + 1; END;
CREATE TRIGGER revision_suites_update AFTER UPDATE ON suites BEGIN UPDATE revision SET n = n + 1; END;
