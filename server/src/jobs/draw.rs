//! Generating datasets in a worker: a challenge participant's instance set,
//! and a planned suite's next batch.

use tracing::{info, warn};

use super::{JobError, Worker};
use crate::db::queue::Claim;

impl Worker {
    /// Draws a challenge participant's instances (the worker writes their truth).
    pub(super) async fn draw_instances(&self, claim: &Claim, set_id: i64) -> Result<(), JobError> {
        info!(job = claim.job_id, set = set_id, "drawing a participant's challenge instances");
        // Its generation runs on the blocking pool: in this worker's CPU slot.
        let _slot = self.lanes.slot().await?;
        match crate::app::challenges::draw(&self.pool, &self.paths, claim, set_id).await {
            Ok(true) => {
                info!(job = claim.job_id, set = set_id, "instances drawn: their preparation is queued");
                Ok(())
            }
            Ok(false) => {
                warn!(job = claim.job_id, "lease lost before commit: the instances were not stored");
                Ok(())
            }
            Err(e) => Err(JobError::Internal(format!("drawing instances: {e:#}"))),
        }
    }
}

impl Worker {
    /// Generates the next batch of a planned suite's datasets (`app::planned`).
    pub(super) async fn fill_suite(&self, claim: &Claim, suite_id: i64) -> Result<(), JobError> {
        let _slot = self.lanes.slot().await?;
        match crate::app::planned::fill(&self.pool, &self.paths, claim, suite_id).await {
            Ok(Some(f)) => {
                info!(job = claim.job_id, suite = suite_id, added = f.added, missing = f.missing, "suite filled in");
                Ok(())
            }
            Ok(None) => {
                warn!(job = claim.job_id, "lease lost before commit: no datasets were stored");
                Ok(())
            }
            Err(e) => Err(JobError::Internal(format!("generating the suite's datasets: {e:#}"))),
        }
    }
}
