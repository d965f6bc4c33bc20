//! The thread's spare buffers: the big buffers of its finished passes, kept for its next
//! passes (see [`Real::spares`]).

use super::Real;

/// Spares kept per thread, and the smallest buffer worth keeping. A `seq2seq` forward and
/// backward pass holds at most 13 big buffers at once (two traces of 4, then 3 more, and the
/// panels of a recurrent kernel), so in a steady state the spares are about one pass's memory.
const SPARES: usize = 16;
const SPARE_MIN: usize = 1 << 10;

/// The thread's smallest spare with room for `len` values, its old contents kept, or a new
/// empty buffer.
fn spare<T: Real>(len: usize) -> Vec<T> {
    let fit = |spare: &mut Vec<Vec<T>>| {
        let best = (0..spare.len())
            .filter(|&i| spare[i].capacity() >= len)
            .min_by_key(|&i| spare[i].capacity());
        best.map(|i| spare.swap_remove(i))
    };
    let reused = if len < SPARE_MIN {
        None
    } else {
        T::spares()
            .try_with(|s| fit(&mut s.borrow_mut()))
            .ok()
            .flatten()
    };
    reused.unwrap_or_else(|| Vec::with_capacity(len))
}

/// An empty buffer with room for `len` values.
pub(super) fn buffer<T: Real>(len: usize) -> Vec<T> {
    let mut v = spare(len);
    v.clear();
    v
}

/// `len` zeros.
pub(super) fn zeroed<T: Real>(len: usize) -> Vec<T> {
    let mut v = buffer(len);
    v.resize(len, T::ZERO);
    v
}

/// `len` values that the caller overwrites before it reads them: a spare's old contents, so
/// that reusing it costs no pass over memory.
pub(super) fn scratch<T: Real>(len: usize) -> Vec<T> {
    let mut v = spare(len);
    v.resize(len, T::ZERO);
    v
}

/// Keeps a buffer as one of the thread's spares (in place of a smaller one when there are
/// [`SPARES`] already).
pub(super) fn recycle<T: Real>(v: Vec<T>) {
    if v.capacity() < SPARE_MIN {
        return;
    }
    let _ = T::spares().try_with(|s| {
        let mut spare = s.borrow_mut();
        if spare.len() < SPARES {
            spare.push(v);
        } else if let Some(small) = spare.iter_mut().min_by_key(|s| s.capacity()) {
            if small.capacity() < v.capacity() {
                *small = v;
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::encoder::recurrent::testing::{batch_of, refs, uniform};
    use crate::encoder::recurrent::{Cell, Frontend, HIDDEN, STEPS};

    /// Spare buffers come back with old contents: a pass must write every value it reads.
    #[test]
    fn stale_spare_buffers_do_not_leak_into_results() {
        let mut rng = ChaCha8Rng::seed_from_u64(60);
        for cell in [Cell::Lstm, Cell::Gru] {
            // Big enough that every buffer of the pass is a spare (≥ SPARE_MIN values).
            let frontend = Frontend {
                cell,
                hidden: HIDDEN,
                quantisation: 0.05,
                channels: 2,
            };
            let p = uniform(&mut rng, frontend.parameter_count(), 0.3);
            let inputs = batch_of(&mut rng, 9, 2 * STEPS);
            let d = uniform(&mut rng, 9 * 2 * STEPS, 1.0);
            let run = || {
                let tr = frontend.forward_batch(&p, &refs(&inputs));
                let mut grads = vec![0.0; p.len()];
                frontend.backward_batch(&p, &tr, &d, &mut grads);
                (tr.output.clone(), grads)
            };
            let clean = run();
            for _ in 0..SPARES {
                recycle(vec![f64::NAN; 1 << 19]);
            }
            assert_eq!(run(), clean, "{cell:?}");
            assert!(clean.1.iter().all(|g| g.is_finite()));
        }
    }
}
