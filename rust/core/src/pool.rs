//! The thread pool for parallel work asked for outside a batch (a planner's candidate pushes,
//! the sweep-pose search), made again in a forked child.
//!
//! rayon's global pool does not survive `fork`: the child inherits the pool's state but not
//! its threads, so its first parallel call waits forever. Python forks (multiprocessing's
//! default on Linux, `ProcessPoolExecutor` in the experiment), so this pool remembers the
//! process that made it and a child makes its own.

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
            // A parent's pool is left as it is: its threads do not exist here, and dropping
            // it would signal them.
            let pool: &'static rayon::ThreadPool =
                Box::leak(Box::new(rayon::ThreadPoolBuilder::new().build().ok()?));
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
    }
}
