//! Storage (sqlx, runtime queries) on SQLite — the embedded default: WAL,
//! a busy timeout and foreign keys on every connection — or PostgreSQL,
//! chosen by the database's URL. Both take the schema of their own
//! `migrations/` directory on open and the same statements (`$N`
//! placeholders, portable SQL), so they give the same answers. Every read
//! and write is scoped to an account: another account's ids are simply not
//! found.

use sqlx::Connection;
use sqlx::QueryBuilder;
use sqlx::postgres::{PgConnectOptions, PgConnection, PgListener, PgPool, PgPoolOptions};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous};
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;

/// How long a SQLite connection waits for a lock before giving up.
const BUSY_TIMEOUT: Duration = Duration::from_secs(10);
/// How long a request waits for a free connection before failing.
const ACQUIRE_TIMEOUT: Duration = Duration::from_secs(30);
/// How long readiness waits for the database to answer.
const PING_TIMEOUT: Duration = Duration::from_secs(2);

/// How a server uses its database's connections.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pooling {
    /// Connections kept open at most.
    pub max_connections: u32,
    /// A PostgreSQL statement still running after this is cancelled by the
    /// database (every statement here is a key lookup, a page or a few rows).
    pub statement_timeout: Duration,
}

impl Default for Pooling {
    fn default() -> Self {
        Self { max_connections: 8, statement_timeout: Duration::from_secs(30) }
    }
}

/// Where the service keeps its data: a SQLite file, or a PostgreSQL
/// database by URL.
#[derive(Clone, PartialEq, Eq)]
pub enum Database {
    Sqlite(PathBuf),
    /// A `postgres://` (or `postgresql://`) URL.
    Postgres(String),
}

impl Database {
    /// A `postgres://` or `postgresql://` URL is PostgreSQL; anything else
    /// is a SQLite file's path (a `sqlite:` or `sqlite://` prefix is taken
    /// off).
    pub fn parse(s: &str) -> Self {
        if s.starts_with("postgres://") || s.starts_with("postgresql://") {
            return Self::Postgres(s.to_owned());
        }
        Self::Sqlite(PathBuf::from(s.strip_prefix("sqlite://").or_else(|| s.strip_prefix("sqlite:")).unwrap_or(s)))
    }
}

/// The path, or the URL without its password (for logs and errors).
impl fmt::Display for Database {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Sqlite(path) => write!(f, "{}", path.display()),
            Self::Postgres(url) => write!(f, "{}", without_password(url)),
        }
    }
}

impl fmt::Debug for Database {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Database({self})")
    }
}

impl From<PathBuf> for Database {
    fn from(path: PathBuf) -> Self {
        Self::Sqlite(path)
    }
}

impl From<&Path> for Database {
    fn from(path: &Path) -> Self {
        Self::Sqlite(path.to_owned())
    }
}

impl From<&PathBuf> for Database {
    fn from(path: &PathBuf) -> Self {
        Self::Sqlite(path.clone())
    }
}

/// `scheme://user:secret@host/db?…` as `scheme://user:***@host/db?…`, and
/// a `password=` query parameter as `password=***`.
fn without_password(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else { return url.to_owned() };
    let (address, query) = rest.split_once('?').map_or((rest, None), |(a, q)| (a, Some(q)));
    let (authority, path) = address.split_once('/').map_or((address, None), |(a, p)| (a, Some(p)));
    let mut shown = format!("{scheme}://");
    match authority.rsplit_once('@') {
        Some((user_info, host)) => match user_info.split_once(':') {
            Some((user, _)) => shown.push_str(&format!("{user}:***@{host}")),
            None => shown.push_str(authority),
        },
        None => shown.push_str(authority),
    }
    if let Some(path) = path {
        shown.push('/');
        shown.push_str(path);
    }
    if let Some(query) = query {
        let masked: Vec<String> = query
            .split('&')
            .map(|pair| match pair.split_once('=') {
                Some((name, _)) if name.eq_ignore_ascii_case("password") => format!("{name}=***"),
                _ => pair.to_owned(),
            })
            .collect();
        shown.push('?');
        shown.push_str(&masked.join("&"));
    }
    shown
}

/// The PostgreSQL channel on which a stored batch is announced, so that
/// every replica's runner wakes for it.
const BATCH_CHANNEL: &str = "velopace_batches";

/// The advisory lock key of a first start ("velo" in ASCII).
const FIRST_START_LOCK: i64 = 0x7665_6c6f;

/// The first-start lock, while held (see [`Store::begin_first_start`]):
/// the connection whose session holds it, dropped or closed to free it.
pub(crate) struct FirstStart(Option<PgConnection>);

/// A connection pool of either backend.
#[derive(Clone)]
enum Pool {
    Sqlite(SqlitePool),
    Postgres(PgPool),
}

/// The database handle (cheap to clone).
#[derive(Clone)]
pub struct Store {
    pool: Pool,
}

/// Runs `$body` with `$pool` bound to the store's pool, once typed for each
/// backend: the statement text and binds are written once.
macro_rules! on_pool {
    ($store:expr, $pool:ident => $body:expr) => {
        match &$store.pool {
            Pool::Sqlite($pool) => $body,
            Pool::Postgres($pool) => $body,
        }
    };
}

/// A stored rider: its id, name, document, default limits and creation time.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct Record {
    pub(crate) id: String,
    pub name: String,
    pub(crate) json: String,
    pub(crate) limits_json: Option<String>,
    pub(crate) created_at: String,
}

/// Where a page of a list starts: after this (created_at, id).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct After {
    pub(crate) created_at: String,
    pub(crate) id: String,
}

/// A page of a list: at most `limit` rows after `after`.
#[derive(Debug, Clone)]
pub struct Page {
    pub limit: u32,
    pub after: Option<After>,
}

/// Which of an account's plans a list shows.
#[derive(Debug, Clone, Default)]
pub(crate) struct PlanFilter {
    pub(crate) rider_id: Option<String>,
    pub(crate) course_id: Option<String>,
    /// Created at or after this time (RFC 3339, UTC).
    pub(crate) created_from: Option<String>,
    /// Created before this time.
    pub(crate) created_before: Option<String>,
}

/// A plan about to be stored, with the stored rider and course it named.
#[derive(Debug, Clone)]
pub(crate) struct NewPlan<'a> {
    pub(crate) id: &'a str,
    pub(crate) request_json: &'a str,
    pub(crate) plan_json: &'a str,
    pub(crate) rider_id: Option<&'a str>,
    pub(crate) course_id: Option<&'a str>,
}

/// A batch as lists show it: its item counts by status.
#[derive(Debug, Clone, sqlx::FromRow)]
pub(crate) struct BatchRecord {
    pub(crate) id: String,
    pub(crate) created_at: String,
    pub(crate) total: i64,
    pub(crate) done: i64,
    pub(crate) failed: i64,
    pub(crate) cancelled: i64,
    pub(crate) pending: i64,
}

/// What revoking a key did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyRevocation {
    Revoked,
    NotFound,
    /// The account's only key is kept.
    LastKey,
}

/// An API key as its account sees it (never the key itself).
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct KeyRecord {
    pub(crate) id: i64,
    pub(crate) name: String,
    pub(crate) created_at: String,
}

/// A key with the account that holds it (the operator's view).
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct AccountKey {
    pub account_id: i64,
    pub account_name: String,
    pub id: i64,
    pub name: String,
    pub created_at: String,
}

/// A stored course with its source format and summary.
#[derive(Debug, Clone, sqlx::FromRow)]
pub(crate) struct CourseRecord {
    pub(crate) id: String,
    pub(crate) name: String,
    pub(crate) source: String,
    pub(crate) course_json: String,
    pub(crate) summary_json: String,
    pub(crate) created_at: String,
}

/// A stored ride: its name, format and summary (the file is read apart).
#[derive(Debug, Clone, sqlx::FromRow)]
pub(crate) struct RideRecord {
    pub(crate) id: String,
    pub(crate) name: String,
    pub(crate) source: String,
    pub(crate) summary_json: String,
    pub(crate) created_at: String,
}

/// A stored plan (lists leave `plan_json` empty).
#[derive(Debug, Clone, sqlx::FromRow)]
pub(crate) struct PlanRecord {
    pub(crate) id: String,
    pub(crate) plan_json: String,
    pub(crate) created_at: String,
    pub(crate) rider_id: Option<String>,
    pub(crate) course_id: Option<String>,
    pub(crate) strategy: Option<String>,
    pub(crate) predicted_time_s: Option<f64>,
    pub(crate) summary_json: Option<String>,
}

/// One item of a batch and where it stands.
#[derive(Debug, Clone, sqlx::FromRow)]
pub(crate) struct ItemRecord {
    pub(crate) position: i64,
    pub(crate) status: String,
    pub(crate) plan_id: Option<String>,
    pub(crate) error_json: Option<String>,
}

/// A pending batch item, with what the runner needs to work it.
#[derive(Debug, Clone, sqlx::FromRow)]
pub(crate) struct PendingItem {
    pub(crate) batch_id: String,
    pub(crate) position: i64,
    pub(crate) account_id: i64,
    pub(crate) request_json: String,
    pub(crate) rider_id: Option<String>,
    pub(crate) course_id: Option<String>,
}

/// Appends the keyset condition and order of a page: rows after `page.after`
/// in `(created_at, id)` order, newest first when `newest_first`, and one
/// row more than the limit (its presence says there is a next page).
fn paged<DB: sqlx::Database>(query: &mut QueryBuilder<DB>, page: &Page, newest_first: bool)
where
    String: for<'t> sqlx::Encode<'t, DB> + sqlx::Type<DB>,
    i64: for<'t> sqlx::Encode<'t, DB> + sqlx::Type<DB>,
{
    let (cmp, order) = if newest_first { ("<", "DESC") } else { (">", "ASC") };
    if let Some(after) = &page.after {
        query.push(format!(" AND (created_at {cmp} ")).push_bind(after.created_at.clone());
        query.push(" OR (created_at = ").push_bind(after.created_at.clone()).push(format!(" AND id {cmp} ")).push_bind(after.id.clone());
        query.push("))");
    }
    query.push(format!(" ORDER BY created_at {order}, id {order} LIMIT ")).push_bind(i64::from(page.limit) + 1);
}

/// What lists show of a plan, taken from its document: strategy, predicted
/// time and summary (as JSON text).
struct PlanFacts {
    strategy: Option<String>,
    predicted_time_s: Option<f64>,
    summary_json: Option<String>,
}

impl PlanFacts {
    fn of(plan_json: &str) -> Self {
        let plan: serde_json::Value = serde_json::from_str(plan_json).unwrap_or_default();
        Self {
            strategy: plan.get("strategy").and_then(|v| v.as_str()).map(str::to_owned),
            predicted_time_s: plan.get("predicted_time_s").and_then(serde_json::Value::as_f64),
            summary_json: plan.get("summary").filter(|v| !v.is_null()).map(|v| v.to_string()),
        }
    }
}

/// Inserts a plan with the facts lists show, through `$executor` (a pool
/// or a transaction of either backend).
macro_rules! insert_plan {
    ($executor:expr, $account:expr, $plan:expr) => {{
        let plan: &NewPlan<'_> = $plan;
        let facts = PlanFacts::of(plan.plan_json);
        sqlx::query(
            "INSERT INTO plans (id, account_id, request_json, plan_json, rider_id, course_id, strategy, predicted_time_s, summary_json) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9)",
        )
        .bind(plan.id)
        .bind($account)
        .bind(plan.request_json)
        .bind(plan.plan_json)
        .bind(plan.rider_id)
        .bind(plan.course_id)
        .bind(facts.strategy)
        .bind(facts.predicted_time_s)
        .bind(facts.summary_json)
        .execute($executor)
        .await
        .map(|_| ())
    }};
}

/// Milliseconds since 1970 by the database's clock, which every replica
/// shares (their own clocks may differ).
macro_rules! sqlite_now_ms {
    () => {
        "CAST((julianday('now') - 2440587.5) * 86400000.0 AS INTEGER)"
    };
}

macro_rules! postgres_now_ms {
    () => {
        "CAST(EXTRACT(EPOCH FROM clock_timestamp()) * 1000 AS BIGINT)"
    };
}

/// The pending items no one holds, oldest batch and item first, with the
/// clock `$now` and the row lock `$lock`.
macro_rules! claimable {
    ($now:expr, $lock:expr) => {
        concat!(
            "SELECT i.batch_id, i.position, b.account_id, i.request_json, i.rider_id, i.course_id \
             FROM batch_items i JOIN batches b ON b.id = i.batch_id \
             WHERE i.status = 'pending' AND (i.lease_expires_ms IS NULL OR i.lease_expires_ms < ",
            $now,
            ") ORDER BY b.created_at, b.id, i.position LIMIT $1",
            $lock
        )
    };
}

/// An item taken by a replica ($1) for a lease ($2 ms).
macro_rules! claim {
    ($now:expr) => {
        concat!("UPDATE batch_items SET claimed_by = $1, lease_expires_ms = ", $now, " + $2 WHERE batch_id = $3 AND position = $4")
    };
}

/// A lease extended by $1 ms from now, if the replica ($4) still holds it.
macro_rules! renew {
    ($now:expr) => {
        concat!(
            "UPDATE batch_items SET lease_expires_ms = ",
            $now,
            " + $1 WHERE batch_id = $2 AND position = $3 AND claimed_by = $4 AND status = 'pending'"
        )
    };
}

/// Whether `text` can name a stored row: PostgreSQL's text cannot hold NUL
/// (it refuses the statement), so such a string names nothing, on either
/// backend alike.
pub(crate) fn can_name_a_row(text: &str) -> bool {
    !text.contains('\0')
}

/// A lease in whole milliseconds, at least one.
fn lease_ms(lease: Duration) -> i64 {
    i64::try_from(lease.as_millis()).unwrap_or(i64::MAX).max(1)
}

impl Store {
    /// Opens the service's database with the default [`Pooling`].
    pub async fn connect(database: &Database) -> Result<Self, sqlx::Error> {
        Self::connect_with(database, Pooling::default()).await
    }

    /// Opens the service's database: [`Store::open`] for a SQLite file,
    /// [`Store::open_postgres`] for a PostgreSQL URL.
    pub async fn connect_with(database: &Database, pooling: Pooling) -> Result<Self, sqlx::Error> {
        match database {
            Database::Sqlite(path) => Self::open_with(path, pooling).await,
            Database::Postgres(url) => Self::open_postgres(url, pooling).await,
        }
    }

    /// Opens (creating if missing) the SQLite file, checks it and applies
    /// the migrations. A file that fails SQLite's `quick_check` is refused
    /// (a damaged file, or one whose `-wal` was deleted mid-write) rather
    /// than served half-right.
    pub async fn open(path: &Path) -> Result<Self, sqlx::Error> {
        Self::open_with(path, Pooling::default()).await
    }

    async fn open_with(path: &Path, pooling: Pooling) -> Result<Self, sqlx::Error> {
        let options = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .busy_timeout(BUSY_TIMEOUT)
            .foreign_keys(true);
        let pool = SqlitePoolOptions::new()
            .max_connections(pooling.max_connections)
            .acquire_timeout(ACQUIRE_TIMEOUT)
            .connect_with(options)
            .await?;
        let check: Vec<String> = sqlx::query_scalar("PRAGMA quick_check").fetch_all(&pool).await?;
        if check != ["ok"] {
            pool.close().await;
            return Err(sqlx::Error::Configuration(format!("the database fails its integrity check: {}", check.join("; ")).into()));
        }
        sqlx::migrate!("migrations/sqlite").run(&pool).await?;
        Ok(Self { pool: Pool::Sqlite(pool) })
    }

    /// Connects to a PostgreSQL database by URL and applies the migrations
    /// (under the migrator's advisory lock, so replicas starting together
    /// migrate once). Every connection has the database cancel statements
    /// that run past `pooling.statement_timeout`.
    pub async fn open_postgres(url: &str, pooling: Pooling) -> Result<Self, sqlx::Error> {
        let options = PgConnectOptions::from_str(url)?;
        // Migrations run on a connection of their own, without the timeout:
        // the migrator waits on its lock while another replica migrates.
        let mut migrating = PgConnection::connect_with(&options).await?;
        sqlx::migrate!("migrations/postgres").run(&mut migrating).await?;
        migrating.close().await?;
        let timeout_ms = pooling.statement_timeout.as_millis().max(1).to_string();
        let timed = options.options([("statement_timeout", timeout_ms.as_str())]);
        let pool =
            PgPoolOptions::new().max_connections(pooling.max_connections).acquire_timeout(ACQUIRE_TIMEOUT).connect_with(timed).await?;
        Ok(Self { pool: Pool::Postgres(pool) })
    }

    /// Closes every connection. On SQLite it first copies every committed
    /// write from the WAL into the database file and empties the WAL: a
    /// stopped server's database is the one file.
    pub async fn close(&self) {
        match &self.pool {
            Pool::Sqlite(pool) => {
                if let Err(e) = sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)").execute(pool).await {
                    tracing::warn!(error = %e, "cannot checkpoint the WAL");
                }
                pool.close().await;
            }
            Pool::Postgres(pool) => pool.close().await,
        }
    }

    /// Holds PostgreSQL's advisory lock for the first start (a key made
    /// for an empty database) until [`Store::end_first_start`]: replicas
    /// started together on an empty database make one account, not one
    /// each. A server that dies holding it frees it with its connection.
    /// Nothing to hold on SQLite, which one server owns.
    pub(crate) async fn begin_first_start(&self) -> Result<FirstStart, sqlx::Error> {
        match &self.pool {
            Pool::Sqlite(_) => Ok(FirstStart(None)),
            Pool::Postgres(pool) => {
                // A connection of its own, outside the pool and without the
                // statement timeout: the pool stays whole for the first
                // start's own writes, and the wait for the lock is unbounded.
                let options = (*pool.connect_options()).clone().options([("statement_timeout", "0")]);
                let mut connection = PgConnection::connect_with(&options).await?;
                sqlx::query("SELECT pg_advisory_lock($1)").bind(FIRST_START_LOCK).execute(&mut connection).await?;
                Ok(FirstStart(Some(connection)))
            }
        }
    }

    /// Lets the next replica's first start go on.
    pub(crate) async fn end_first_start(&self, held: FirstStart) {
        // Closing the connection ends its session and so its lock.
        if let Some(connection) = held.0
            && let Err(e) = connection.close().await
        {
            tracing::warn!(error = %e, "cannot close the first-start lock's connection cleanly");
        }
    }

    /// Whether the database answers within `PING_TIMEOUT`.
    pub(crate) async fn ping(&self) -> bool {
        on_pool!(self, pool => tokio::time::timeout(PING_TIMEOUT, sqlx::query("SELECT 1").execute(pool)).await.is_ok_and(|r| r.is_ok()))
    }

    pub(crate) async fn key_count(&self) -> Result<i64, sqlx::Error> {
        on_pool!(self, pool => sqlx::query_scalar("SELECT COUNT(*) FROM api_keys").fetch_one(pool).await)
    }

    /// Creates an account named `name` holding one key (stored by its hash).
    pub async fn create_account_with_key(&self, name: &str, key_sha256: &str) -> Result<i64, sqlx::Error> {
        on_pool!(self, pool => {
            let mut tx = pool.begin_with(self.begin_statement()).await?;
            let account: i64 =
                sqlx::query_scalar("INSERT INTO accounts (name) VALUES ($1) RETURNING id").bind(name).fetch_one(&mut *tx).await?;
            sqlx::query("INSERT INTO api_keys (account_id, name, key_sha256) VALUES ($1, $2, $3)")
                .bind(account)
                .bind(name)
                .bind(key_sha256)
                .execute(&mut *tx)
                .await?;
            tx.commit().await?;
            Ok(account)
        })
    }

    /// The account's keys, oldest first.
    pub(crate) async fn keys(&self, account: i64) -> Result<Vec<KeyRecord>, sqlx::Error> {
        on_pool!(self, pool => {
            sqlx::query_as("SELECT id, name, created_at FROM api_keys WHERE account_id = $1 ORDER BY created_at, id")
                .bind(account)
                .fetch_all(pool)
                .await
        })
    }

    /// Adds a key (by its hash) to an account.
    pub(crate) async fn insert_key(&self, account: i64, name: &str, key_sha256: &str) -> Result<KeyRecord, sqlx::Error> {
        on_pool!(self, pool => {
            sqlx::query_as("INSERT INTO api_keys (account_id, name, key_sha256) VALUES ($1, $2, $3) RETURNING id, name, created_at")
                .bind(account)
                .bind(name)
                .bind(key_sha256)
                .fetch_one(pool)
                .await
        })
    }

    /// Revokes one of an account's keys, unless it is the last (an account
    /// without a key could never be reached again). On PostgreSQL the
    /// account's row is locked first, so two revocations at once cannot
    /// both see a second key (SQLite's single writer serialises them).
    pub async fn delete_key(&self, account: i64, id: i64) -> Result<KeyRevocation, sqlx::Error> {
        on_pool!(self, pool => {
            let mut tx = pool.begin_with(self.begin_statement()).await?;
            if matches!(self.pool, Pool::Postgres(_)) {
                sqlx::query("SELECT id FROM accounts WHERE id = $1 FOR UPDATE").bind(account).execute(&mut *tx).await?;
            }
            let count: i64 =
                sqlx::query_scalar("SELECT COUNT(*) FROM api_keys WHERE account_id = $1").bind(account).fetch_one(&mut *tx).await?;
            let owned: Option<i64> = sqlx::query_scalar("SELECT id FROM api_keys WHERE account_id = $1 AND id = $2")
                .bind(account)
                .bind(id)
                .fetch_optional(&mut *tx)
                .await?;
            let outcome = match owned {
                None => KeyRevocation::NotFound,
                Some(_) if count <= 1 => KeyRevocation::LastKey,
                Some(_) => {
                    sqlx::query("DELETE FROM api_keys WHERE account_id = $1 AND id = $2").bind(account).bind(id).execute(&mut *tx).await?;
                    KeyRevocation::Revoked
                }
            };
            tx.commit().await?;
            Ok(outcome)
        })
    }

    /// Every key of every account, for the operator: account id and name,
    /// then the key, oldest account first.
    pub async fn all_keys(&self) -> Result<Vec<AccountKey>, sqlx::Error> {
        on_pool!(self, pool => {
            sqlx::query_as(
                "SELECT a.id AS account_id, a.name AS account_name, k.id, k.name, k.created_at \
                 FROM api_keys k JOIN accounts a ON a.id = k.account_id ORDER BY a.id, k.created_at, k.id",
            )
            .fetch_all(pool)
            .await
        })
    }

    /// Whether an account exists.
    pub async fn account_exists(&self, account: i64) -> Result<bool, sqlx::Error> {
        let found: Option<i64> = on_pool!(self, pool => {
            sqlx::query_scalar("SELECT id FROM accounts WHERE id = $1").bind(account).fetch_optional(pool).await?
        });
        Ok(found.is_some())
    }

    /// The account holding the key with this id.
    pub async fn account_of_key_id(&self, id: i64) -> Result<Option<i64>, sqlx::Error> {
        on_pool!(self, pool => sqlx::query_scalar("SELECT account_id FROM api_keys WHERE id = $1").bind(id).fetch_optional(pool).await)
    }

    /// The account a key hash belongs to.
    pub async fn account_for_key(&self, key_sha256: &str) -> Result<Option<i64>, sqlx::Error> {
        on_pool!(self, pool => {
            sqlx::query_scalar("SELECT account_id FROM api_keys WHERE key_sha256 = $1").bind(key_sha256).fetch_optional(pool).await
        })
    }

    pub(crate) async fn insert_rider(
        &self,
        account: i64,
        id: &str,
        name: &str,
        json: &str,
        limits_json: Option<&str>,
    ) -> Result<(), sqlx::Error> {
        on_pool!(self, pool => {
            sqlx::query("INSERT INTO riders (id, account_id, name, rider_json, limits_json) VALUES ($1, $2, $3, $4, $5)")
                .bind(id)
                .bind(account)
                .bind(name)
                .bind(json)
                .bind(limits_json)
                .execute(pool)
                .await?;
        });
        Ok(())
    }

    pub(crate) async fn rider(&self, account: i64, id: &str) -> Result<Option<Record>, sqlx::Error> {
        if !can_name_a_row(id) {
            return Ok(None);
        }
        on_pool!(self, pool => {
            sqlx::query_as("SELECT id, name, rider_json AS json, limits_json, created_at FROM riders WHERE account_id = $1 AND id = $2")
                .bind(account)
                .bind(id)
                .fetch_optional(pool)
                .await
        })
    }

    /// A page of the account's riders, oldest first.
    pub async fn riders(&self, account: i64, page: &Page) -> Result<Vec<Record>, sqlx::Error> {
        on_pool!(self, pool => {
            let mut query =
                QueryBuilder::new("SELECT id, name, rider_json AS json, limits_json, created_at FROM riders WHERE account_id = ");
            query.push_bind(account);
            paged(&mut query, page, false);
            query.build_query_as().fetch_all(pool).await
        })
    }

    /// Replaces a rider; false when the account has no such rider.
    pub(crate) async fn update_rider(
        &self,
        account: i64,
        id: &str,
        name: &str,
        json: &str,
        limits_json: Option<&str>,
    ) -> Result<bool, sqlx::Error> {
        // The time now as both backends write `created_at` (UTC, ms).
        let statement = match self.pool {
            Pool::Sqlite(_) => {
                "UPDATE riders SET name = $1, rider_json = $2, limits_json = $3, updated_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') \
                 WHERE account_id = $4 AND id = $5"
            }
            Pool::Postgres(_) => {
                "UPDATE riders SET name = $1, rider_json = $2, limits_json = $3, updated_at = velopace_now() WHERE account_id = $4 AND id = $5"
            }
        };
        let affected = on_pool!(self, pool => {
            sqlx::query(statement).bind(name).bind(json).bind(limits_json).bind(account).bind(id).execute(pool).await?.rows_affected()
        });
        Ok(affected == 1)
    }

    pub(crate) async fn delete_rider(&self, account: i64, id: &str) -> Result<bool, sqlx::Error> {
        self.delete_owned("DELETE FROM riders WHERE account_id = $1 AND id = $2", account, id).await
    }

    pub(crate) async fn insert_course(&self, account: i64, course: &CourseRecord) -> Result<(), sqlx::Error> {
        on_pool!(self, pool => {
            sqlx::query("INSERT INTO courses (id, account_id, name, source, course_json, summary_json) VALUES ($1, $2, $3, $4, $5, $6)")
                .bind(&course.id)
                .bind(account)
                .bind(&course.name)
                .bind(&course.source)
                .bind(&course.course_json)
                .bind(&course.summary_json)
                .execute(pool)
                .await?;
        });
        Ok(())
    }

    pub(crate) async fn course(&self, account: i64, id: &str) -> Result<Option<CourseRecord>, sqlx::Error> {
        if !can_name_a_row(id) {
            return Ok(None);
        }
        on_pool!(self, pool => {
            sqlx::query_as("SELECT id, name, source, course_json, summary_json, created_at FROM courses WHERE account_id = $1 AND id = $2")
                .bind(account)
                .bind(id)
                .fetch_optional(pool)
                .await
        })
    }

    /// A page of the account's courses, oldest first, without their documents.
    pub(crate) async fn courses(&self, account: i64, page: &Page) -> Result<Vec<CourseRecord>, sqlx::Error> {
        on_pool!(self, pool => {
            let mut query =
                QueryBuilder::new("SELECT id, name, source, '' AS course_json, summary_json, created_at FROM courses WHERE account_id = ");
            query.push_bind(account);
            paged(&mut query, page, false);
            query.build_query_as().fetch_all(pool).await
        })
    }

    /// Renames a course; false when the account has no such course.
    pub(crate) async fn rename_course(&self, account: i64, id: &str, name: &str) -> Result<bool, sqlx::Error> {
        let affected = on_pool!(self, pool => {
            sqlx::query("UPDATE courses SET name = $1 WHERE account_id = $2 AND id = $3")
                .bind(name)
                .bind(account)
                .bind(id)
                .execute(pool)
                .await?
                .rows_affected()
        });
        Ok(affected == 1)
    }

    pub(crate) async fn delete_course(&self, account: i64, id: &str) -> Result<bool, sqlx::Error> {
        self.delete_owned("DELETE FROM courses WHERE account_id = $1 AND id = $2", account, id).await
    }

    pub(crate) async fn insert_ride(&self, account: i64, ride: &RideRecord, file: &[u8]) -> Result<(), sqlx::Error> {
        on_pool!(self, pool => {
            sqlx::query("INSERT INTO rides (id, account_id, name, source, file, summary_json) VALUES ($1, $2, $3, $4, $5, $6)")
                .bind(&ride.id)
                .bind(account)
                .bind(&ride.name)
                .bind(&ride.source)
                .bind(file)
                .bind(&ride.summary_json)
                .execute(pool)
                .await?;
        });
        Ok(())
    }

    pub(crate) async fn ride(&self, account: i64, id: &str) -> Result<Option<RideRecord>, sqlx::Error> {
        on_pool!(self, pool => {
            sqlx::query_as("SELECT id, name, source, summary_json, created_at FROM rides WHERE account_id = $1 AND id = $2")
                .bind(account)
                .bind(id)
                .fetch_optional(pool)
                .await
        })
    }

    /// A ride's format and file as uploaded.
    pub(crate) async fn ride_file(&self, account: i64, id: &str) -> Result<Option<(String, Vec<u8>)>, sqlx::Error> {
        if !can_name_a_row(id) {
            return Ok(None);
        }
        on_pool!(self, pool => {
            sqlx::query_as("SELECT source, file FROM rides WHERE account_id = $1 AND id = $2")
                .bind(account)
                .bind(id)
                .fetch_optional(pool)
                .await
        })
    }

    /// A page of the account's rides, oldest first.
    pub(crate) async fn rides(&self, account: i64, page: &Page) -> Result<Vec<RideRecord>, sqlx::Error> {
        on_pool!(self, pool => {
            let mut query = QueryBuilder::new("SELECT id, name, source, summary_json, created_at FROM rides WHERE account_id = ");
            query.push_bind(account);
            paged(&mut query, page, false);
            query.build_query_as().fetch_all(pool).await
        })
    }

    pub(crate) async fn delete_ride(&self, account: i64, id: &str) -> Result<bool, sqlx::Error> {
        self.delete_owned("DELETE FROM rides WHERE account_id = $1 AND id = $2", account, id).await
    }

    pub(crate) async fn insert_plan(&self, account: i64, plan: &NewPlan<'_>) -> Result<(), sqlx::Error> {
        on_pool!(self, pool => insert_plan!(pool, account, plan))
    }

    pub(crate) async fn plan(&self, account: i64, id: &str) -> Result<Option<PlanRecord>, sqlx::Error> {
        on_pool!(self, pool => {
            sqlx::query_as(
                "SELECT id, plan_json, created_at, rider_id, course_id, strategy, predicted_time_s, summary_json \
                 FROM plans WHERE account_id = $1 AND id = $2",
            )
            .bind(account)
            .bind(id)
            .fetch_optional(pool)
            .await
        })
    }

    /// The request document a plan was made from (resolved: stored riders
    /// and courses inlined).
    pub(crate) async fn plan_request_json(&self, account: i64, id: &str) -> Result<Option<String>, sqlx::Error> {
        on_pool!(self, pool => {
            sqlx::query_scalar("SELECT request_json FROM plans WHERE account_id = $1 AND id = $2")
                .bind(account)
                .bind(id)
                .fetch_optional(pool)
                .await
        })
    }

    /// A page of the account's plans that pass `filter`, newest first,
    /// without their documents.
    pub(crate) async fn plans(&self, account: i64, filter: &PlanFilter, page: &Page) -> Result<Vec<PlanRecord>, sqlx::Error> {
        if ![&filter.rider_id, &filter.course_id].into_iter().flatten().all(|id| can_name_a_row(id)) {
            return Ok(Vec::new());
        }
        on_pool!(self, pool => {
            let mut query = QueryBuilder::new(
                "SELECT id, '' AS plan_json, created_at, rider_id, course_id, strategy, predicted_time_s, summary_json FROM plans WHERE account_id = ",
            );
            query.push_bind(account);
            if let Some(rider) = &filter.rider_id {
                query.push(" AND rider_id = ").push_bind(rider.clone());
            }
            if let Some(course) = &filter.course_id {
                query.push(" AND course_id = ").push_bind(course.clone());
            }
            if let Some(from) = &filter.created_from {
                query.push(" AND created_at >= ").push_bind(from.clone());
            }
            if let Some(before) = &filter.created_before {
                query.push(" AND created_at < ").push_bind(before.clone());
            }
            paged(&mut query, page, true);
            query.build_query_as().fetch_all(pool).await
        })
    }

    pub(crate) async fn delete_plan(&self, account: i64, id: &str) -> Result<bool, sqlx::Error> {
        self.delete_owned("DELETE FROM plans WHERE account_id = $1 AND id = $2", account, id).await
    }

    /// Stores a batch and all its items, pending, in one transaction. Each
    /// item is its resolved request and the stored rider and course it named.
    pub(crate) async fn insert_batch(&self, account: i64, id: &str, items: &[Resolved]) -> Result<(), sqlx::Error> {
        on_pool!(self, pool => {
            let mut tx = pool.begin_with(self.begin_statement()).await?;
            sqlx::query("INSERT INTO batches (id, account_id) VALUES ($1, $2)").bind(id).bind(account).execute(&mut *tx).await?;
            for (position, item) in items.iter().enumerate() {
                sqlx::query("INSERT INTO batch_items (batch_id, position, request_json, rider_id, course_id) VALUES ($1, $2, $3, $4, $5)")
                    .bind(id)
                    .bind(position as i64)
                    .bind(&item.request_json)
                    .bind(&item.rider_id)
                    .bind(&item.course_id)
                    .execute(&mut *tx)
                    .await?;
            }
            // Delivered at commit, to every replica listening.
            if matches!(self.pool, Pool::Postgres(_)) {
                sqlx::query("SELECT pg_notify($1, '')").bind(BATCH_CHANNEL).execute(&mut *tx).await?;
            }
            tx.commit().await
        })
    }

    /// On PostgreSQL, a listener for the batches any replica stores (see
    /// `insert_batch`); none on SQLite, where this server stores them all.
    pub(crate) async fn batch_listener(&self) -> Result<Option<PgListener>, sqlx::Error> {
        match &self.pool {
            Pool::Sqlite(_) => Ok(None),
            Pool::Postgres(pool) => {
                // On a pool of its own: the listener keeps its connection.
                let own = PgPoolOptions::new().max_connections(1).connect_lazy_with((*pool.connect_options()).clone());
                let mut listener = PgListener::connect_with(&own).await?;
                listener.listen(BATCH_CHANNEL).await?;
                Ok(Some(listener))
            }
        }
    }

    /// A page of the account's batches, newest first, with their counts.
    pub(crate) async fn batches(&self, account: i64, page: &Page) -> Result<Vec<BatchRecord>, sqlx::Error> {
        on_pool!(self, pool => {
            let mut query = QueryBuilder::new(
                "SELECT id, created_at, total, done, failed, cancelled, pending FROM (SELECT b.id, b.created_at, b.account_id, \
                 COUNT(i.position) AS total, \
                 COALESCE(SUM(CASE WHEN i.status = 'done' THEN 1 ELSE 0 END), 0) AS done, \
                 COALESCE(SUM(CASE WHEN i.status = 'failed' THEN 1 ELSE 0 END), 0) AS failed, \
                 COALESCE(SUM(CASE WHEN i.status = 'cancelled' THEN 1 ELSE 0 END), 0) AS cancelled, \
                 COALESCE(SUM(CASE WHEN i.status = 'pending' THEN 1 ELSE 0 END), 0) AS pending \
                 FROM batches b LEFT JOIN batch_items i ON i.batch_id = b.id GROUP BY b.id, b.created_at, b.account_id) counted \
                 WHERE account_id = ",
            );
            query.push_bind(account);
            paged(&mut query, page, true);
            query.build_query_as().fetch_all(pool).await
        })
    }

    /// Marks every item of a batch that has no plan yet cancelled, held or
    /// not (a server planning one finds it no longer pending and drops its
    /// plan);
    /// `None` when the account has no such batch, else how many were cancelled.
    pub(crate) async fn cancel_batch(&self, account: i64, id: &str) -> Result<Option<u64>, sqlx::Error> {
        on_pool!(self, pool => {
            let mut tx = pool.begin_with(self.begin_statement()).await?;
            let owned: Option<String> = sqlx::query_scalar("SELECT id FROM batches WHERE account_id = $1 AND id = $2")
                .bind(account)
                .bind(id)
                .fetch_optional(&mut *tx)
                .await?;
            if owned.is_none() {
                return Ok(None);
            }
            let done = sqlx::query("UPDATE batch_items SET status = 'cancelled' WHERE batch_id = $1 AND status = 'pending'")
                .bind(id)
                .execute(&mut *tx)
                .await?;
            tx.commit().await?;
            Ok(Some(done.rows_affected()))
        })
    }

    /// A batch's creation time, when the account has it.
    pub(crate) async fn batch(&self, account: i64, id: &str) -> Result<Option<String>, sqlx::Error> {
        on_pool!(self, pool => {
            sqlx::query_scalar("SELECT created_at FROM batches WHERE account_id = $1 AND id = $2")
                .bind(account)
                .bind(id)
                .fetch_optional(pool)
                .await
        })
    }

    pub(crate) async fn batch_items(&self, id: &str) -> Result<Vec<ItemRecord>, sqlx::Error> {
        on_pool!(self, pool => {
            sqlx::query_as("SELECT position, status, plan_id, error_json FROM batch_items WHERE batch_id = $1 ORDER BY position")
                .bind(id)
                .fetch_all(pool)
                .await
        })
    }

    /// Takes up to `limit` pending items no one holds (or whose holder's
    /// lease ran out), oldest batch and item first, for `replica` until
    /// `lease` from now. On PostgreSQL the rows are locked with `SKIP
    /// LOCKED`, so replicas taking items at once never take the same one.
    pub(crate) async fn claim_items(&self, replica: &str, lease: Duration, limit: usize) -> Result<Vec<PendingItem>, sqlx::Error> {
        let lease_ms = lease_ms(lease);
        on_pool!(self, pool => {
            let (select, claim) = match self.pool {
                Pool::Sqlite(_) => (claimable!(sqlite_now_ms!(), ""), claim!(sqlite_now_ms!())),
                Pool::Postgres(_) => (claimable!(postgres_now_ms!(), " FOR UPDATE OF i SKIP LOCKED"), claim!(postgres_now_ms!())),
            };
            let mut tx = pool.begin_with(self.begin_statement()).await?;
            let items: Vec<PendingItem> = sqlx::query_as(select).bind(limit as i64).fetch_all(&mut *tx).await?;
            for item in &items {
                sqlx::query(claim).bind(replica).bind(lease_ms).bind(&item.batch_id).bind(item.position).execute(&mut *tx).await?;
            }
            tx.commit().await?;
            Ok(items)
        })
    }

    /// Extends `replica`'s lease on an item it is working to `lease` from
    /// now; false when the item is no longer its own (done, cancelled, or
    /// taken by another replica after the lease ran out).
    pub(crate) async fn renew_lease(&self, item: &PendingItem, replica: &str, lease: Duration) -> Result<bool, sqlx::Error> {
        let statement = match self.pool {
            Pool::Sqlite(_) => renew!(sqlite_now_ms!()),
            Pool::Postgres(_) => renew!(postgres_now_ms!()),
        };
        let affected = on_pool!(self, pool => {
            sqlx::query(statement)
                .bind(lease_ms(lease))
                .bind(&item.batch_id)
                .bind(item.position)
                .bind(replica)
                .execute(pool)
                .await?
                .rows_affected()
        });
        Ok(affected == 1)
    }

    /// Gives an item `replica` holds back to the queue, pending (a server
    /// shutting down before it planned the item).
    pub(crate) async fn release_item(&self, item: &PendingItem, replica: &str) -> Result<(), sqlx::Error> {
        on_pool!(self, pool => {
            sqlx::query(
                "UPDATE batch_items SET claimed_by = NULL, lease_expires_ms = NULL \
                 WHERE batch_id = $1 AND position = $2 AND claimed_by = $3 AND status = 'pending'",
            )
            .bind(&item.batch_id)
            .bind(item.position)
            .bind(replica)
            .execute(pool)
            .await?;
        });
        Ok(())
    }

    /// At a server's start: on a SQLite file, which one server owns, gives
    /// every held item back to the queue (the leases of a server that was
    /// killed would otherwise hold its items until they ran out). Nothing
    /// on PostgreSQL, where other replicas' leases are live.
    pub(crate) async fn release_items_of_an_earlier_server(&self) -> Result<(), sqlx::Error> {
        if let Pool::Sqlite(pool) = &self.pool {
            sqlx::query("UPDATE batch_items SET claimed_by = NULL, lease_expires_ms = NULL WHERE claimed_by IS NOT NULL")
                .execute(pool)
                .await?;
        }
        Ok(())
    }

    /// Runs `statement` (`DELETE FROM … WHERE account_id = $1 AND id = $2`)
    /// for the account's row `id`; whether there was one.
    async fn delete_owned(&self, statement: &'static str, account: i64, id: &str) -> Result<bool, sqlx::Error> {
        let affected = on_pool!(self, pool => sqlx::query(statement).bind(account).bind(id).execute(pool).await?.rows_affected());
        Ok(affected == 1)
    }

    /// How a transaction starts: on SQLite with the write lock taken at once
    /// (`IMMEDIATE`), so that two transactions that read before they write
    /// wait for each other (the busy timeout) instead of one failing as a
    /// deadlock when it first writes.
    fn begin_statement(&self) -> &'static str {
        match self.pool {
            Pool::Sqlite(_) => "BEGIN IMMEDIATE",
            Pool::Postgres(_) => "BEGIN",
        }
    }

    /// Stores an item's plan and marks it done, together, if `replica`
    /// still holds it: a restart or another replica either sees both or
    /// neither, so no item is lost or planned twice. False (and nothing
    /// stored) when the item is no longer `replica`'s.
    pub(crate) async fn finish_item(&self, item: &PendingItem, replica: &str, plan_id: &str, plan_json: &str) -> Result<bool, sqlx::Error> {
        let plan = NewPlan {
            id: plan_id,
            request_json: &item.request_json,
            plan_json,
            rider_id: item.rider_id.as_deref(),
            course_id: item.course_id.as_deref(),
        };
        on_pool!(self, pool => {
            let mut tx = pool.begin_with(self.begin_statement()).await?;
            insert_plan!(&mut *tx, item.account_id, &plan)?;
            let marked = sqlx::query(
                "UPDATE batch_items SET status = 'done', plan_id = $1, claimed_by = NULL, lease_expires_ms = NULL \
                 WHERE batch_id = $2 AND position = $3 AND status = 'pending' AND claimed_by = $4",
            )
            .bind(plan_id)
            .bind(&item.batch_id)
            .bind(item.position)
            .bind(replica)
            .execute(&mut *tx)
            .await?
            .rows_affected();
            if marked == 1 {
                tx.commit().await?;
            } else {
                tx.rollback().await?;
            }
            Ok(marked == 1)
        })
    }

    /// Records why an item has no plan, if `replica` still holds it.
    pub(crate) async fn fail_item(&self, item: &PendingItem, replica: &str, error_json: &str) -> Result<bool, sqlx::Error> {
        let affected = on_pool!(self, pool => {
            sqlx::query(
                "UPDATE batch_items SET status = 'failed', error_json = $1, claimed_by = NULL, lease_expires_ms = NULL \
                 WHERE batch_id = $2 AND position = $3 AND status = 'pending' AND claimed_by = $4",
            )
            .bind(error_json)
            .bind(&item.batch_id)
            .bind(item.position)
            .bind(replica)
            .execute(pool)
            .await?
            .rows_affected()
        });
        Ok(affected == 1)
    }
}

/// A plan request with the stored rider and course it named replaced by
/// their documents (`request_json`), and their ids.
#[derive(Debug, Clone)]
pub(crate) struct Resolved {
    pub(crate) request_json: String,
    pub(crate) rider_id: Option<String>,
    pub(crate) course_id: Option<String>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_url_names_its_backend() {
        assert_eq!(Database::parse("postgres://u@h/db"), Database::Postgres("postgres://u@h/db".into()));
        assert_eq!(Database::parse("postgresql://h/db"), Database::Postgres("postgresql://h/db".into()));
        assert_eq!(Database::parse("sqlite:///tmp/v.db"), Database::Sqlite("/tmp/v.db".into()));
        assert_eq!(Database::parse("sqlite:v.db"), Database::Sqlite("v.db".into()));
        assert_eq!(Database::parse("data/v.db"), Database::Sqlite("data/v.db".into()));
    }

    #[test]
    fn a_password_is_never_shown() {
        let shown = Database::parse("postgres://velopace:s3cret@db.example:5432/velopace?sslmode=require").to_string();
        assert_eq!(shown, "postgres://velopace:***@db.example:5432/velopace?sslmode=require");
        let shown = Database::parse("postgres://db.example/velopace?user=v&password=s3cret").to_string();
        assert_eq!(shown, "postgres://db.example/velopace?user=v&password=***");
        let shown = Database::parse("postgres://db.example?password=s3cret&sslmode=require").to_string();
        assert_eq!(shown, "postgres://db.example?password=***&sslmode=require");
        assert_eq!(Database::parse("postgres://v@h/db").to_string(), "postgres://v@h/db");
    }

    #[test]
    fn plan_facts_come_from_the_document() {
        let facts = PlanFacts::of(r#"{"strategy": "optimal", "predicted_time_s": 1234.5, "summary": {"b": 1, "a": [2.5, null]}}"#);
        assert_eq!(facts.strategy.as_deref(), Some("optimal"));
        assert_eq!(facts.predicted_time_s, Some(1234.5));
        // Members keep their order and numbers their text.
        assert_eq!(facts.summary_json.as_deref(), Some(r#"{"b":1,"a":[2.5,null]}"#));
        let bare = PlanFacts::of("{}");
        assert!(bare.strategy.is_none() && bare.predicted_time_s.is_none() && bare.summary_json.is_none());
    }
}
