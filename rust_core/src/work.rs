//! A count of the elementary steps the spec machinery takes, for tests that
//! check how work grows with an input's size (issue 19: a polygon's
//! vertices, the declared variables, a spec's length, a trace's length) by
//! counting rather than by timing, which no test may depend on.
//!
//! The count is per thread and only ever grows; a caller takes the
//! difference around the call it measures ([`measure`]). The places that
//! add to it are the loops whose length could grow with the input: a
//! polygon's edges visited while preparing and bounding it, the names
//! compared while declaring variables and regions, the tokens the parser
//! looks at, the signal values a monitor evaluation computes. Each adds once
//! per loop, not per element, so the hot paths pay one thread-local add.

use std::cell::Cell;

thread_local! {
    static STEPS: Cell<u64> = const { Cell::new(0) };
}

/// Adds `steps` to this thread's count.
#[inline]
pub fn add(steps: usize) {
    STEPS.with(|s| s.set(s.get().wrapping_add(steps as u64)));
}

/// This thread's count so far.
pub fn steps() -> u64 {
    STEPS.with(Cell::get)
}

/// `f()` and the steps it took on this thread.
pub fn measure<T>(f: impl FnOnce() -> T) -> (T, u64) {
    let before = steps();
    let out = f();
    (out, steps().wrapping_sub(before))
}
