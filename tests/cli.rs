//! End-to-end tests of the `nerfgrasp` binary: what a user types, what lands on disk, and how
//! bad input is reported. One test binary; the modules group the commands.

mod cli {
    pub mod common;
    mod dataset;
    mod docs;
    mod fuzz;
    mod grasps;
    mod learning;
    mod outputs;
    mod render;
    mod scenes;
    #[cfg(feature = "viewer")]
    mod view;
}

/// The test binary's allocator: the system allocator, noting the largest single request each
/// thread makes, for the fuzz harness (`cli::fuzz`). Counting per thread keeps one fuzz case's
/// allocations apart from those of the tests running beside it (cargo runs tests on several
/// threads); work a loader hands to other threads (none of them does today) would not be seen.
pub mod alloc_probe {
    use std::alloc::{GlobalAlloc, Layout, System};
    use std::cell::Cell;

    /// The largest single allocation a fuzz case may request: 1 GiB. On a thread between
    /// [`start`] and [`stop`], a larger request is noted and refused (a null pointer, which
    /// Rust reports as an allocation failure), so that an input asking for terabytes fails its
    /// case instead of taking the machine's memory.
    pub const LIMIT: usize = 1 << 30;

    thread_local! {
        // `const` initialised and without a destructor: reading them never allocates, which
        // an allocator must not do.
        static LARGEST: Cell<usize> = const { Cell::new(0) };
        static ARMED: Cell<bool> = const { Cell::new(false) };
    }

    pub struct Probe;

    /// Note a request of `size` bytes; whether it may go to the system allocator.
    fn admit(size: usize) -> bool {
        let _ = LARGEST.try_with(|largest| {
            if size > largest.get() {
                largest.set(size);
            }
        });
        size <= LIMIT || !ARMED.try_with(Cell::get).unwrap_or(false)
    }

    // SAFETY: every request is passed on to `System` unchanged, or refused with a null pointer,
    // which `GlobalAlloc` allows.
    unsafe impl GlobalAlloc for Probe {
        unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
            if !admit(layout.size()) {
                return std::ptr::null_mut();
            }
            // SAFETY: the caller's guarantees for `layout` are System's.
            unsafe { System.alloc(layout) }
        }

        unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
            if !admit(layout.size()) {
                return std::ptr::null_mut();
            }
            // SAFETY: as for `alloc`.
            unsafe { System.alloc_zeroed(layout) }
        }

        unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
            // SAFETY: `ptr` came from System with this layout.
            unsafe { System.dealloc(ptr, layout) }
        }

        unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
            if !admit(new_size) {
                return std::ptr::null_mut();
            }
            // SAFETY: `ptr` came from System with `layout`; the caller's guarantees hold.
            unsafe { System.realloc(ptr, layout, new_size) }
        }
    }

    /// Start counting this thread's requests afresh, refusing those over [`LIMIT`].
    pub fn start() {
        LARGEST.set(0);
        ARMED.set(true);
    }

    /// Stop refusing; the largest single request since [`start`], in bytes.
    pub fn stop() -> usize {
        ARMED.set(false);
        LARGEST.get()
    }
}

#[global_allocator]
static ALLOCATOR: alloc_probe::Probe = alloc_probe::Probe;
