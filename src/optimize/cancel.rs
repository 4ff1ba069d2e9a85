//! Cooperative cancellation: a caller that must bound a computation (the
//! service's workers) sets a deadline for the current thread, and the SQP
//! gives up between iterations once it has passed. Without a deadline
//! nothing is ever cancelled.

use std::cell::Cell;
use std::time::Instant;

thread_local! {
    static DEADLINE: Cell<Option<Instant>> = const { Cell::new(None) };
}

/// Runs `f` with `deadline` in force on this thread (restoring the previous one after).
pub(crate) fn with_deadline<T>(deadline: Instant, f: impl FnOnce() -> T) -> T {
    /// Puts the previous deadline back, also when `f` panics (the worker lives on).
    struct Restore(Option<Instant>);
    impl Drop for Restore {
        fn drop(&mut self) {
            DEADLINE.with(|d| d.set(self.0));
        }
    }
    let _restore = Restore(DEADLINE.with(|d| d.replace(Some(deadline))));
    f()
}

/// Whether this thread's deadline has passed.
pub(crate) fn expired() -> bool {
    DEADLINE.with(Cell::get).is_some_and(|d| Instant::now() >= d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn only_a_passed_deadline_cancels() {
        assert!(!expired());
        assert!(with_deadline(Instant::now(), expired));
        assert!(!with_deadline(Instant::now() + Duration::from_secs(60), expired));
        assert!(!expired());
        let past = std::panic::catch_unwind(|| with_deadline(Instant::now(), || panic!("a bug")));
        assert!(past.is_err() && !expired(), "a panic leaves no deadline behind");
    }
}
