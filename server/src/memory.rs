//! Giving the memory of a finished job back to the system.
//!
//! glibc's malloc keeps freed memory in its per-thread arenas: a cancelled `sr` job that had
//! grown to 307 MiB left all of it resident (`cargo bench -p calib-server --bench limits`),
//! so one large job would pin its peak for the life of the process. `malloc_trim(0)` returns
//! the free pages of every arena (glibc >= 2.8 walks all of them); after it the same bench
//! measured 1 MiB above the RSS before the job. This is the workspace's only `unsafe`.

/// Returns free heap pages to the system (a no-op where the C library is not glibc).
pub fn release_free_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    #[allow(unsafe_code)]
    // SAFETY: malloc_trim only walks and releases the allocator's own free lists; it has no
    // preconditions and is thread-safe (it takes each arena's lock).
    unsafe {
        libc::malloc_trim(0);
    }
}

/// Resident set size of this process [bytes] (Linux), for tests and benches.
pub fn resident_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb: u64 = s
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kb * 1024)
}
