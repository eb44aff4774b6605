//! Parallel stepping of many envs on a thread pool. Each env owns its state and RNG, so results
//! are identical whatever the thread count (the pool only decides who computes which env).

use rayon::prelude::*;

/// Runs `f(i, env, out_chunk)` for every env in parallel, with `out` split into equal chunks.
pub fn par_for_each<E: Send, T: Send>(
    pool: &rayon::ThreadPool,
    envs: &mut [E],
    out: &mut [T],
    chunk: usize,
    f: impl Fn(usize, &mut E, &mut [T]) + Sync,
) {
    assert_eq!(
        out.len(),
        envs.len() * chunk,
        "output buffer does not match env count"
    );
    pool.install(|| {
        envs.par_iter_mut()
            .zip(out.par_chunks_mut(chunk.max(1)))
            .enumerate()
            .for_each(|(i, (e, o))| f(i, e, o));
    });
}

/// A thread pool with `threads` workers (0 = all cores).
pub fn thread_pool(threads: usize) -> rayon::ThreadPool {
    // Building a pool only fails if the OS refuses threads; fall back to one thread then.
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap_or_else(|_| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(1)
                .build()
                .expect("one thread")
        })
}
