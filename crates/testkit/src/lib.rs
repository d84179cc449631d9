//! What mountsim's tests share (a dev-dependency only, never built into the product).
//!
//! [`CountingAllocator`]: the real-time promise — the stepping thread allocates nothing per tick —
//! is tested by installing it as the test binary's global allocator and reading
//! [`allocations`] on the stepping thread before and after the ticks:
//!
//! ```ignore
//! #[global_allocator]
//! static GLOBAL: mountsim_testkit::CountingAllocator = mountsim_testkit::CountingAllocator;
//! ```

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// The system allocator, counting allocations and reallocations per thread.
pub struct CountingAllocator;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; the counter is thread-local and never allocates.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|a| a.set(a.get() + 1));
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|a| a.set(a.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Allocations and reallocations the calling thread has made so far (counted only while
/// [`CountingAllocator`] is the global allocator).
pub fn allocations() -> u64 {
    ALLOCATIONS.with(|a| a.get())
}
