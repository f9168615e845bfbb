//! Set-up results kept per process: the hover trim ([`crate::trim`]) and the flight's hover
//! start ([`crate::flight`]) are found by Newton iterations that every flight set-up, every
//! sweep point and every point a worker process flies would otherwise repeat with the same
//! inputs.
//!
//! A [`Memo`] is a process-wide table from a key to a value computed once:
//!
//! - The key is the `Debug` text of every input the computation reads ([`key_of`]). `Debug`
//!   writes each `f64` as the shortest decimal that reads back to the same bits (and `-0.0` as
//!   `-0.0`), so two inputs have the same key only when every number in them has the same bits
//!   (NaN payloads aside; set-up refuses non-finite inputs). A key that says too much costs
//!   only a repeated computation, never a wrong value.
//! - A repeated call returns a clone of what the first call computed: the same bits.
//! - Thread-safe (in-process sweeps fly points on several threads): the table is locked only
//!   to find a key's cell; a second thread asking for a key being computed waits for that
//!   computation instead of repeating it.
//! - Bounded: past `capacity` keys the oldest is dropped (it is recomputed if asked again).
//!
//! Computations that fail are not kept (the caller keeps `Result`s only when it can rebuild
//! the error); a computation that panics leaves no value and the next call computes again.

use std::collections::{HashMap, VecDeque};
use std::fmt::Debug;
use std::sync::{Arc, Mutex, OnceLock};

type Cells<T> = (HashMap<String, Arc<OnceLock<T>>>, VecDeque<String>);

/// A process-wide table of values computed once per key (see the module docs).
pub struct Memo<T> {
    cells: OnceLock<Mutex<Cells<T>>>,
    capacity: usize,
}

/// The key of a computation's inputs: their `Debug` text (see the module docs).
pub fn key_of(inputs: &impl Debug) -> String {
    format!("{inputs:?}")
}

impl<T: Clone> Memo<T> {
    pub const fn new(capacity: usize) -> Self {
        Self {
            cells: OnceLock::new(),
            capacity,
        }
    }

    /// The value kept for `key`, or `compute()` kept and returned.
    pub fn get_or_compute(&self, key: String, compute: impl FnOnce() -> T) -> T {
        let cell = {
            let Ok(mut guard) = self.cells.get_or_init(Default::default).lock() else {
                // A thread panicked holding the lock: compute without the table.
                return compute();
            };
            let (map, order) = &mut *guard;
            match map.get(&key) {
                Some(c) => Arc::clone(c),
                None => {
                    while map.len() >= self.capacity.max(1) {
                        let Some(old) = order.pop_front() else { break };
                        map.remove(&old);
                    }
                    let c = Arc::new(OnceLock::new());
                    map.insert(key.clone(), Arc::clone(&c));
                    order.push_back(key);
                    c
                }
            }
        };
        cell.get_or_init(compute).clone()
    }

    /// How many keys are kept (for tests).
    pub fn len(&self) -> usize {
        self.cells
            .get()
            .and_then(|m| m.lock().ok().map(|g| g.0.len()))
            .unwrap_or(0)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[test]
    fn a_key_is_computed_once_and_distinct_bits_are_distinct_keys() {
        let memo: Memo<f64> = Memo::new(8);
        let calls = AtomicUsize::new(0);
        let f = |x: f64| {
            memo.get_or_compute(key_of(&x), || {
                calls.fetch_add(1, Ordering::Relaxed);
                x * 3.0
            })
        };
        assert_eq!(f(1.0), 3.0);
        assert_eq!(f(1.0), 3.0);
        assert_eq!(calls.load(Ordering::Relaxed), 1);
        // Neighbouring bits and the two zeros are different keys.
        let next = f64::from_bits(1.0f64.to_bits() + 1);
        assert_eq!(f(next).to_bits(), (next * 3.0).to_bits());
        assert_eq!(f(0.0).to_bits(), 0.0f64.to_bits());
        assert_eq!(f(-0.0).to_bits(), (-0.0f64).to_bits());
        assert_eq!(calls.load(Ordering::Relaxed), 4);
    }

    #[test]
    fn the_oldest_key_goes_past_the_capacity() {
        let memo: Memo<u32> = Memo::new(2);
        let calls = AtomicUsize::new(0);
        let f = |x: u32| {
            memo.get_or_compute(key_of(&x), || {
                calls.fetch_add(1, Ordering::Relaxed);
                x
            })
        };
        f(1);
        f(2);
        f(3);
        assert_eq!(memo.len(), 2);
        f(3);
        f(2);
        assert_eq!(calls.load(Ordering::Relaxed), 3);
        f(1);
        assert_eq!(calls.load(Ordering::Relaxed), 4);
    }

    #[test]
    fn threads_asking_for_one_key_share_one_computation() {
        let memo: Memo<u64> = Memo::new(4);
        let calls = AtomicUsize::new(0);
        std::thread::scope(|s| {
            for _ in 0..4 {
                s.spawn(|| {
                    memo.get_or_compute("k".into(), || {
                        calls.fetch_add(1, Ordering::Relaxed);
                        std::thread::sleep(std::time::Duration::from_millis(20));
                        7
                    })
                });
            }
        });
        assert_eq!(calls.load(Ordering::Relaxed), 1);
    }
}
