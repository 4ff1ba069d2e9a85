//! The batch runner: works pending batch items in submission order through
//! the worker pool (as many at a time as there are workers). An item's plan
//! and its "done" mark are written in one transaction, so a server stopped
//! mid-batch resumes at the first item without a plan — none lost, none
//! planned twice.

use super::App;
use super::auth::new_id;
use super::error::ApiError;
use super::planning::compute_waiting;
use crate::service::store::PendingItem;
use std::time::Duration;
use tokio::sync::watch;

/// How often the runner looks for work when nothing wakes it.
const POLL: Duration = Duration::from_secs(5);

/// Runs until `stop` turns true; items already started are finished first.
pub(crate) async fn run(app: App, mut stop: watch::Receiver<bool>) {
    loop {
        if *stop.borrow() {
            return;
        }
        let items = match app.store.pending_items(app.config.workers).await {
            Ok(items) => items,
            Err(e) => {
                tracing::error!(error = %e, "batch runner cannot read pending items");
                Vec::new()
            }
        };
        if items.is_empty() {
            tokio::select! {
                _ = app.batch_wake.notified() => {}
                _ = stop.changed() => {}
                _ = tokio::time::sleep(POLL) => {}
            }
            continue;
        }
        let handles: Vec<_> = items
            .into_iter()
            .map(|item| {
                let app = app.clone();
                tokio::spawn(async move { work(&app, item).await })
            })
            .collect();
        for handle in handles {
            if let Err(e) = handle.await {
                tracing::error!(error = %e, "batch item task failed");
            }
        }
    }
}

/// Plans one item and records the plan or the error.
async fn work(app: &App, item: PendingItem) {
    let planned = compute_waiting(app, item.request_json.clone()).await;
    let stored = match planned {
        Ok(plan_json) => app.store.finish_item(&item, &new_id("p"), &plan_json).await,
        // Shutting down: the item stays pending for the next start.
        Err(ApiError::Unavailable) => return,
        Err(e) => {
            let problem = e.problem().to_string();
            tracing::warn!(batch = %item.batch_id, position = item.position, %problem, "batch item failed");
            app.store.fail_item(&item, &problem).await
        }
    };
    if let Err(e) = stored {
        tracing::error!(error = %e, batch = %item.batch_id, position = item.position, "cannot store a batch item's outcome");
    }
}
