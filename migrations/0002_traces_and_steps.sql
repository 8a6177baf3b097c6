-- Convergence traces and per-step timings (issue 5). Never edit once landed.

-- One scored snapshot of a convergence trace: a submitter's
-- <dataset>.trace/<file>.g2o, or one iteration of a baseline's solver (then
-- only chi2 is known).
CREATE TABLE trace_points (
    submission_id     INTEGER NOT NULL REFERENCES submissions (id) ON DELETE CASCADE,
    dataset_id        INTEGER NOT NULL REFERENCES datasets (id),
    seq               INTEGER NOT NULL,
    seconds           REAL    NOT NULL,
    chi2              REAL,
    mse_xy            REAL,
    mse_theta         REAL,
    mse_xy_optimum    REAL,
    mse_theta_optimum REAL,
    PRIMARY KEY (submission_id, dataset_id, seq)
);

-- The per-step wall times of an online method on one dataset, and their statistics.
CREATE TABLE step_timings (
    submission_id INTEGER NOT NULL REFERENCES submissions (id) ON DELETE CASCADE,
    dataset_id    INTEGER NOT NULL REFERENCES datasets (id),
    steps         INTEGER NOT NULL,
    total_seconds REAL    NOT NULL,
    mean_seconds  REAL    NOT NULL,
    max_seconds   REAL    NOT NULL,
    p99_seconds   REAL    NOT NULL,
    -- JSON array of every step's seconds, in step order (for the plots).
    seconds       TEXT    NOT NULL,
    PRIMARY KEY (submission_id, dataset_id)
);
