//! Drawing a challenge participant's instance set.

use tracing::{info, warn};

use super::{JobError, Worker};
use crate::db::queue::Claim;

impl Worker {
    /// Draws a challenge participant's instances (the worker writes their truth).
    pub(super) async fn draw_instances(&self, claim: &Claim, set_id: i64) -> Result<(), JobError> {
        info!(job = claim.job_id, set = set_id, "drawing a participant's challenge instances");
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
