//! Running out of memory as a message and exit code 1, never an abort.
//!
//! Rust's standard collections abort the process when an allocation fails (`memory
//! allocation of N bytes failed`, then SIGABRT), and the hook that would change this is not
//! stable. The large buffers of the offline commands (feature matrices, the study's cache,
//! PCA projections, recordings as read) are therefore obtained with `try_reserve` and fail with
//! the crate's own error naming what was being allocated and its size. Every other allocation
//! can still be the one that crosses an address-space limit (`ulimit -v`) once the large ones
//! fit; [`ReportingAlloc`], the command-line program's global allocator, turns such a failure
//! into a one-line message on stderr and exit code 1.
//!
//! A fallible request must still see its failure, so that its caller can name what it was
//! allocating: code that calls `try_reserve` wraps the call in [`fallible`], and the allocator
//! then returns the null pointer as usual instead of ending the process.
//!
//! ```
//! // Without the reporting allocator installed, `fallible` only runs the closure.
//! let mut v: Vec<u8> = Vec::new();
//! assert!(wristemg_core::alloc::fallible(|| v.try_reserve_exact(16)).is_ok());
//! ```
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

thread_local! {
    /// How many [`fallible`] calls are running on this thread.
    static FALLIBLE: Cell<u32> = const { Cell::new(0) };
    /// Whether this thread is the one reporting a failed allocation (see [`ReportingAlloc`]).
    static REPORTER: Cell<bool> = const { Cell::new(false) };
}

/// Runs `f`, a fallible allocation (`Vec::try_reserve_exact` and the like), with
/// [`ReportingAlloc`] told that its caller handles a failure: the allocator then returns the
/// null pointer (so `try_reserve` gives its error) instead of ending the process.
pub fn fallible<R>(f: impl FnOnce() -> R) -> R {
    struct Leave;
    impl Drop for Leave {
        fn drop(&mut self) {
            let _ = FALLIBLE.try_with(|c| c.set(c.get().saturating_sub(1)));
        }
    }
    let _ = FALLIBLE.try_with(|c| c.set(c.get() + 1));
    let _leave = Leave;
    f()
}

/// Gives back the unused end of `v`'s buffer (past its length), as `Vec::shrink_to_fit`
/// does, but fallibly: `false`, with `v` unchanged, when the allocator refuses (where
/// `shrink_to_fit` would end the process). The request runs inside [`fallible`].
///
/// Why by hand: the standard library has no fallible shrink, and a buffer cut down in place
/// (a projection written over its own input) must not keep its old size for the rest of
/// its life. An address-space limit would hardly refuse a smaller block, but a test
/// allocator that refuses by size does ([`RefusingAlloc`]), and the program's rule is an
/// error naming the buffer, never an abort.
///
/// ```
/// let mut v: Vec<f64> = Vec::with_capacity(100);
/// v.extend([1.0, 2.0, 3.0]);
/// assert!(wristemg_core::alloc::try_shrink(&mut v));
/// assert_eq!((v.len(), v.capacity(), &v[..]), (3, 3, &[1.0, 2.0, 3.0][..]));
/// ```
pub fn try_shrink<T>(v: &mut Vec<T>) -> bool {
    let (len, cap) = (v.len(), v.capacity());
    if len == cap || std::mem::size_of::<T>() == 0 {
        return true;
    }
    if len == 0 {
        *v = Vec::new();
        return true;
    }
    let (Ok(old), Ok(new)) = (Layout::array::<T>(cap), Layout::array::<T>(len)) else {
        return false;
    };
    let mut held = std::mem::ManuallyDrop::new(std::mem::take(v));
    let ptr = held.as_mut_ptr().cast::<u8>();
    // SAFETY: `ptr` is the buffer of a `Vec<T>` of capacity `cap`, allocated by the global
    // allocator with `Layout::array::<T>(cap)` (`old`; the layout `Vec` documents for its
    // buffer), and `held` no longer owns it past this call unless it is handed back below.
    // `new.size()` is non-zero (`len > 0`, `T` not zero-sized) and, rounded up to the
    // alignment, within `isize::MAX` (`Layout::array` checked it).
    let p = fallible(|| unsafe { std::alloc::realloc(ptr, old, new.size()) });
    if p.is_null() {
        // The old block is untouched on failure: `held` still owns it.
        *v = std::mem::ManuallyDrop::into_inner(held);
        return false;
    }
    // SAFETY: `p` is a block of the global allocator of `len * size_of::<T>()` bytes with
    // `T`'s alignment (`realloc` keeps the layout's alignment), holding the first `len`
    // initialised values moved from the old block; the old block is no longer valid, and
    // `held` (which pointed to it) is never used or dropped again.
    *v = unsafe { Vec::from_raw_parts(p.cast::<T>(), len, len) };
    true
}

/// What [`ReportingAlloc`] runs before it ends the process: the program's last words.
///
/// The hook gets the report line under way and may append to it (it must not allocate: the
/// line is a fixed buffer, and the allocator that just failed is the one it would use). It
/// runs on the thread whose allocation failed, once per process, before the message is
/// written; a hook that panics is caught and the exit goes ahead.
pub type OutOfMemoryHook = fn(&mut dyn std::fmt::Write);

/// The hook [`ReportingAlloc`] calls. (A `Mutex` neither allocates nor is held across an
/// allocation here, so the failing thread can always take it.)
static HOOK: Mutex<Option<OutOfMemoryHook>> = Mutex::new(None);

/// Sets the hook that [`ReportingAlloc`] runs after a failed allocation and before it ends
/// the process (replacing any earlier one). The real-time engine uses it to send zero torque
/// to its sinks before the program exits (`wristemg_stream`).
///
/// ```
/// fn last_words(line: &mut dyn std::fmt::Write) {
///     let _ = line.write_str("; zero torque sent");
/// }
/// wristemg_core::alloc::set_out_of_memory_hook(last_words);
/// ```
pub fn set_out_of_memory_hook(hook: OutOfMemoryHook) {
    if let Ok(mut h) = HOOK.lock() {
        *h = Some(hook);
    }
}

/// Runs the hook set by [`set_out_of_memory_hook`], if any, catching a panic.
fn run_hook(line: &mut Line) {
    let hook = HOOK.lock().map(|h| *h).unwrap_or(None);
    if let Some(hook) = hook {
        let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| hook(line)));
    }
}

/// Whether the current thread is inside [`fallible`].
fn in_fallible() -> bool {
    FALLIBLE.try_with(|c| c.get() > 0).unwrap_or(false)
}

/// The system allocator, except that a failed allocation outside [`fallible`] writes
/// `<prefix>out of memory: could not allocate N MB (...)` (or N bytes, below 0.1 MB) to stderr and ends the process with
/// exit code 1 (stdout is flushed as by [`std::process::exit`]) instead of aborting.
///
/// Install it in a program with `#[global_allocator]`:
///
/// ```
/// use wristemg_core::alloc::ReportingAlloc;
/// #[global_allocator]
/// static ALLOC: ReportingAlloc = ReportingAlloc::new("myprog: error: ");
/// fn main() {}
/// ```
#[derive(Debug)]
pub struct ReportingAlloc {
    prefix: &'static str,
}

impl ReportingAlloc {
    /// The allocator, its message starting with `prefix` (e.g. `wristemg: error: `).
    pub const fn new(prefix: &'static str) -> Self {
        Self { prefix }
    }

    #[cold]
    fn failed(&self, bytes: usize) {
        if in_fallible() {
            return;
        }
        // One report per process. A failure on the thread that is reporting (the report or
        // the exit itself allocating) returns null, which aborts as without this allocator;
        // one on any other thread waits for the exit under way, so that the message stays
        // the only line and the exit code 1.
        static REPORTING: AtomicBool = AtomicBool::new(false);
        if REPORTING.swap(true, Ordering::SeqCst) {
            if REPORTER.try_with(Cell::get).unwrap_or(true) {
                return;
            }
            // (`sleep` is a system call; parking could allocate the thread's handle.)
            loop {
                std::thread::sleep(std::time::Duration::from_secs(1));
            }
        }
        let _ = REPORTER.try_with(|r| r.set(true));
        let mut line = Line::default();
        let _ = if bytes < 100_000 {
            std::fmt::Write::write_fmt(
                &mut line,
                format_args!(
                    "{}out of memory: could not allocate {bytes} bytes",
                    self.prefix
                ),
            )
        } else {
            std::fmt::Write::write_fmt(
                &mut line,
                format_args!(
                    "{}out of memory: could not allocate {:.1} MB",
                    self.prefix,
                    bytes as f64 / 1e6
                ),
            )
        };
        let _ = std::fmt::Write::write_str(
            &mut line,
            " (free memory, raise the limit, or select fewer recordings, channels or \
             instances)",
        );
        run_hook(&mut line);
        line.end_line();
        let _ = std::io::Write::write_all(&mut std::io::stderr(), line.as_bytes());
        std::process::exit(1);
    }
}

// SAFETY: every method forwards to `System` with the same arguments and returns its result;
// `failed` only runs when `System` returned null and either returns (the caller then sees
// null, as from `System`), ends the process, or waits for another thread to end it.
unsafe impl GlobalAlloc for ReportingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: the caller's contract for `alloc`, passed on.
        let p = unsafe { System.alloc(layout) };
        if p.is_null() {
            self.failed(layout.size());
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: as `alloc`.
        let p = unsafe { System.alloc_zeroed(layout) };
        if p.is_null() {
            self.failed(layout.size());
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System` through this allocator, with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: as `dealloc`; the caller's contract for `new_size`.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if p.is_null() {
            self.failed(new_size);
        }
        p
    }
}

/// For tests of the out-of-memory paths: the system allocator, except that while
/// [`RefusingAlloc::refusing`] runs, every allocation whose size falls in its band fails (the
/// null pointer), as an address-space limit refuses the one allocation that crosses it. A
/// test binary installs it as its `#[global_allocator]`, so that the tests themselves need no
/// `unsafe` code (the workspace forbids it everywhere but this file).
///
/// The band must hold only the fallible allocations under test: an ordinary allocation in it
/// aborts the test binary, as any failed allocation does without [`ReportingAlloc`].
///
/// ```
/// use wristemg_core::alloc::RefusingAlloc;
/// #[global_allocator]
/// static ALLOC: RefusingAlloc = RefusingAlloc::new();
/// fn main() {
///     let (r, refused) = ALLOC.refusing(1000, 1001, || Vec::<u8>::new().try_reserve_exact(1000));
///     assert!(r.is_err() && refused == 1);
///     let (r, refused) = ALLOC.refusing(1000, 1001, || Vec::<u8>::new().try_reserve_exact(999));
///     assert!(r.is_ok() && refused == 0);
/// }
/// ```
#[derive(Debug)]
pub struct RefusingAlloc {
    /// Allocations of `lo <= size < hi` bytes fail (none while `lo` is `usize::MAX`).
    lo: AtomicUsize,
    hi: AtomicUsize,
    /// How many were refused since the band was set.
    refused: AtomicUsize,
    /// One band at a time: tests run on several threads of one process.
    serial: Mutex<()>,
}

impl RefusingAlloc {
    /// The allocator, refusing nothing until [`RefusingAlloc::refusing`] is called.
    pub const fn new() -> Self {
        Self {
            lo: AtomicUsize::new(usize::MAX),
            hi: AtomicUsize::new(usize::MAX),
            refused: AtomicUsize::new(0),
            serial: Mutex::new(()),
        }
    }

    /// Runs `f` with the allocations of `lo..hi` bytes refused (on every thread); returns its
    /// result and how many allocations were refused. Calls from several threads take turns.
    pub fn refusing<R>(&self, lo: usize, hi: usize, f: impl FnOnce() -> R) -> (R, usize) {
        let _turn = self.serial.lock().unwrap_or_else(|e| e.into_inner());
        /// Lifts the band even when `f` panics.
        struct Lift<'a>(&'a RefusingAlloc);
        impl Drop for Lift<'_> {
            fn drop(&mut self) {
                self.0.lo.store(usize::MAX, Ordering::SeqCst);
                self.0.hi.store(usize::MAX, Ordering::SeqCst);
            }
        }
        self.refused.store(0, Ordering::SeqCst);
        self.hi.store(hi, Ordering::SeqCst);
        self.lo.store(lo, Ordering::SeqCst);
        let lift = Lift(self);
        let r = f();
        drop(lift);
        (r, self.refused.load(Ordering::SeqCst))
    }

    fn refuse(&self, size: usize) -> bool {
        let r = size >= self.lo.load(Ordering::Relaxed) && size < self.hi.load(Ordering::Relaxed);
        if r {
            self.refused.fetch_add(1, Ordering::SeqCst);
        }
        r
    }
}

impl Default for RefusingAlloc {
    fn default() -> Self {
        Self::new()
    }
}

// SAFETY: every method either forwards to `System` with the same arguments and returns its
// result, or returns the null pointer without touching memory (an allocation failure, which
// every caller of a global allocator handles).
unsafe impl GlobalAlloc for RefusingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if self.refuse(layout.size()) {
            return std::ptr::null_mut();
        }
        // SAFETY: the caller's contract for `alloc`, passed on.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if self.refuse(layout.size()) {
            return std::ptr::null_mut();
        }
        // SAFETY: as `alloc`.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System` through this allocator, with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if self.refuse(new_size) {
            return std::ptr::null_mut();
        }
        // SAFETY: as `dealloc`; the caller's contract for `new_size`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// A message formatted without allocating (the allocator cannot allocate to report).
struct Line {
    buf: [u8; 512],
    len: usize,
}

impl Default for Line {
    fn default() -> Self {
        Self {
            buf: [0; 512],
            len: 0,
        }
    }
}

impl Line {
    /// Ends the line with a newline, over the last byte if the buffer is full.
    fn end_line(&mut self) {
        self.len = self.len.min(self.buf.len() - 1);
        self.buf[self.len] = b'\n';
        self.len += 1;
    }

    fn as_bytes(&self) -> &[u8] {
        &self.buf[..self.len]
    }
}

impl std::fmt::Write for Line {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        // Cut at the end of the buffer (the message fits in it).
        let n = s.len().min(self.buf.len() - self.len);
        self.buf[self.len..self.len + n].copy_from_slice(&s.as_bytes()[..n]);
        self.len += n;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fallible_nests_and_unwinds_its_count() {
        assert!(!in_fallible());
        fallible(|| {
            assert!(in_fallible());
            fallible(|| assert!(in_fallible()));
            assert!(in_fallible());
        });
        assert!(!in_fallible());
        let r = std::panic::catch_unwind(|| fallible(|| panic!("inside")));
        assert!(r.is_err());
        assert!(!in_fallible(), "a panic inside leaves the count as it was");
    }

    #[test]
    fn the_line_formats_without_overflowing() {
        let mut l = Line::default();
        let long = "x".repeat(600);
        std::fmt::Write::write_str(&mut l, &long).unwrap();
        assert_eq!(l.as_bytes().len(), 512);
        l.end_line();
        assert_eq!(
            l.as_bytes().len(),
            512,
            "the newline replaces the last byte"
        );
        assert_eq!(l.as_bytes().last(), Some(&b'\n'));
        let mut l = Line::default();
        std::fmt::Write::write_fmt(&mut l, format_args!("{:.1} MB", 87_300_000f64 / 1e6)).unwrap();
        assert_eq!(l.as_bytes(), b"87.3 MB");
    }
}
