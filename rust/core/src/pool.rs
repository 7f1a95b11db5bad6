//! Thread pools made again in a forked child: the process's pool for parallel work asked for
//! outside a batch (a planner's candidate pushes, the sweep-pose search), and a batch's own
//! ([`ProcessPool`]).
//!
//! A rayon pool does not survive `fork`: the child inherits the pool's state but not its
//! threads, so its first parallel call waits forever. Python forks (multiprocessing's
//! default on Linux, `ProcessPoolExecutor` in the experiment), so these pools remember the
//! process that made them and a child makes its own. A parent's pool is left as it is in
//! the child, never dropped: its threads do not exist there, and dropping it would signal
//! them.

use std::sync::Mutex;

/// The pool and the process it belongs to.
static POOL: Mutex<Option<(u32, &'static rayon::ThreadPool)>> = Mutex::new(None);

/// This process's pool, made on first use (`None` if the threads cannot be started).
fn pool() -> Option<&'static rayon::ThreadPool> {
    let pid = std::process::id();
    let mut slot = POOL.lock().unwrap_or_else(|e| e.into_inner());
    match *slot {
        Some((owner, pool)) if owner == pid => Some(pool),
        _ => {
            let pool: &'static rayon::ThreadPool = Box::leak(Box::new(build(0).ok()?));
            *slot = Some((pid, pool));
            Some(pool)
        }
    }
}

/// Runs `f`, and the parallel iterators inside it, on this process's pool, or on the current
/// pool when called from one of its threads (a batch's).
pub fn install<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    if rayon::current_thread_index().is_some() {
        return f();
    }
    match pool() {
        Some(pool) => pool.install(f),
        None => f(),
    }
}

/// A pool of a fixed number of threads that belongs to one process: used from a process
/// forked from the one that made it, it is made again there.
pub struct ProcessPool {
    /// Threads asked for (0: one per core).
    threads: usize,
    /// The process the pool belongs to.
    owner: u32,
    /// The pool (`None` while one could not be made in a forked child).
    pool: Option<rayon::ThreadPool>,
}

impl ProcessPool {
    /// A pool of `threads` threads (0: one per core) for this process.
    pub fn new(threads: usize) -> Result<ProcessPool, rayon::ThreadPoolBuildError> {
        Ok(ProcessPool {
            threads,
            owner: std::process::id(),
            pool: Some(build(threads)?),
        })
    }

    /// Threads in the pool.
    pub fn current_num_threads(&self) -> usize {
        self.pool
            .as_ref()
            .map_or(1, rayon::ThreadPool::current_num_threads)
    }

    /// Runs `f`, and the parallel iterators inside it, on the pool, made again first in a
    /// forked child; on the calling thread alone if the child cannot start threads (the
    /// results are the same on any number of threads).
    pub fn install<R: Send>(&mut self, f: impl FnOnce() -> R + Send) -> R {
        let pid = std::process::id();
        if self.owner != pid {
            std::mem::forget(self.pool.take());
            self.owner = pid;
        }
        if self.pool.is_none() {
            self.pool = build(self.threads).ok();
        }
        match &self.pool {
            Some(pool) => pool.install(f),
            None => f(),
        }
    }
}

impl Drop for ProcessPool {
    fn drop(&mut self) {
        if self.owner != std::process::id() {
            std::mem::forget(self.pool.take());
        }
    }
}

/// A rayon pool of `threads` threads (0: one per core).
fn build(threads: usize) -> Result<rayon::ThreadPool, rayon::ThreadPoolBuildError> {
    rayon::ThreadPoolBuilder::new().num_threads(threads).build()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rayon::prelude::*;

    #[test]
    fn work_runs_on_the_process_pool_and_stays_on_a_callers_pool() {
        let sum: u64 = install(|| {
            assert!(rayon::current_thread_index().is_some());
            (0..1000u64).into_par_iter().sum()
        });
        assert_eq!(sum, 499_500);
        let outer = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let inside = outer.install(|| install(rayon::current_num_threads));
        assert_eq!(inside, 1);
        let mut own = ProcessPool::new(2).unwrap();
        assert_eq!(own.current_num_threads(), 2);
        assert_eq!(own.install(rayon::current_num_threads), 2);
    }
}
