//! Every bound the service sets on what one request may ask — body size,
//! course points, cue intervals, batch items, page sizes, names — in one
//! place (docs/operations.md lists them). Time and queue bounds are
//! settings: [`super::Config`].

/// Largest request body accepted (a long GPX track fits), bytes.
pub const BODY_LIMIT_BYTES: usize = 16 * 1024 * 1024;
/// Most points (segments, profile or track points) a course may have.
pub(crate) const MAX_COURSE_POINTS: usize = crate::course::MAX_POINTS;
/// Most cue intervals a plan may have (200 km at the default 80 m).
pub(crate) const MAX_INTERVALS: usize = 2_500;
/// Most plan requests in one batch.
pub(crate) const MAX_BATCH_ITEMS: usize = 1000;
/// Rows a list answers when the client does not say.
pub(crate) const DEFAULT_PAGE: u32 = 50;
/// Most rows a list answers at once.
pub(crate) const MAX_PAGE: u32 = 500;
/// Longest stored name, in characters.
pub(crate) const NAME_MAX_CHARS: usize = 200;

/// A stored name: 1 to 200 characters of text, not all blank, with no
/// control characters (NUL, line breaks…) and no bidirectional overrides
/// or isolates, which would let a name reorder what is shown around it.
/// The reason when `name` is not one.
pub fn name_problem(name: &str) -> Option<String> {
    let bidi = |c: char| matches!(c, '\u{061C}' | '\u{200E}' | '\u{200F}' | '\u{202A}'..='\u{202E}' | '\u{2066}'..='\u{2069}');
    if name.trim().is_empty() || name.chars().count() > NAME_MAX_CHARS {
        Some(format!("must be 1 to {NAME_MAX_CHARS} characters, not all blank"))
    } else if name.chars().any(|c| c.is_control() || bidi(c)) {
        Some("must be plain text: no control characters or bidirectional overrides".into())
    } else {
        None
    }
}
