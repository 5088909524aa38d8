//! A caching global allocator for the binaries.
//!
//! A training step allocates the same few hundred large buffers (activations and gradients of
//! tens of MiB) every step. The system allocator returns such blocks to the kernel on free, so
//! every step pays again for page faults and page zeroing — measured at 10–25% of a training
//! step on this project's reference machine. [`CachingAlloc`] keeps freed blocks of at least
//! [`MIN_CACHED`] bytes in a small fixed table (no allocation while holding its lock) and hands
//! them out again for requests of the same size and alignment; everything else goes straight
//! to [`System`]. At most [`MAX_CACHED`] bytes are held.
//!
//! The library never installs it; `main.rs` and the benches do, with
//! `#[global_allocator] static ALLOC: kinirl::alloc::CachingAlloc = kinirl::alloc::CachingAlloc;`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Mutex;

/// Blocks smaller than this are not cached. 16 KiB takes in the MDP's 80 × 80 single-precision
/// maps (25 KiB), which the system allocator otherwise returned to the kernel on free, so that
/// every sample page-faulted on them again.
pub const MIN_CACHED: usize = 1 << 14;
/// Upper bound on the bytes held in the cache.
pub const MAX_CACHED: usize = 4 << 30;
const SLOTS: usize = 1024;

struct Cache {
    /// `(size, align, address)`; size 0 marks an empty slot.
    slots: [(usize, usize, usize); SLOTS],
    held: usize,
}

static CACHE: Mutex<Cache> = Mutex::new(Cache { slots: [(0, 0, 0); SLOTS], held: 0 });

/// The caching allocator (see the module documentation).
pub struct CachingAlloc;

impl CachingAlloc {
    fn take(layout: Layout) -> Option<*mut u8> {
        let mut cache = CACHE.lock().ok()?;
        let slot = cache.slots.iter().position(|&(s, a, _)| s == layout.size() && a == layout.align())?;
        let (size, _, addr) = cache.slots[slot];
        cache.slots[slot] = (0, 0, 0);
        cache.held -= size;
        Some(addr as *mut u8)
    }
}

// SAFETY: every block handed out comes from `System` with the same size and alignment as the
// request it serves, and a block sits in the table only while nobody owns it.
unsafe impl GlobalAlloc for CachingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if layout.size() >= MIN_CACHED {
            if let Some(p) = Self::take(layout) {
                return p;
            }
        }
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if layout.size() >= MIN_CACHED {
            if let Some(p) = Self::take(layout) {
                unsafe { std::ptr::write_bytes(p, 0, layout.size()) };
                return p;
            }
        }
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if layout.size() < MIN_CACHED && new_size < MIN_CACHED {
            return unsafe { System.realloc(ptr, layout, new_size) };
        }
        // SAFETY: the new layout keeps the alignment and `new_size` is non-zero per the
        // `GlobalAlloc::realloc` contract.
        let new_layout = unsafe { Layout::from_size_align_unchecked(new_size, layout.align()) };
        let new = unsafe { self.alloc(new_layout) };
        if !new.is_null() {
            unsafe {
                std::ptr::copy_nonoverlapping(ptr, new, layout.size().min(new_size));
                self.dealloc(ptr, layout);
            }
        }
        new
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        if layout.size() >= MIN_CACHED {
            if let Ok(mut cache) = CACHE.lock() {
                if cache.held + layout.size() <= MAX_CACHED {
                    if let Some(slot) = cache.slots.iter().position(|&(s, _, _)| s == 0) {
                        cache.slots[slot] = (layout.size(), layout.align(), ptr as usize);
                        cache.held += layout.size();
                        return;
                    }
                }
            }
        }
        unsafe { System.dealloc(ptr, layout) }
    }
}
