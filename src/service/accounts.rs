//! Accounts: each made with one API key and the bundled example courses.

use crate::request::CourseDoc;
use crate::service::auth;
use crate::service::course_records::{prepare_course, store_course};
use crate::service::store::{KeyRecord, Store};
use thiserror::Error;

/// Why an account could not be made.
#[derive(Debug, Error)]
pub enum AccountError {
    #[error("database: {0}")]
    Database(#[from] sqlx::Error),
    /// A bundled course did not import (a build with a broken course file).
    #[error("bundled course {name}: {reason}")]
    BundledCourse { name: &'static str, reason: String },
}

/// The bundled example courses, imported for every new account.
const BUNDLED_COURSES: [(&str, &str, &str); 3] = [
    ("research-10km", "json", include_str!("../../courses/research-10km.json")),
    ("flat-40km-out-and-back", "json", include_str!("../../courses/flat-40km-out-and-back.json")),
    ("porec-70.3-bike", "gpx", include_str!("../../courses/porec-70.3-bike.gpx")),
];

/// Makes an account with one key and the bundled example courses; the key
/// (to show once) and the courses' (name, id).
pub async fn create_account(store: &Store, name: &str) -> Result<(String, Vec<(String, String)>), AccountError> {
    let key = auth::new_key();
    let account = store.create_account_with_key(name, &auth::key_hash(&key)).await?;
    let mut courses = Vec::new();
    for (course, source, text) in BUNDLED_COURSES {
        let id = import_bundled(store, account, course, source, text)
            .await
            .map_err(|reason| AccountError::BundledCourse { name: course, reason })?;
        courses.push((course.to_owned(), id));
    }
    Ok((key, courses))
}

/// Adds a new key named `name` to an account: the key itself (to show
/// once; only its hash is stored) and its record.
pub async fn add_key(store: &Store, account: i64, name: &str) -> Result<(String, KeyRecord), sqlx::Error> {
    let key = auth::new_key();
    let record = store.insert_key(account, name, &auth::key_hash(&key)).await?;
    Ok((key, record))
}

/// Stores a bundled course for a new account; its id.
async fn import_bundled(store: &Store, account: i64, name: &str, source: &str, text: &str) -> Result<String, String> {
    let doc = match source {
        "gpx" => CourseDoc { gpx: Some(text.to_owned()), ..Default::default() },
        _ => serde_json::from_str(text).map_err(|e| e.to_string())?,
    };
    let record = prepare_course(name, source, &doc).map_err(|e| e.to_string())?;
    store_course(store, account, &record).await.map_err(|e| e.to_string())
}
