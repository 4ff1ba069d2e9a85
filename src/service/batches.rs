//! The batch runner: takes pending batch items in submission order (as many
//! at a time as there are workers) under a lease, renewed while it plans
//! them through the worker pool. An item's plan and its "done" mark are
//! written in one transaction, and only while the lease is still this
//! server's, so a server stopped or killed mid-batch leaves the item to the
//! next server that takes it — none lost, none planned twice. Replicas on
//! one PostgreSQL database share the queue this way.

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
    let announced = tokio::spawn(wake_on_announcements(app.clone()));
    work_until_stopped(&app, &mut stop).await;
    announced.abort();
}

/// Wakes the runner for every batch another replica stores (PostgreSQL);
/// without the announcements the runner still looks every `POLL`.
async fn wake_on_announcements(app: App) {
    let mut listener = match app.store.batch_listener().await {
        Ok(Some(listener)) => listener,
        Ok(None) => return,
        Err(e) => {
            tracing::warn!(error = %e, "cannot listen for batches; looking for them every {} s", POLL.as_secs());
            return;
        }
    };
    loop {
        match listener.recv().await {
            Ok(_) => app.batch_wake.notify_one(),
            Err(e) => {
                tracing::warn!(error = %e, "lost the batch announcements; listening again");
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        }
    }
}

async fn work_until_stopped(app: &App, stop: &mut watch::Receiver<bool>) {
    loop {
        if *stop.borrow() {
            return;
        }
        let items = match app.store.claim_items(&app.replica, app.config.batch_lease, app.config.workers).await {
            Ok(items) => items,
            Err(e) => {
                tracing::error!(error = %e, "batch runner cannot take pending items");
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

/// Plans one item, renewing its lease meanwhile, and records the plan or
/// the error.
async fn work(app: &App, item: PendingItem) {
    let lease = app.config.batch_lease;
    // Ends when the item is no longer this server's to plan.
    let renewing = async {
        loop {
            tokio::time::sleep(lease / 3).await;
            match app.store.renew_lease(&item, &app.replica, lease).await {
                Ok(true) => {}
                Ok(false) => return,
                Err(e) => tracing::warn!(error = %e, batch = %item.batch_id, position = item.position, "cannot renew a batch item's lease"),
            }
        }
    };
    let planned = tokio::select! {
        planned = compute_waiting(app, item.request_json.clone()) => planned,
        () = renewing => {
            tracing::info!(batch = %item.batch_id, position = item.position, "a batch item was cancelled or taken by another server; not planning it further");
            return;
        }
    };
    let (batch, position, replica) = (&item.batch_id, item.position, &app.replica);
    let stored = match planned {
        Ok(plan_json) => app.store.finish_item(&item, replica, &new_id("p"), &plan_json).await,
        // Shutting down: the item goes back to the queue, pending.
        Err(ApiError::Unavailable) => app.store.release_item(&item, replica).await.map(|()| true),
        Err(e) => {
            let problem = e.problem().to_string();
            tracing::warn!(%batch, position, %problem, "batch item failed");
            app.store.fail_item(&item, replica, &problem).await
        }
    };
    match stored {
        Ok(true) => {}
        // Cancelled meanwhile, or its lease ran out and another server took it.
        Ok(false) => tracing::info!(%batch, position, "a batch item was cancelled or taken by another server; its outcome is dropped"),
        Err(e) => tracing::error!(error = %e, %batch, position, "cannot store a batch item's outcome"),
    }
}
