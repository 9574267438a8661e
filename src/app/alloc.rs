//! The global allocator: the system's, except that an allocation the system refuses ends the
//! process with a clear message on stderr and exit code 1 instead of Rust's abort (exit 134).
//! The memory estimates ([`crate::app::memory`]) refuse, as input errors, the inputs they can
//! see coming; this is the last line for the rest. It adds one null test per allocation, and the
//! hot loops allocate nothing.

use std::alloc::{GlobalAlloc, Layout, System};
use std::io::Write;

/// The system allocator with a clear failure (see the module doc).
pub struct Guarded;

#[global_allocator]
static ALLOCATOR: Guarded = Guarded;

// SAFETY: every call is forwarded to the system allocator with the same arguments; only a null
// result is intercepted, and then the process ends.
unsafe impl GlobalAlloc for Guarded {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = System.alloc(layout);
        if p.is_null() {
            failed(layout.size());
        }
        p
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let p = System.alloc_zeroed(layout);
        if p.is_null() {
            failed(layout.size());
        }
        p
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let p = System.realloc(ptr, layout, new_size);
        if p.is_null() {
            failed(new_size);
        }
        p
    }
}

/// Writes the message without allocating (digits into a stack buffer) and exits with code 1.
fn failed(size: usize) -> ! {
    let mut buf = [0u8; 320];
    let mut n = 0;
    let mut put = |b: &[u8]| {
        let k = b.len().min(buf.len() - n);
        buf[n..n + k].copy_from_slice(&b[..k]);
        n += k;
    };
    put(b"femxdem: runtime failure: out of memory: an allocation of ");
    let mut digits = [0u8; 20];
    let (mut v, mut d) = (size, digits.len());
    loop {
        d -= 1;
        digits[d] = b'0' + (v % 10) as u8;
        v /= 10;
        if v == 0 {
            break;
        }
    }
    put(&digits[d..]);
    put(b" bytes failed (the memory this process may use is the least of ulimit -v, its cgroup's limit and the machine's available memory); give the run more memory or a smaller problem\n");
    let _ = std::io::stderr().write_all(&buf[..n]);
    std::process::exit(1)
}
