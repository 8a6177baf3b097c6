-- Challenge suites, as migrations/0007 for SQLite. Never edit once landed.
ALTER TABLE suites DROP CONSTRAINT suites_kind_check;
ALTER TABLE suites ADD CONSTRAINT suites_kind_check CHECK (kind IN ('standard', 'robustness', 'challenge'));

CREATE TABLE challenges (
    suite_id       BIGINT PRIMARY KEY REFERENCES suites (id),
    generator      TEXT   NOT NULL,
    instances      BIGINT NOT NULL CHECK (instances > 0),
    deadline_hours DOUBLE PRECISION NOT NULL CHECK (deadline_hours > 0)
);

CREATE TABLE challenge_sets (
    suite_id    BIGINT NOT NULL REFERENCES suites (id),
    account_id  BIGINT NOT NULL REFERENCES accounts (id),
    issued_at   BIGINT NOT NULL,
    deadline_at BIGINT NOT NULL,
    PRIMARY KEY (suite_id, account_id)
);

ALTER TABLE datasets ADD COLUMN account_id BIGINT REFERENCES accounts (id);
CREATE INDEX datasets_by_account ON datasets (account_id);
