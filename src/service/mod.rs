//! The HTTP service (`velopace serve`): the outer shell around the pure
//! core. Riders, courses, plans, cue schedules and batches over a JSON API
//! (the document in `openapi/`), stored in SQLite or PostgreSQL, with the
//! engine run on a bounded worker pool.

pub mod accounts;
pub mod auth;
pub(crate) mod batches;
pub mod connections;
mod course_records;
pub(crate) mod error;
pub mod limits;
pub(crate) mod metrics;
pub(crate) mod planning;
mod routes;
pub mod schema;
pub mod store;
pub(crate) mod views;
pub(crate) mod workers;

use axum::Router;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{Notify, watch};

pub use accounts::{AccountError, create_account};
pub use limits::{BODY_LIMIT_BYTES, name_problem};
pub use routes::OPENAPI_JSON;

/// How the service runs.
#[derive(Debug, Clone)]
pub struct Config {
    /// A SQLite file or a PostgreSQL URL.
    pub database: store::Database,
    /// The database connections kept, and PostgreSQL's statement timeout.
    pub pooling: store::Pooling,
    /// Worker threads for the engine.
    pub workers: usize,
    /// Plans that may wait for a worker before requests get 503.
    pub queue: usize,
    /// A plan still running after this is cancelled.
    pub plan_time_limit: Duration,
    /// How long a batch item stays this server's after its last renewal
    /// (renewed every third of it while it plans): a server that dies
    /// holding items gives them up to the other replicas after this.
    pub batch_lease: Duration,
    /// A request body still arriving after this is refused (408).
    pub body_deadline: Duration,
    /// When set, `/metrics` answers only `Authorization: Bearer` this.
    pub metrics_key: Option<String>,
    /// Browser origins (`https://app.example.com`, or `*` for any) allowed to
    /// call the API from another origin; none by default (CORS off).
    pub cors_origins: Vec<String>,
}

impl Config {
    /// The defaults of `velopace serve` for a database (a SQLite file's
    /// path, or a [`store::Database`]).
    pub fn new(database: impl Into<store::Database>) -> Self {
        Self {
            database: database.into(),
            pooling: store::Pooling::default(),
            workers: std::thread::available_parallelism().map_or(1, usize::from),
            queue: 32,
            plan_time_limit: Duration::from_secs(60),
            batch_lease: Duration::from_secs(30),
            body_deadline: Duration::from_secs(60),
            metrics_key: None,
            cors_origins: Vec::new(),
        }
    }
}

/// What every handler shares.
#[derive(Clone)]
pub struct App(Arc<Inner>);

pub struct Inner {
    pub(crate) store: store::Store,
    pub(crate) pool: workers::Pool,
    pub(crate) metrics: metrics::Metrics,
    pub config: Config,
    /// Wakes the batch runner when a batch arrives.
    pub(crate) batch_wake: Notify,
    /// This server's name on the batch items it holds (new at every start).
    pub(crate) replica: String,
}

impl std::ops::Deref for App {
    type Target = Inner;
    fn deref(&self) -> &Inner {
        &self.0
    }
}

/// A running service: its state, router and batch runner.
pub struct Service {
    pub app: App,
    /// On a first start (no key in the database): the key made for the
    /// first account, and the bundled courses imported for it (name, id).
    pub first_key: Option<(String, Vec<(String, String)>)>,
    stop: watch::Sender<bool>,
    runner: tokio::task::JoinHandle<()>,
}

/// Why the service could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// A setting is not one the service can run with (the message names it).
    #[error("{0}")]
    Setting(String),
    /// The database could not be opened, checked or migrated.
    #[error("cannot open {path}: {source}")]
    Database { path: String, source: sqlx::Error },
    /// The first account could not be made.
    #[error("cannot make the first account: {0}")]
    FirstAccount(#[from] accounts::AccountError),
}

impl Service {
    /// Opens the database, starts the workers and the batch runner.
    pub async fn start(config: Config) -> Result<Self, StartError> {
        routes::check_cors_origins(&config.cors_origins).map_err(StartError::Setting)?;
        let database = |source| StartError::Database { path: config.database.to_string(), source };
        let store = store::Store::connect_with(&config.database, config.pooling).await.map_err(database)?;
        store.release_items_of_an_earlier_server().await.map_err(database)?;
        let first_start = store.begin_first_start().await.map_err(database)?;
        let first_key = match store.key_count().await.map_err(database)? {
            0 => Some(create_account(&store, "default").await.map_err(StartError::FirstAccount)),
            _ => None,
        };
        store.end_first_start(first_start).await;
        let first_key = first_key.transpose()?;
        let app = App(Arc::new(Inner {
            store,
            pool: workers::Pool::new(config.workers, config.queue),
            metrics: metrics::Metrics::default(),
            config,
            batch_wake: Notify::new(),
            replica: auth::new_id("s"),
        }));
        let (stop, stopped) = watch::channel(false);
        let runner = tokio::spawn(batches::run(app.clone(), stopped));
        Ok(Self { app, first_key, stop, runner })
    }

    /// This server's name on the batch items it holds (`claimed_by`).
    pub fn replica(&self) -> &str {
        &self.app.replica
    }

    /// The HTTP API.
    pub fn router(&self) -> Router {
        routes::router(self.app.clone())
    }

    /// Stops taking batch items, finishes the ones in progress and every
    /// queued plan, then closes the database.
    pub async fn shutdown(self) {
        let _ = self.stop.send(true);
        let _ = self.runner.await;
        let app = self.app.clone();
        let _ = tokio::task::spawn_blocking(move || app.pool.shutdown()).await;
        self.app.store.close().await;
    }
}
