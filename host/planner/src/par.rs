//! A parallel map over an index range on scoped threads (the table
//! build; no thread pool is kept between plans).

/// The shortest range shared out among threads ([`map`], the tables'
/// per-viewpoint rows): below it a thread costs more than it saves.
pub const MIN_SHARED: usize = 512;

/// `(0..n).map(f)` computed on up to `threads` threads in contiguous
/// chunks, in order. One thread, or a range shorter than [`MIN_SHARED`],
/// runs on the calling thread.
pub fn map<T: Send>(n: usize, threads: usize, f: impl Fn(usize) -> T + Sync) -> Vec<T> {
    let threads = threads.clamp(1, n.max(1));
    if threads == 1 || n < MIN_SHARED {
        return (0..n).map(f).collect();
    }
    let chunk = n.div_ceil(threads);
    let f = &f;
    std::thread::scope(|sc| {
        let handles: Vec<_> = (0..threads)
            .map(|k| {
                sc.spawn(move || {
                    (k * chunk..((k + 1) * chunk).min(n))
                        .map(f)
                        .collect::<Vec<T>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    })
}
