//! The frozen front end of the `lstm-thesis-code` encoder: the thesis code's LSTM pipeline,
//! re-created on purpose with its defect (spec sections 11 and 14).
//!
//! For each step t of a scaled trajectory of T steps (block layout: x_t = `v[t]`,
//! y_t = `v[T + t]`, values in [−1, 1]):
//! 1. tokenise on the coarse grid q = 0.075: index(x) = round((x + 1)/q) clamped to
//!    0..=L − 1, L = ⌊2/q⌋ + 1 = 27 levels per axis, token = index(x)·L + index(y)
//!    (0..=728);
//! 2. feed the token id itself, as one unnormalised scalar, to an LSTM(1 → H = 128)
//!    (Keras conventions, zero initial state);
//! 3. Dense(H → 71 288) on h_t, and the argmax of the logits (the lowest index on ties);
//! 4. decode the argmax on the fine grid q' = 0.0075: a = id / L', b = id % L', L' = 267,
//!    x = −1 + q'·a, y = −1 + q'·b.
//!
//! The 100 decoded values are what the autoencoder of section 9 reads. The argmax is
//! outside the graph, so no gradient reaches the LSTM or the Dense layer: they keep their
//! random initialisation for ever. They are therefore regenerated from a seed
//! ([`Frozen::new`]) instead of being stored: the Dense kernel alone is 9.1 million numbers.
//!
//! # Exactness
//! The logits are computed in `f32`, and every logit within a rigorous error bound of the
//! `f32` maximum (about one per step) is recomputed in `f64` in one fixed order ([`dot`]):
//! the result is the exact argmax of the `f64` logits of the `f64` hidden state, whatever
//! the batch, the thread, the cache or the `f32` kernel. (The hidden states themselves use
//! the platform's `exp` and `tanh`, like every network in this crate.)
//!
//! [`dot`]: super::network::dot
//!
//! # Speed
//! The logits cost 50 × 128 × 71 288 ≈ 456 M multiply-adds per trajectory, done for all the
//! steps of a batch together, by a fused AVX-512 kernel where the CPU has one, otherwise by
//! `matrixmultiply::sgemm` on blocks. h_t depends only on the first t + 1 tokens, and so
//! does step t's output: a trie of token prefixes remembers each step's argmax for every
//! trajectory with that prefix (they all start at the launch point, and offspring share
//! their parent's first steps), so only the logits of prefixes not seen before are
//! computed. In an AURORA-like run most steps are found in the cache after the first
//! generations, and the LSTM becomes the larger part of the cost (the README's speed section
//! has the figures).
//!
//! One file per layer: `tokens.rs` (steps 1 and 4), `lstm.rs` (step 2), `argmax.rs` (step 3)
//! and `cache.rs` (the prefix trie, and the decoding of a batch through it).

mod argmax;
mod cache;
mod lstm;
#[cfg(test)]
mod testing;
mod tokens;

use std::fmt;
use std::sync::{Arc, Mutex, MutexGuard};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use argmax::{Kernel, Scan};
use cache::Cache;
pub use cache::CacheStats;

/// Hidden units of the thesis code's LSTM.
pub const HIDDEN: usize = 128;
/// Grid step of the tokens fed to the LSTM (the thesis code's 0.075, spec section 11).
pub const TOKEN_GRID: f64 = 0.075;
/// Grid step on which the argmax is decoded (the thesis code's 0.0075).
pub const DECODE_GRID: f64 = 0.0075;
/// Logits of the thesis code's Dense layer. The 0.0075 grid has 267 levels per axis and
/// 267² = 71 289 (a, b) pairs; the thesis code's 71 288 logits cover all of them but the
/// last, (266, 266), i.e. the point (0.995, 0.995) can never be decoded.
pub const LOGITS: usize = 71_288;
/// Default capacity of the prefix cache, in trie nodes (one per distinct token prefix,
/// about 30 bytes each). When full, the cache is emptied and starts again.
pub const CACHE_NODES: usize = 1 << 21;

/// Trajectories decoded together (bounds the working memory of a batch: at most 50 rows of
/// H `f64` and H `f32` per trajectory).
const TRAJECTORIES_PER_PASS: usize = 256;
/// The grid with the most levels [`ThesisCode::validate`] accepts per axis.
const MAX_LEVELS: usize = 1 << 15;
/// The largest Dense kernel [`ThesisCode::validate`] accepts (it is held in `f64` and `f32`).
const MAX_DENSE_WEIGHTS: usize = 1 << 26;

/// The sizes of the thesis code's front end (the `lstm-thesis-code` encoder).
#[derive(Clone, Debug, PartialEq)]
pub struct ThesisCode {
    /// Hidden units H of the LSTM (128).
    pub hidden: usize,
    /// Grid step of the input tokens (0.075: 27 levels per axis, token ids 0..=728).
    pub token_grid: f64,
    /// Grid step on which the argmax is decoded (0.0075: 267 levels per axis).
    pub decode_grid: f64,
    /// Logits of the Dense layer, ids 0..logits decoded on the decode grid (71 288).
    pub logits: usize,
}

impl Default for ThesisCode {
    fn default() -> Self {
        Self {
            hidden: HIDDEN,
            token_grid: TOKEN_GRID,
            decode_grid: DECODE_GRID,
            logits: LOGITS,
        }
    }
}

impl ThesisCode {
    /// Checks the sizes, naming what to change.
    pub fn validate(&self) -> Result<(), String> {
        if self.hidden < 1 {
            return Err("thesis_code.hidden must be at least 1".into());
        }
        for (name, q) in [
            ("token_grid", self.token_grid),
            ("decode_grid", self.decode_grid),
        ] {
            if !(q.is_finite() && q > 0.0 && q <= 2.0) {
                return Err(format!("thesis_code.{name} must be in (0, 2] (got {q})"));
            }
            if 2.0 / q >= MAX_LEVELS as f64 {
                return Err(format!(
                    "thesis_code.{name} = {q} gives more than {MAX_LEVELS} levels per axis"
                ));
            }
        }
        let pairs = self.decode_levels() * self.decode_levels();
        if self.logits < 1 || self.logits > pairs {
            return Err(format!(
                "thesis_code.logits must be in 1..={pairs}, the (x, y) pairs of the {} decode grid (got {})",
                self.decode_grid, self.logits
            ));
        }
        if self.hidden.saturating_mul(self.logits) > MAX_DENSE_WEIGHTS {
            return Err(format!(
                "thesis_code.hidden × logits = {} × {} exceeds {MAX_DENSE_WEIGHTS} Dense weights",
                self.hidden, self.logits
            ));
        }
        Ok(())
    }

    /// Length of [`Frozen::lstm_parameters`]: 4H + 4H² + 4H.
    pub fn lstm_parameter_count(&self) -> usize {
        4 * self.hidden * (self.hidden + 2)
    }
}

/// The frozen weights. Read only, so shared by clones (and so is the prefix cache).
struct Weights {
    /// LSTM input kernel `[1, 4H]`, recurrent kernel `[H, 4H]` and bias `[4H]`, row-major, in
    /// that order, gates i, f, g, o of H columns each.
    lstm: Vec<f64>,
    /// Dense kernel transposed, `[logits][H]`: one logit's weights are contiguous, for the
    /// `f64` re-check.
    kernel_t: Vec<f64>,
    bias: Vec<f64>,
    /// The Dense layer rounded to `f32`, laid out for the search's kernel.
    scan: Scan,
    /// max |w| and max |b| of the `f64` Dense layer, for the error bound.
    max_kernel: f64,
    max_bias: f64,
    /// The argmax of the bias: the output wherever h_t = 0, where the logits are the bias.
    /// (With the LSTM's zero bias, h stays 0 while the token is 0, the launch point's.)
    bias_argmax: u32,
}

/// The frozen random LSTM and Dense layer of the `lstm-thesis-code` encoder, with the
/// prefix cache. Holds the Dense kernel in `f64` and in `f32` (about 110 MB at the thesis
/// sizes); clones share both, and the cache.
#[derive(Clone)]
pub struct Frozen {
    spec: ThesisCode,
    seed: u64,
    weights: Arc<Weights>,
    cache: Arc<Mutex<Cache>>,
}

impl fmt::Debug for Frozen {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Frozen")
            .field("spec", &self.spec)
            .field("seed", &self.seed)
            .field("cache", &self.cache_stats())
            .finish_non_exhaustive()
    }
}

impl Frozen {
    /// The weights of seed `seed`, drawn from `ChaCha8Rng::seed_from_u64(seed)` in this
    /// order: the LSTM input kernel [1, 4H], its recurrent kernel [H, 4H], then the Dense
    /// kernel [H, logits], each row-major, each value uniform in ±√(1/Σshape); biases are 0
    /// (spec section 9's rule). About 0.3 s at the thesis sizes.
    ///
    /// # Panics
    /// If `spec.validate()` fails.
    pub fn new(spec: &ThesisCode, seed: u64) -> Frozen {
        Self::generate(spec, seed, Kernel::detect())
    }

    /// [`Frozen::new`] with the given `f32` kernel.
    fn generate(spec: &ThesisCode, seed: u64, search: Kernel) -> Frozen {
        if let Err(e) = spec.validate() {
            panic!("invalid thesis-code front end: {e}");
        }
        let (h, n) = (spec.hidden, spec.logits);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut uniform = |count: usize, shape_sum: usize| -> Vec<f64> {
            let bound = (1.0 / shape_sum as f64).sqrt();
            (0..count)
                .map(|_| rng.random_range(-bound..bound))
                .collect()
        };
        let mut lstm = uniform(4 * h, 1 + 4 * h);
        lstm.extend(uniform(4 * h * h, h + 4 * h));
        lstm.extend(std::iter::repeat_n(0.0, 4 * h));
        let kernel = uniform(h * n, h + n);
        Self::from_parts(spec, seed, lstm, &kernel, vec![0.0; n], search)
    }

    /// A front end with the given weights: `lstm` as [`Frozen::lstm_parameters`], `kernel`
    /// `[H, logits]` row-major, `bias` `[logits]`.
    fn from_parts(
        spec: &ThesisCode,
        seed: u64,
        lstm: Vec<f64>,
        kernel: &[f64],
        bias: Vec<f64>,
        search: Kernel,
    ) -> Frozen {
        let (h, n) = (spec.hidden, spec.logits);
        assert_eq!(lstm.len(), spec.lstm_parameter_count());
        assert_eq!(kernel.len(), h * n);
        assert_eq!(bias.len(), n);
        let mut kernel_t = vec![0.0; h * n];
        for (k, row) in kernel.chunks_exact(n).enumerate() {
            for (j, &w) in row.iter().enumerate() {
                kernel_t[j * h + k] = w;
            }
        }
        let max_abs = |v: &[f64]| v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let bias_argmax = (0..n).fold(0, |best, j| if bias[j] > bias[best] { j } else { best });
        let weights = Weights {
            bias_argmax: bias_argmax as u32,
            lstm,
            scan: Scan::new(search, kernel, &bias, h),
            max_kernel: max_abs(kernel),
            max_bias: max_abs(&bias),
            kernel_t,
            bias,
        };
        Frozen {
            spec: spec.clone(),
            seed,
            weights: Arc::new(weights),
            cache: Arc::new(Mutex::new(Cache::new(CACHE_NODES))),
        }
    }

    /// The same front end with its own, empty, prefix cache of at most `nodes` prefixes;
    /// 0 turns caching off (every step's logits are computed). Results do not depend on it.
    pub fn with_cache_limit(mut self, nodes: usize) -> Frozen {
        self.cache = Arc::new(Mutex::new(Cache::new(nodes)));
        self
    }

    /// The sizes.
    pub fn spec(&self) -> &ThesisCode {
        &self.spec
    }

    /// The seed the weights were drawn from (all a model file needs to store).
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The LSTM's input kernel [1, 4H], recurrent kernel [H, 4H] and bias (4H), row-major,
    /// in that order (gates i, f, g, o). They never change: nothing trains them.
    pub fn lstm_parameters(&self) -> &[f64] {
        &self.weights.lstm
    }

    /// What the prefix cache has done so far.
    pub fn cache_stats(&self) -> CacheStats {
        let cache = self.lock_cache();
        CacheStats {
            nodes: cache.argmax.len() - 1,
            ..cache.stats
        }
    }

    /// Empties the prefix cache and zeroes its statistics. Worth doing when the scaler
    /// changes (at a retraining): the tokens of the same throws change with it, so the
    /// prefixes held rarely recur.
    pub fn clear_cache(&self) {
        let mut cache = self.lock_cache();
        cache.clear();
        cache.stats = CacheStats::default();
    }

    fn lock_cache(&self) -> MutexGuard<'_, Cache> {
        // The cache holds only finished results, so a panic elsewhere cannot leave it
        // inconsistent.
        self.cache.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The decoded trajectory of one scaled trajectory (block layout, 2T values in and out).
    pub fn decode(&self, scaled: &[f64]) -> Vec<f64> {
        self.decode_batch(&[scaled])
            .pop()
            .expect("one trajectory in, one out")
    }

    /// [`Frozen::decode`] of each trajectory, computing the logits of all their steps together.
    /// The trajectories may have different lengths.
    pub fn decode_batch(&self, inputs: &[&[f64]]) -> Vec<Vec<f64>> {
        inputs
            .chunks(TRAJECTORIES_PER_PASS)
            .flat_map(|chunk| self.decode_pass(chunk))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::testing::{decoded, kernels, naive_ids, refs, tiny, walks};
    use super::*;

    #[test]
    fn validation_names_the_field() {
        assert!(ThesisCode::default().validate().is_ok());
        assert!(tiny().validate().is_ok());
        let bad = |f: fn(&mut ThesisCode)| {
            let mut s = ThesisCode::default();
            f(&mut s);
            s.validate().unwrap_err()
        };
        assert!(bad(|s| s.hidden = 0).contains("hidden"));
        assert!(bad(|s| s.token_grid = 0.0).contains("token_grid"));
        assert!(bad(|s| s.decode_grid = f64::NAN).contains("decode_grid"));
        assert!(bad(|s| s.logits = 267 * 267 + 1).contains("logits"));
        assert!(bad(|s| s.logits = 0).contains("logits"));
        assert!(bad(|s| s.hidden = 4096).contains("Dense weights"));
    }

    #[test]
    fn tiny_front_end_matches_the_naive_pipeline() {
        let spec = tiny();
        for kernel in kernels() {
            for seed in 0..5 {
                let frozen = Frozen::generate(&spec, seed, kernel);
                let trajectories = walks(20, 50, seed);
                let out = frozen.decode_batch(&refs(&trajectories));
                for (t, o) in trajectories.iter().zip(&out) {
                    assert_eq!(o, &decoded(&spec, &naive_ids(&frozen, t)));
                }
            }
        }
    }

    #[test]
    fn thesis_front_end_matches_the_naive_pipeline() {
        let spec = ThesisCode::default();
        let frozen = Frozen::new(&spec, 11);
        let p = frozen.lstm_parameters();
        assert_eq!(p.len(), 512 + 128 * 512 + 512);
        assert_eq!(p.len(), spec.lstm_parameter_count());
        let (bx, bu) = ((1.0f64 / 513.0).sqrt(), (1.0f64 / 640.0).sqrt());
        assert!(p[..512].iter().all(|v| v.abs() <= bx));
        assert!(p[..512].iter().any(|v| v.abs() > 0.9 * bx));
        assert!(p[512..512 + 65536].iter().all(|v| v.abs() <= bu));
        assert!(p[512 + 65536..].iter().all(|&v| v == 0.0));
        let bound = (1.0f64 / (128.0 + 71288.0)).sqrt();
        assert!(frozen.weights.max_kernel <= bound && frozen.weights.max_kernel > 0.99 * bound);
        assert!(frozen.weights.bias.iter().all(|&b| b == 0.0));

        let trajectories = walks(2, 50, 12);
        let out = frozen.decode_batch(&refs(&trajectories));
        for (t, o) in trajectories.iter().zip(&out) {
            assert_eq!(o.len(), 100);
            assert_eq!(o, &decoded(&spec, &naive_ids(&frozen, t)));
        }
        // Every kernel agrees (71 288 is not a multiple of a panel: the padding is scanned).
        let more = walks(40, 50, 13);
        let expected = frozen.decode_batch(&refs(&more));
        for kernel in kernels().into_iter().filter(|&k| k != Kernel::detect()) {
            let other = Frozen::generate(&spec, 11, kernel).with_cache_limit(0);
            assert_eq!(other.decode_batch(&refs(&more)), expected);
        }
    }

    #[test]
    fn weights_follow_the_documented_draw_order() {
        let spec = ThesisCode {
            hidden: 3,
            logits: 7,
            ..ThesisCode::default()
        };
        let frozen = Frozen::new(&spec, 42);
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        let mut draw = |sum: f64| {
            let b = (1.0 / sum).sqrt();
            rng.random_range(-b..b)
        };
        let wx: Vec<f64> = (0..12).map(|_| draw(13.0)).collect();
        let u: Vec<f64> = (0..36).map(|_| draw(15.0)).collect();
        let kernel: Vec<f64> = (0..21).map(|_| draw(10.0)).collect();
        let p = frozen.lstm_parameters();
        assert_eq!(&p[..12], wx.as_slice());
        assert_eq!(&p[12..48], u.as_slice());
        assert_eq!(&p[48..], &[0.0; 12]);
        for k in 0..3 {
            for j in 0..7 {
                assert_eq!(frozen.weights.kernel_t[j * 3 + k], kernel[k * 7 + j]);
            }
        }
    }

    #[test]
    fn same_seed_same_weights_and_outputs() {
        let spec = ThesisCode {
            hidden: 8,
            logits: 700,
            ..ThesisCode::default()
        };
        let (a, b, c) = (
            Frozen::new(&spec, 5),
            Frozen::new(&spec, 5),
            Frozen::new(&spec, 6),
        );
        assert_eq!(a.lstm_parameters(), b.lstm_parameters());
        assert_eq!(a.weights.kernel_t, b.weights.kernel_t);
        assert_ne!(a.lstm_parameters(), c.lstm_parameters());
        assert_ne!(a.weights.kernel_t, c.weights.kernel_t);
        let trajectories = walks(30, 50, 1);
        let before = a.lstm_parameters().to_vec();
        assert_eq!(
            a.decode_batch(&refs(&trajectories)),
            b.decode_batch(&refs(&trajectories))
        );
        assert_eq!(a.lstm_parameters(), before.as_slice());
        assert_eq!(a.seed(), 5);
    }
}
