//! The rayon pool that runs all CPU work of the service.

/// A dedicated rayon pool. Jobs are started with [`ComputePool::spawn`]; inside, the methods'
/// parallel iterators run on the same pool.
pub struct ComputePool {
    pool: rayon::ThreadPool,
    threads: usize,
}

impl ComputePool {
    /// `threads = 0` means one per core.
    pub fn new(threads: usize) -> Result<Self, rayon::ThreadPoolBuildError> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("calib-compute-{i}"))
            .build()?;
        let threads = pool.current_num_threads();
        Ok(ComputePool { pool, threads })
    }

    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Runs `f` on the pool without blocking the caller.
    pub fn spawn(&self, f: impl FnOnce() + Send + 'static) {
        self.pool.spawn(f);
    }

    /// Runs `f` on the pool and waits (benchmarks, CLI).
    pub fn install<R: Send>(&self, f: impl FnOnce() -> R + Send) -> R {
        self.pool.install(f)
    }
}
