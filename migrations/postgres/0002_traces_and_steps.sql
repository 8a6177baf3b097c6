-- Convergence traces and per-step timings, as migrations/0002 for SQLite. Never edit once landed.

CREATE TABLE trace_points (
    submission_id     BIGINT NOT NULL REFERENCES submissions (id) ON DELETE CASCADE,
    dataset_id        BIGINT NOT NULL REFERENCES datasets (id),
    seq               BIGINT NOT NULL,
    seconds           DOUBLE PRECISION NOT NULL,
    chi2              DOUBLE PRECISION,
    mse_xy            DOUBLE PRECISION,
    mse_theta         DOUBLE PRECISION,
    mse_xy_optimum    DOUBLE PRECISION,
    mse_theta_optimum DOUBLE PRECISION,
    PRIMARY KEY (submission_id, dataset_id, seq)
);

CREATE TABLE step_timings (
    submission_id BIGINT NOT NULL REFERENCES submissions (id) ON DELETE CASCADE,
    dataset_id    BIGINT NOT NULL REFERENCES datasets (id),
    steps         BIGINT NOT NULL,
    total_seconds DOUBLE PRECISION NOT NULL,
    mean_seconds  DOUBLE PRECISION NOT NULL,
    max_seconds   DOUBLE PRECISION NOT NULL,
    p99_seconds   DOUBLE PRECISION NOT NULL,
    seconds       TEXT   NOT NULL,
    PRIMARY KEY (submission_id, dataset_id)
);
