//! A counting global allocator for the fuzz runner: it tracks the bytes in use and their
//! peak, and refuses any allocation that would take the bytes in use past the current case's
//! limit, so that a header claiming 10^12 vertices fails the run (with a message naming the
//! case) instead of swapping the machine.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// The system allocator with counters.
pub struct Counting;

static IN_USE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);
/// Bytes in use beyond which allocations are refused (`usize::MAX`: no limit).
static LIMIT: AtomicUsize = AtomicUsize::new(usize::MAX);
static REFUSED: AtomicBool = AtomicBool::new(false);

/// The bytes allocated and not freed.
pub fn in_use() -> usize {
    IN_USE.load(Ordering::Relaxed)
}

/// The peak of `in_use` since the last `reset_peak`.
pub fn peak() -> usize {
    PEAK.load(Ordering::Relaxed)
}

/// Starts a new peak at the bytes in use now.
pub fn reset_peak() {
    PEAK.store(in_use(), Ordering::Relaxed);
}

/// Refuses allocations that would take the bytes in use past `limit`.
pub fn set_limit(limit: usize) {
    LIMIT.store(limit, Ordering::Relaxed);
}

/// Says on stderr (without allocating) why the process is about to abort.
fn say_refused(size: usize) {
    if REFUSED.swap(true, Ordering::Relaxed) {
        return;
    }
    let mut text = *b"fuzz: FAILED: the reader asked for 0000000000000000 bytes more than the file can justify; the input is in target/fuzz/current/\n";
    let mut value = size;
    let digits = &mut text[35..51];
    for d in digits.iter_mut().rev() {
        *d = b'0' + (value % 10) as u8;
        value /= 10;
    }
    // SAFETY: writes a fixed buffer that lives for the call to the standard error descriptor.
    unsafe {
        libc::write(2, text.as_ptr().cast(), text.len());
    }
}

// SAFETY: every call forwards to `System` with the same layout; the counters only observe.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let size = layout.size();
        let now = IN_USE.fetch_add(size, Ordering::Relaxed) + size;
        if now > LIMIT.load(Ordering::Relaxed) {
            IN_USE.fetch_sub(size, Ordering::Relaxed);
            say_refused(size);
            return std::ptr::null_mut();
        }
        PEAK.fetch_max(now, Ordering::Relaxed);
        // SAFETY: the caller's layout is passed on unchanged.
        let p = unsafe { System.alloc(layout) };
        if p.is_null() {
            IN_USE.fetch_sub(size, Ordering::Relaxed);
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        IN_USE.fetch_sub(layout.size(), Ordering::Relaxed);
        // SAFETY: `ptr` came from `alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let old = layout.size();
        if new_size > old {
            let grow = new_size - old;
            let now = IN_USE.fetch_add(grow, Ordering::Relaxed) + grow;
            if now > LIMIT.load(Ordering::Relaxed) {
                IN_USE.fetch_sub(grow, Ordering::Relaxed);
                say_refused(grow);
                return std::ptr::null_mut();
            }
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        // SAFETY: `ptr` came from `alloc` with `layout`; the caller guarantees `new_size`.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if p.is_null() {
            if new_size > old {
                IN_USE.fetch_sub(new_size - old, Ordering::Relaxed);
            }
        } else if new_size < old {
            IN_USE.fetch_sub(old - new_size, Ordering::Relaxed);
        }
        p
    }
}
