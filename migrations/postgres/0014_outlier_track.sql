-- The false-loop-closure track (issue 20), as migrations/0014 for SQLite. Never edit once landed.
ALTER TABLE submissions DROP CONSTRAINT submissions_baseline_check;
ALTER TABLE submissions ADD CONSTRAINT submissions_baseline_check
    CHECK (baseline IN ('initial', 'gauss-seidel', 'gn', 'lm', 'gn-wasi',
                        'huber', 'cauchy', 'dcs', 'gnc-tls',
                        'incremental-batch', 'incremental-naive', 'incremental-smoothing'));
ALTER TABLE suites ADD COLUMN outlier_epsilon DOUBLE PRECISION NOT NULL DEFAULT 0.1;
ALTER TABLE datasets ADD COLUMN outlier_ratio DOUBLE PRECISION;
ALTER TABLE datasets ADD COLUMN outlier_kind TEXT CHECK (outlier_kind IN ('random', 'local', 'group'));
