//! SQLite storage (sqlx, runtime queries): WAL, a busy timeout and foreign
//! keys on every connection, the schema of `migrations/` applied on open.
//! Every read and write is scoped to an account: another account's ids are
//! simply not found.

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous};
use std::path::Path;
use std::time::Duration;

/// How long a connection waits for a lock before giving up.
const BUSY_TIMEOUT: Duration = Duration::from_secs(10);

/// The database handle (cheap to clone).
#[derive(Clone)]
pub struct Store {
    pool: SqlitePool,
}

/// A stored rider or course: its id, name, document and creation time.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct Record {
    pub id: String,
    pub name: String,
    pub json: String,
    pub created_at: String,
}

/// A stored course with its source format and summary.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct CourseRecord {
    pub id: String,
    pub name: String,
    pub source: String,
    pub course_json: String,
    pub summary_json: String,
    pub created_at: String,
}

/// A stored plan.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct PlanRecord {
    pub id: String,
    pub plan_json: String,
    pub created_at: String,
}

/// One item of a batch and where it stands.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct ItemRecord {
    pub position: i64,
    pub status: String,
    pub plan_id: Option<String>,
    pub error_json: Option<String>,
}

/// A pending batch item, with what the runner needs to work it.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct PendingItem {
    pub batch_id: String,
    pub position: i64,
    pub account_id: i64,
    pub request_json: String,
}

impl Store {
    /// Opens (creating if missing) the database file, checks it and applies
    /// the migrations. A file that fails SQLite's `quick_check` is refused
    /// (a damaged file, or one whose `-wal` was deleted mid-write) rather
    /// than served half-right.
    pub async fn open(path: &Path) -> Result<Self, sqlx::Error> {
        let options = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .busy_timeout(BUSY_TIMEOUT)
            .foreign_keys(true);
        let pool = SqlitePoolOptions::new().max_connections(8).connect_with(options).await?;
        let check: Vec<String> = sqlx::query_scalar("PRAGMA quick_check").fetch_all(&pool).await?;
        if check != ["ok"] {
            pool.close().await;
            return Err(sqlx::Error::Configuration(format!("the database fails its integrity check: {}", check.join("; ")).into()));
        }
        sqlx::migrate!().run(&pool).await?;
        Ok(Self { pool })
    }

    /// Copies every committed write from the WAL into the database file and
    /// empties the WAL, then closes every connection: a stopped server's
    /// database is the one file.
    pub async fn close(&self) {
        if let Err(e) = sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)").execute(&self.pool).await {
            tracing::warn!(error = %e, "cannot checkpoint the WAL");
        }
        self.pool.close().await;
    }

    /// Whether the database answers.
    pub async fn ping(&self) -> bool {
        sqlx::query("SELECT 1").execute(&self.pool).await.is_ok()
    }

    pub async fn key_count(&self) -> Result<i64, sqlx::Error> {
        sqlx::query_scalar("SELECT COUNT(*) FROM api_keys").fetch_one(&self.pool).await
    }

    /// Creates an account named `name` holding one key (stored by its hash).
    pub async fn create_account_with_key(&self, name: &str, key_sha256: &str) -> Result<i64, sqlx::Error> {
        let mut tx = self.pool.begin().await?;
        let account: i64 = sqlx::query_scalar("INSERT INTO accounts (name) VALUES (?) RETURNING id").bind(name).fetch_one(&mut *tx).await?;
        sqlx::query("INSERT INTO api_keys (account_id, name, key_sha256) VALUES (?, ?, ?)")
            .bind(account)
            .bind(name)
            .bind(key_sha256)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(account)
    }

    /// The account a key hash belongs to.
    pub async fn account_for_key(&self, key_sha256: &str) -> Result<Option<i64>, sqlx::Error> {
        sqlx::query_scalar("SELECT account_id FROM api_keys WHERE key_sha256 = ?").bind(key_sha256).fetch_optional(&self.pool).await
    }

    pub async fn insert_rider(&self, account: i64, id: &str, name: &str, json: &str) -> Result<(), sqlx::Error> {
        sqlx::query("INSERT INTO riders (id, account_id, name, rider_json) VALUES (?, ?, ?, ?)")
            .bind(id)
            .bind(account)
            .bind(name)
            .bind(json)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    pub async fn rider(&self, account: i64, id: &str) -> Result<Option<Record>, sqlx::Error> {
        sqlx::query_as("SELECT id, name, rider_json AS json, created_at FROM riders WHERE account_id = ? AND id = ?")
            .bind(account)
            .bind(id)
            .fetch_optional(&self.pool)
            .await
    }

    pub async fn riders(&self, account: i64) -> Result<Vec<Record>, sqlx::Error> {
        sqlx::query_as("SELECT id, name, rider_json AS json, created_at FROM riders WHERE account_id = ? ORDER BY created_at, id")
            .bind(account)
            .fetch_all(&self.pool)
            .await
    }

    /// Replaces a rider; false when the account has no such rider.
    pub async fn update_rider(&self, account: i64, id: &str, name: &str, json: &str) -> Result<bool, sqlx::Error> {
        let done = sqlx::query(
            "UPDATE riders SET name = ?, rider_json = ?, updated_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') WHERE account_id = ? AND id = ?",
        )
        .bind(name)
        .bind(json)
        .bind(account)
        .bind(id)
        .execute(&self.pool)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    pub async fn delete_rider(&self, account: i64, id: &str) -> Result<bool, sqlx::Error> {
        let done = sqlx::query("DELETE FROM riders WHERE account_id = ? AND id = ?").bind(account).bind(id).execute(&self.pool).await?;
        Ok(done.rows_affected() == 1)
    }

    pub async fn insert_course(&self, account: i64, course: &CourseRecord) -> Result<(), sqlx::Error> {
        sqlx::query("INSERT INTO courses (id, account_id, name, source, course_json, summary_json) VALUES (?, ?, ?, ?, ?, ?)")
            .bind(&course.id)
            .bind(account)
            .bind(&course.name)
            .bind(&course.source)
            .bind(&course.course_json)
            .bind(&course.summary_json)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    pub async fn course(&self, account: i64, id: &str) -> Result<Option<CourseRecord>, sqlx::Error> {
        sqlx::query_as("SELECT id, name, source, course_json, summary_json, created_at FROM courses WHERE account_id = ? AND id = ?")
            .bind(account)
            .bind(id)
            .fetch_optional(&self.pool)
            .await
    }

    pub async fn courses(&self, account: i64) -> Result<Vec<CourseRecord>, sqlx::Error> {
        sqlx::query_as(
            "SELECT id, name, source, '' AS course_json, summary_json, created_at FROM courses WHERE account_id = ? ORDER BY created_at, id",
        )
        .bind(account)
        .fetch_all(&self.pool)
        .await
    }

    pub async fn delete_course(&self, account: i64, id: &str) -> Result<bool, sqlx::Error> {
        let done = sqlx::query("DELETE FROM courses WHERE account_id = ? AND id = ?").bind(account).bind(id).execute(&self.pool).await?;
        Ok(done.rows_affected() == 1)
    }

    pub async fn insert_plan(&self, account: i64, id: &str, request_json: &str, plan_json: &str) -> Result<(), sqlx::Error> {
        sqlx::query("INSERT INTO plans (id, account_id, request_json, plan_json) VALUES (?, ?, ?, ?)")
            .bind(id)
            .bind(account)
            .bind(request_json)
            .bind(plan_json)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    pub async fn plan(&self, account: i64, id: &str) -> Result<Option<PlanRecord>, sqlx::Error> {
        sqlx::query_as("SELECT id, plan_json, created_at FROM plans WHERE account_id = ? AND id = ?")
            .bind(account)
            .bind(id)
            .fetch_optional(&self.pool)
            .await
    }

    /// The account's plans, newest first, without their documents.
    pub async fn plans(&self, account: i64) -> Result<Vec<PlanRecord>, sqlx::Error> {
        sqlx::query_as("SELECT id, '' AS plan_json, created_at FROM plans WHERE account_id = ? ORDER BY created_at DESC, id")
            .bind(account)
            .fetch_all(&self.pool)
            .await
    }

    /// Stores a batch and all its items, pending, in one transaction.
    pub async fn insert_batch(&self, account: i64, id: &str, requests: &[String]) -> Result<(), sqlx::Error> {
        let mut tx = self.pool.begin().await?;
        sqlx::query("INSERT INTO batches (id, account_id) VALUES (?, ?)").bind(id).bind(account).execute(&mut *tx).await?;
        for (position, request) in requests.iter().enumerate() {
            sqlx::query("INSERT INTO batch_items (batch_id, position, request_json) VALUES (?, ?, ?)")
                .bind(id)
                .bind(position as i64)
                .bind(request)
                .execute(&mut *tx)
                .await?;
        }
        tx.commit().await
    }

    /// A batch's creation time, when the account has it.
    pub async fn batch(&self, account: i64, id: &str) -> Result<Option<String>, sqlx::Error> {
        sqlx::query_scalar("SELECT created_at FROM batches WHERE account_id = ? AND id = ?")
            .bind(account)
            .bind(id)
            .fetch_optional(&self.pool)
            .await
    }

    pub async fn batch_items(&self, id: &str) -> Result<Vec<ItemRecord>, sqlx::Error> {
        sqlx::query_as("SELECT position, status, plan_id, error_json FROM batch_items WHERE batch_id = ? ORDER BY position")
            .bind(id)
            .fetch_all(&self.pool)
            .await
    }

    /// The oldest pending items, in batch and item order.
    pub async fn pending_items(&self, limit: usize) -> Result<Vec<PendingItem>, sqlx::Error> {
        sqlx::query_as(
            "SELECT i.batch_id, i.position, b.account_id, i.request_json FROM batch_items i JOIN batches b ON b.id = i.batch_id \
             WHERE i.status = 'pending' ORDER BY b.created_at, b.id, i.position LIMIT ?",
        )
        .bind(limit as i64)
        .fetch_all(&self.pool)
        .await
    }

    /// Stores an item's plan and marks it done, together: a restart either
    /// sees both or neither, so no item is lost or planned twice.
    pub async fn finish_item(&self, item: &PendingItem, plan_id: &str, request_json: &str, plan_json: &str) -> Result<(), sqlx::Error> {
        let mut tx = self.pool.begin().await?;
        sqlx::query("INSERT INTO plans (id, account_id, request_json, plan_json) VALUES (?, ?, ?, ?)")
            .bind(plan_id)
            .bind(item.account_id)
            .bind(request_json)
            .bind(plan_json)
            .execute(&mut *tx)
            .await?;
        sqlx::query("UPDATE batch_items SET status = 'done', plan_id = ? WHERE batch_id = ? AND position = ? AND status = 'pending'")
            .bind(plan_id)
            .bind(&item.batch_id)
            .bind(item.position)
            .execute(&mut *tx)
            .await?;
        tx.commit().await
    }

    /// Records why an item has no plan.
    pub async fn fail_item(&self, item: &PendingItem, error_json: &str) -> Result<(), sqlx::Error> {
        sqlx::query("UPDATE batch_items SET status = 'failed', error_json = ? WHERE batch_id = ? AND position = ? AND status = 'pending'")
            .bind(error_json)
            .bind(&item.batch_id)
            .bind(item.position)
            .execute(&self.pool)
            .await?;
        Ok(())
    }
}
