//! SIGINT and SIGTERM during a run: one line on stderr saying where the run stopped (its last
//! checkpoint) and the command that resumes it, then exit code 130 (SIGINT) or 143 (SIGTERM).
//! The outputs need nothing more: checkpoints and finished files are written atomically, and a
//! resume cuts the tables back to their checkpoint.
//!
//! The handler only reads what [`watch`] and [`checkpointed`] stored, formats into a stack
//! buffer and calls `write(2)` and `_exit(2)`, all async-signal-safe.

use std::sync::atomic::{AtomicI64, AtomicPtr, Ordering};

/// The resume command, leaked once per process (a handler may not allocate or lock).
static RESUME: AtomicPtr<String> = AtomicPtr::new(std::ptr::null_mut());
/// What a checkpoint counts ("load step", "row"), leaked likewise.
static UNIT: AtomicPtr<String> = AtomicPtr::new(std::ptr::null_mut());
/// The count at the last checkpoint (−1: none yet), and the Newton iterations into the next
/// unit when the checkpoint is inside it (−1: not inside).
static LAST: AtomicI64 = AtomicI64::new(-1);
static INSIDE: AtomicI64 = AtomicI64::new(-1);

/// Installs the handlers for a run whose checkpoints count `unit`s and which `resume` continues.
pub fn watch(resume: String, unit: &str) {
    RESUME.store(Box::into_raw(Box::new(resume)), Ordering::SeqCst);
    UNIT.store(Box::into_raw(Box::new(unit.to_string())), Ordering::SeqCst);
    // SAFETY: `on_signal` is async-signal-safe (see the module doc); installing a handler with
    // `signal` has no other precondition.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t);
    }
}

/// Records that a checkpoint after `k` units was written (and `inside` Newton iterations into
/// the next, for a checkpoint inside it).
pub fn checkpointed(k: u64, inside: Option<u64>) {
    INSIDE.store(inside.map_or(-1, |i| i as i64), Ordering::SeqCst);
    LAST.store(k as i64, Ordering::SeqCst);
}

/// The decimal digits of `v` into the end of `d`; returns where they start.
fn digits(mut v: u64, d: &mut [u8; 20]) -> usize {
    let mut i = d.len();
    loop {
        i -= 1;
        d[i] = b'0' + (v % 10) as u8;
        v /= 10;
        if v == 0 {
            return i;
        }
    }
}

extern "C" fn on_signal(sig: libc::c_int) {
    let mut buf = [0u8; 1024];
    let mut n = 0;
    let mut put = |b: &[u8]| {
        let k = b.len().min(buf.len() - n);
        buf[n..n + k].copy_from_slice(&b[..k]);
        n += k;
    };
    put(if sig == libc::SIGINT { b"\nfemxdem: interrupted (SIGINT): " } else { b"\nfemxdem: terminated (SIGTERM): " });
    let last = LAST.load(Ordering::SeqCst);
    // SAFETY: the pointers were leaked by `watch` and are never freed.
    let (unit, resume) = unsafe { (UNIT.load(Ordering::SeqCst).as_ref(), RESUME.load(Ordering::SeqCst).as_ref()) };
    if last >= 0 {
        put(b"the last checkpoint is after ");
        put(unit.map_or(b"step".as_slice(), |u| u.as_bytes()));
        put(b" ");
        let mut d = [0u8; 20];
        let i = digits(last as u64, &mut d);
        put(&d[i..]);
        let inside = INSIDE.load(Ordering::SeqCst);
        if inside >= 0 {
            put(b" and ");
            let i = digits(inside as u64, &mut d);
            put(&d[i..]);
            put(b" Newton iteration(s) into the next");
        }
        put(b"; continue with `");
    } else {
        put(b"no checkpoint was written yet; start again with `");
    }
    put(resume.map_or(b"the same command with --resume".as_slice(), |r| r.as_bytes()));
    put(b"`\n");
    // SAFETY: write(2) and _exit(2) are async-signal-safe; the buffer lives on this stack.
    unsafe {
        libc::write(2, buf.as_ptr().cast(), n);
        libc::_exit(128 + sig);
    }
}
