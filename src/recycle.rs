//! Buffers of dropped tensors, handed again to kernels that overwrite every element.
//!
//! A training step allocates the same activation and gradient buffers every step, and
//! `vec![0.0; n]` zeroes each one even when the kernel that fills it writes every element —
//! the convolutions' outputs and input gradients, an extra pass over memory for each (the
//! largest `memset` share in a `perf` profile of `train_step`). The caching global allocator
//! ([`crate::alloc`]) cannot skip that zeroing, since a fresh block's bytes are not values
//! Rust may read. This pool keeps
//! the `Vec<f32>` of dropped tensors instead — initialised values, only stale — and
//! [`take_overwritten`] hands one of the requested length back, so only its kernel's writes
//! are ever read.
//!
//! The pool is per thread, holds at most [`enable`]'s byte budget, and is off (budget 0) until
//! a binary enables it, so the library alone keeps no memory alive. Results never depend on
//! it: a test poisons the pool with NaN and checks every convolution path bit for bit.

use crate::tensor::Float;
use std::any::Any;
use std::cell::RefCell;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Buffers smaller than this are left to the allocator.
const MIN_BYTES: usize = 1 << 16;

/// The budget the binaries enable, per thread. The paper network's convolution outputs at
/// batch 16 on 80 × 80 grids take 16 · 6400 · 410 channels · 4 bytes = 168 MB.
pub const DEFAULT_BUDGET: usize = 1 << 30;

/// Bytes each thread's pool may hold (0: off).
static BUDGET: AtomicUsize = AtomicUsize::new(0);

#[derive(Default)]
struct Pool {
    /// Free buffers, most recently dropped last.
    free: VecDeque<Vec<f32>>,
    held: usize,
    /// The lengths [`take_overwritten`] has been asked for: only those are kept, so that
    /// buffers of other lengths return to the allocator and its other users.
    wanted: Vec<usize>,
    /// This thread's own budget instead of [`BUDGET`] (tests, which share the global one).
    budget: Option<usize>,
}

thread_local! {
    static POOL: RefCell<Pool> = RefCell::default();
}

/// Lets every thread keep up to `bytes_per_thread` bytes of dropped single-precision tensors
/// for reuse (0 turns the pool off; buffers already held stay until taken).
pub fn enable(bytes_per_thread: usize) {
    BUDGET.store(bytes_per_thread, Ordering::Relaxed);
}

/// Keeps `v`'s buffer (emptying `v`) if it is single precision, of a length asked for before,
/// large enough and within this thread's budget, freeing the least recently dropped buffers
/// to make room; called when a tensor is dropped.
pub(crate) fn give<T: Float>(v: &mut Vec<T>) {
    let bytes = std::mem::size_of_val(v.as_slice());
    if bytes < MIN_BYTES {
        return;
    }
    let Some(v) = (v as &mut dyn Any).downcast_mut::<Vec<f32>>() else { return };
    // `try_with`: a tensor may be dropped while the thread's locals are being destroyed.
    let _ = POOL.try_with(|p| {
        let mut p = p.borrow_mut();
        let budget = p.budget.unwrap_or_else(|| BUDGET.load(Ordering::Relaxed));
        if bytes > budget || !p.wanted.contains(&v.len()) {
            return;
        }
        while p.held + bytes > budget {
            let old = p.free.pop_front().expect("held bytes are in the pool");
            p.held -= std::mem::size_of_val(old.as_slice());
        }
        p.held += bytes;
        p.free.push_back(std::mem::take(v));
    });
}

/// A buffer of `n` elements whose contents are unspecified (stale values of a dropped tensor,
/// or zeros): for a kernel that writes every element before anything reads it.
pub(crate) fn take_overwritten<T: Float>(n: usize) -> Vec<T> {
    let mut out: Option<Vec<T>> = None;
    let keepable = n * std::mem::size_of::<T>() >= MIN_BYTES;
    if let Some(slot) = (&mut out as &mut dyn Any).downcast_mut::<Option<Vec<f32>>>().filter(|_| keepable) {
        *slot = POOL
            .try_with(|p| {
                let mut p = p.borrow_mut();
                if !p.wanted.contains(&n) {
                    p.wanted.push(n);
                }
                let at = p.free.iter().rposition(|v| v.len() == n)?;
                let v = p.free.remove(at)?;
                p.held -= std::mem::size_of_val(v.as_slice());
                Some(v)
            })
            .ok()
            .flatten();
    }
    out.unwrap_or_else(|| vec![T::ZERO; n])
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::tensor::Tensor;

    /// Bytes this thread's pool holds.
    fn held() -> usize {
        POOL.with(|p| p.borrow().held)
    }

    /// Runs `f` with an empty pool of `budget` bytes on this thread, then empties and turns it
    /// off again.
    pub(crate) fn with_pool(budget: usize, f: impl FnOnce()) {
        let fresh = |budget| POOL.with(|p| *p.borrow_mut() = Pool { budget: Some(budget), ..Pool::default() });
        fresh(budget);
        f();
        fresh(0);
    }

    /// Puts a NaN buffer of each length in this thread's pool, next to be taken; returns their
    /// addresses.
    pub(crate) fn poison(lens: &[usize]) -> Vec<*const f32> {
        lens.iter()
            .map(|&n| {
                let mut v = take_overwritten::<f32>(n);
                v.fill(f32::NAN);
                let t = Tensor::from_vec(&[n], v).unwrap();
                t.data().as_ptr()
            })
            .collect()
    }

    #[test]
    fn dropped_tensors_come_back_by_length_within_the_budget() {
        let n = MIN_BYTES; // 4·n bytes
        with_pool(1 << 30, || {
            drop(Tensor::<f32>::full(&[n], 7.0));
            assert_eq!(held(), 0, "a length not asked for before is not kept");
            let fresh = take_overwritten::<f32>(n);
            assert!(fresh.iter().all(|&v| v == 0.0), "an empty pool gives zeros");
            drop(Tensor::from_vec(&[n], fresh).unwrap());
            assert_eq!(held(), 4 * n, "a length asked for is kept");
            drop(Tensor::<f32>::full(&[n], 7.0));
            let v = take_overwritten::<f32>(n);
            assert_eq!((v.len(), v[0], held()), (n, 7.0, 4 * n), "the newest buffer comes first");
            // Small and double-precision buffers are not kept.
            drop(Tensor::<f32>::zeros(&[16]));
            drop(Tensor::<f64>::zeros(&[n]));
            assert_eq!(held(), 4 * n);
        });
        with_pool(4 * n, || {
            drop(Tensor::from_vec(&[n], take_overwritten::<f32>(n)).unwrap());
            drop(Tensor::<f32>::full(&[n], 2.0));
            assert_eq!(held(), 4 * n, "the budget caps what is held, the oldest buffer going first");
            let newest = take_overwritten::<f32>(n);
            assert_eq!(newest[0], 2.0);
            drop(Tensor::from_vec(&[n], newest).unwrap());
            drop(Tensor::from_vec(&[2 * n], take_overwritten::<f32>(2 * n)).unwrap());
            assert_eq!(held(), 4 * n, "a buffer over the budget is not kept");
        });
    }
}
