//! The two-thread split of a band of rows, written once.
//!
//! Training builds `B` and relighting forms `Ī + B·(…)` band by band; the rows of a band are
//! independent, so each band is cut in two and the halves run on two threads (the boards have
//! two or more cores, and two threads already reach the memory bandwidth there).

/// Rows of a `rows`-row band that the first half takes: `⌈rows / 2⌉`.
pub fn first_half(rows: usize) -> usize {
    rows.div_ceil(2)
}

/// Runs `f` on both halves, the second on a scoped thread and the first on this one, and returns
/// when both are done.
pub fn on_two_threads<T: Send>((first, second): (T, T), f: impl Fn(T) + Sync) {
    std::thread::scope(|s| {
        let f = &f;
        s.spawn(move || f(second));
        f(first);
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_halves_run_and_cover_the_band() {
        for rows in 0..7usize {
            let mut band = vec![0u32; rows * 3];
            let (a, b) = band.split_at_mut(first_half(rows) * 3);
            assert!(a.len() >= b.len() && a.len() - b.len() <= 3);
            on_two_threads((a, b), |half| half.iter_mut().for_each(|v| *v += 1));
            assert!(band.iter().all(|&v| v == 1), "rows {rows}");
        }
    }
}
