//! Memory facts for reports: heap in use (a counting allocator the binary
//! installs), peak resident memory, and how much of a mapped file is resident.

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

static HEAP: AtomicUsize = AtomicUsize::new(0);
static HEAP_PEAK: AtomicUsize = AtomicUsize::new(0);

/// The system allocator, counting bytes in use and their peak.
pub struct CountingAlloc;

// SAFETY: forwards to `System` unchanged; the counters are only statistics.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = System.alloc(layout);
        if !p.is_null() {
            let now = HEAP.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            HEAP_PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout);
        HEAP.fetch_sub(layout.size(), Ordering::Relaxed);
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let p = System.realloc(ptr, layout, new_size);
        if !p.is_null() {
            if new_size >= layout.size() {
                let now = HEAP.fetch_add(new_size - layout.size(), Ordering::Relaxed)
                    + (new_size - layout.size());
                HEAP_PEAK.fetch_max(now, Ordering::Relaxed);
            } else {
                HEAP.fetch_sub(layout.size() - new_size, Ordering::Relaxed);
            }
        }
        p
    }
}

/// Heap bytes in use and their peak, if [`CountingAlloc`] is installed (else 0).
pub fn heap() -> (u64, u64) {
    (
        HEAP.load(Ordering::Relaxed) as u64,
        HEAP_PEAK.load(Ordering::Relaxed) as u64,
    )
}

/// Peak resident set size of this process (Linux; `None` elsewhere).
pub fn peak_rss() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    Some(line.split_whitespace().nth(1)?.parse::<u64>().ok()? * 1024)
}

/// Resident bytes of `path` in this process's mappings of it (Linux; `None`
/// where unknown), at most the file's size: the kernel counts whole pages,
/// and each mapping of one file apart.
pub fn mapped_resident(path: &Path) -> Option<u64> {
    let path = std::fs::canonicalize(path).ok()?;
    let size = std::fs::metadata(&path).ok()?.len();
    // The path is the line's last field: a space comes before it.
    let want = format!(" {}", path.to_str()?);
    let smaps = std::fs::read_to_string("/proc/self/smaps").ok()?;
    let mut total = 0;
    let mut inside = false;
    for line in smaps.lines() {
        let first = line.split_whitespace().next().unwrap_or("");
        if first.contains('-') && first.chars().all(|c| c.is_ascii_hexdigit() || c == '-') {
            inside = line.ends_with(&want);
        } else if inside && first == "Rss:" {
            total += line.split_whitespace().nth(1)?.parse::<u64>().ok()? * 1024;
        }
    }
    Some(total.min(size))
}
