//! Courses as the service stores them: a course document checked, built
//! (for its summary) and kept as JSON; used by uploads and by new accounts'
//! bundled courses.

use crate::request::CourseDoc;
use crate::service::auth::new_id;
use crate::service::error::ApiError;
use crate::service::planning::check_course_size;
use crate::service::store::{CourseRecord, Store};

/// A validated course, ready to store: the document and its summary.
/// CPU-bound (the whole course is built), so run on a worker.
pub(crate) fn prepare_course(name: &str, source: &str, doc: &CourseDoc) -> Result<CourseRecord, ApiError> {
    check_course_size(doc, "/course")?;
    let course = doc.to_course("/course")?;
    Ok(CourseRecord {
        id: new_id("c"),
        name: name.to_owned(),
        source: source.to_owned(),
        course_json: serde_json::to_string(doc).map_err(|e| ApiError::Internal(e.to_string()))?,
        summary_json: serde_json::to_string(course.summary()).map_err(|e| ApiError::Internal(e.to_string()))?,
        created_at: String::new(),
    })
}

/// Stores a prepared course; its id.
pub(crate) async fn store_course(store: &Store, account: i64, record: &CourseRecord) -> Result<String, ApiError> {
    store.insert_course(account, record).await?;
    Ok(record.id.clone())
}
