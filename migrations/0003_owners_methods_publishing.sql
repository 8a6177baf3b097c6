-- Owners, methods and publishing (issue 5). Never edit once landed.

-- Who owns tokens, methods and submissions. `mapbench token create --name
-- NAME` creates the account NAME when it does not exist.
CREATE TABLE accounts (
    id         INTEGER PRIMARY KEY,
    name       TEXT    NOT NULL UNIQUE,
    created_at INTEGER NOT NULL
);
INSERT INTO accounts (name, created_at) SELECT name, MIN(created_at) FROM tokens GROUP BY name;

-- Set for every token (ALTER TABLE cannot add a NOT NULL reference).
ALTER TABLE tokens ADD COLUMN account_id INTEGER REFERENCES accounts (id);
UPDATE tokens SET account_id = (SELECT a.id FROM accounts a WHERE a.name = tokens.name);

-- One account's name for one algorithm. Its page lists its submissions.
CREATE TABLE methods (
    id         INTEGER PRIMARY KEY,
    account_id INTEGER NOT NULL REFERENCES accounts (id),
    name       TEXT    NOT NULL,
    created_at INTEGER NOT NULL,
    UNIQUE (account_id, name)
);
INSERT INTO methods (account_id, name, created_at)
    SELECT t.account_id, s.method, MIN(s.created_at)
    FROM submissions s JOIN tokens t ON t.id = s.token_id
    WHERE s.baseline IS NULL
    GROUP BY t.account_id, s.method;

-- NULL for the baselines (the server's own rows).
ALTER TABLE submissions ADD COLUMN method_id INTEGER REFERENCES methods (id);
UPDATE submissions SET method_id = (
    SELECT m.id FROM methods m JOIN tokens t ON t.account_id = m.account_id
    WHERE t.id = submissions.token_id AND m.name = submissions.method
) WHERE baseline IS NULL;

-- How to cite the method, as the submitter gave it.
ALTER TABLE submissions ADD COLUMN bibtex TEXT;
-- Listed without its owner, paper, code and BibTeX, and left off its
-- method's public page (double-blind review).
ALTER TABLE submissions ADD COLUMN anonymous INTEGER NOT NULL DEFAULT 0;
-- When the owner published it; NULL while private. Anybody sees a submission
-- that is published and scored (status 'done'); its owner sees it always;
-- the baselines are public.
ALTER TABLE submissions ADD COLUMN published_at INTEGER;
-- Every submission made before this migration was public.
UPDATE submissions SET published_at = created_at WHERE baseline IS NULL;

CREATE INDEX submissions_by_method ON submissions (method_id);

-- Signed-in browsers. The cookie holds 256 random bits; the database holds
-- their SHA-256, as for tokens.
CREATE TABLE sessions (
    hash       TEXT    PRIMARY KEY,
    account_id INTEGER NOT NULL REFERENCES accounts (id),
    created_at INTEGER NOT NULL,
    expires_at INTEGER NOT NULL
);
