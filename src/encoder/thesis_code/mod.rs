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

use std::collections::HashMap;
use std::fmt;
use std::sync::{Arc, Mutex, MutexGuard};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[cfg(target_arch = "x86_64")]
use super::isa::Avx512;
use super::network::dot;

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
/// Rows (hidden states) per GEMM call.
const ROW_BLOCK: usize = 256;
/// Logit columns per GEMM call: the `f32` output block stays in cache while it is scanned.
const COLUMN_BLOCK: usize = 2048;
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

/// Levels per axis of a grid of step `q` over [−1, 1]: the indices 0..=⌊2/q⌋ (the 1e-9 in
/// case 2/q rounds to just below a whole number).
fn levels(q: f64) -> usize {
    (2.0 / q + 1e-9).floor() as usize + 1
}

/// round((v + 1)/q) clamped to 0..levels; a tie goes to the even index, as with Python's
/// and numpy's `round`; NaN gives 0.
fn grid_index(v: f64, q: f64, levels: usize) -> usize {
    let r = ((v + 1.0) / q).round_ties_even();
    if r >= (levels - 1) as f64 {
        levels - 1
    } else if r > 0.0 {
        r as usize
    } else {
        0
    }
}

impl ThesisCode {
    /// Levels per axis of the token grid (27).
    pub fn token_levels(&self) -> usize {
        levels(self.token_grid)
    }

    /// Levels per axis of the decode grid (267).
    pub fn decode_levels(&self) -> usize {
        levels(self.decode_grid)
    }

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

    /// The token of the point (x, y): index(x)·L + index(y) on the token grid.
    pub fn token(&self, x: f64, y: f64) -> u32 {
        let l = self.token_levels();
        (grid_index(x, self.token_grid, l) * l + grid_index(y, self.token_grid, l)) as u32
    }

    /// The tokens of a scaled trajectory in block layout (2T values give T tokens).
    ///
    /// # Panics
    /// If `scaled` has an odd length.
    pub fn tokens(&self, scaled: &[f64]) -> Vec<u32> {
        assert!(
            scaled.len().is_multiple_of(2),
            "a trajectory in block layout has an even number of values (got {})",
            scaled.len()
        );
        let (xs, ys) = scaled.split_at(scaled.len() / 2);
        xs.iter().zip(ys).map(|(&x, &y)| self.token(x, y)).collect()
    }

    /// The point a logit id stands for on the decode grid: (−1 + q'·(id / L'), −1 + q'·(id % L')).
    pub fn decode_id(&self, id: u32) -> (f64, f64) {
        let l = self.decode_levels() as u32;
        (
            -1.0 + self.decode_grid * (id / l) as f64,
            -1.0 + self.decode_grid * (id % l) as f64,
        )
    }

    /// Length of [`Frozen::lstm_parameters`]: 4H + 4H² + 4H.
    pub fn lstm_parameter_count(&self) -> usize {
        4 * self.hidden * (self.hidden + 2)
    }
}

/// Adds `bias` to `logits` and returns their maximum, in 16 independent lanes so that it
/// vectorises (`f32::max` in one chain does not).
fn add_and_max(logits: &mut [f32], bias: &[f32]) -> f32 {
    const LANES: usize = 16;
    let mut top = [f32::NEG_INFINITY; LANES];
    let mut chunks = logits.chunks_exact_mut(LANES);
    let mut bias_chunks = bias.chunks_exact(LANES);
    for (l, b) in (&mut chunks).zip(&mut bias_chunks) {
        for k in 0..LANES {
            l[k] += b[k];
            top[k] = if l[k] > top[k] { l[k] } else { top[k] };
        }
    }
    let mut max = top
        .iter()
        .fold(f32::NEG_INFINITY, |m, &v| if v > m { v } else { m });
    for (l, b) in chunks
        .into_remainder()
        .iter_mut()
        .zip(bias_chunks.remainder())
    {
        *l += b;
        max = if *l > max { *l } else { max };
    }
    max
}

/// z += Σ_k state_k·u_k (u_k the rows of `u`, z.len() wide), adding the terms to each z_j
/// one at a time in the order k = 0, 1, …; four rows per pass over z, which leaves that
/// order, and so the result, unchanged.
fn accumulate(z: &mut [f64], state: &[f64], u: &[f64]) {
    #[cfg(target_arch = "x86_64")]
    if let Some(proof) = Avx512::detect() {
        // SAFETY: `proof` is the run-time detection's: the CPU has AVX-512F.
        return unsafe { accumulate_avx512(proof, z, state, u) };
    }
    accumulate_portable(z, state, u)
}

/// [`accumulate`] compiled for AVX-512: the same additions in the same order, eight lanes at
/// a time (Rust never fuses a multiply and an add), so the same result.
///
/// # Safety
/// Only where the CPU has AVX-512F, which the `Avx512` proof it takes stands for.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn accumulate_avx512(_: Avx512, z: &mut [f64], state: &[f64], u: &[f64]) {
    accumulate_portable(z, state, u)
}

#[inline(always)]
fn accumulate_portable(z: &mut [f64], state: &[f64], u: &[f64]) {
    let g = z.len();
    let mut rows = u.chunks_exact(g);
    let mut hs = state.chunks_exact(4);
    for hk in &mut hs {
        let (u0, u1, u2, u3) = (
            rows.next().unwrap(),
            rows.next().unwrap(),
            rows.next().unwrap(),
            rows.next().unwrap(),
        );
        for j in 0..g {
            z[j] = z[j] + hk[0] * u0[j] + hk[1] * u1[j] + hk[2] * u2[j] + hk[3] * u3[j];
        }
    }
    for (hk, uk) in hs.remainder().iter().zip(rows) {
        for (zj, w) in z.iter_mut().zip(uk) {
            *zj += hk * w;
        }
    }
}

fn sigmoid(v: f64) -> f64 {
    1.0 / (1.0 + (-v).exp())
}

/// γ_n = n·u/(1 − n·u): the relative error bound of an n-term floating-point dot product
/// with unit roundoff u, in any summation order, with or without fused multiply-adds.
fn gamma(n: usize, u: f64) -> f64 {
    let nu = n as f64 * u;
    nu / (1.0 - nu)
}

/// The frozen weights. Read only, so shared by clones (and so is the prefix cache).
struct Weights {
    /// LSTM input kernel [1, 4H], recurrent kernel [H, 4H] and bias [4H], row-major, in
    /// that order, gates i, f, g, o of H columns each.
    lstm: Vec<f64>,
    /// Dense kernel transposed, [logits][H]: one logit's weights are contiguous, for the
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

/// The kernel that computes the `f32` logits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kernel {
    /// `matrixmultiply::sgemm` on blocks, then a scan: any CPU.
    Gemm,
    /// A fused AVX-512 kernel that keeps its tile of logits in registers and scans it
    /// there; it holds the detection's proof that the CPU can run it.
    #[cfg(target_arch = "x86_64")]
    Avx512(Avx512),
}

impl Kernel {
    fn detect() -> Kernel {
        #[cfg(target_arch = "x86_64")]
        if let Some(proof) = Avx512::detect() {
            return Kernel::Avx512(proof);
        }
        Kernel::Gemm
    }
}

/// The `f32` Dense layer in the layout of its [`Kernel`].
enum Scan {
    /// The kernel [H][logits] (Keras's [in, out]) and the bias.
    Gemm { kernel: Vec<f32>, bias: Vec<f32> },
    /// Panels of [`avx512::NR`] logits, [panel][H][NR], and the bias in panels, −∞ in the
    /// last panel's padding.
    #[cfg(target_arch = "x86_64")]
    Avx512 {
        panels: Vec<f32>,
        bias: Vec<f32>,
        proof: Avx512,
    },
}

impl Scan {
    fn new(search: Kernel, kernel: &[f64], bias: &[f64], h: usize) -> Scan {
        match search {
            Kernel::Gemm => Scan::Gemm {
                kernel: kernel.iter().map(|&w| w as f32).collect(),
                bias: bias.iter().map(|&b| b as f32).collect(),
            },
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512(proof) => {
                let (n, nr) = (bias.len(), avx512::NR);
                let count = n.div_ceil(nr);
                let mut panels = vec![0.0f32; count * h * nr];
                for (k, row) in kernel.chunks_exact(n).enumerate() {
                    for (j, &w) in row.iter().enumerate() {
                        panels[(j / nr) * h * nr + k * nr + j % nr] = w as f32;
                    }
                }
                let mut padded = vec![f32::NEG_INFINITY; count * nr];
                for (p, &b) in padded.iter_mut().zip(bias) {
                    *p = b as f32;
                }
                Scan::Avx512 {
                    panels,
                    bias: padded,
                    proof,
                }
            }
        }
    }
}

/// Per hidden state, the running `f32` maximum and the logits that may still be the `f64`
/// argmax: those within `margin` of the maximum (see [`Frozen::search`]).
struct Tracker {
    margin: Vec<f64>,
    best: Vec<f32>,
    candidates: Vec<Vec<(u32, f32)>>,
}

impl Tracker {
    fn floor(&self, r: usize) -> f64 {
        self.best[r] as f64 - self.margin[r]
    }

    /// The largest `f32` at most [`Tracker::floor`].
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    fn floor32(&self, r: usize) -> f32 {
        let floor = self.floor(r);
        let f = floor as f32;
        if f as f64 > floor {
            f.next_down()
        } else {
            f
        }
    }

    /// Takes row r's logits of columns j0.., whose maximum is `top`.
    fn offer(&mut self, r: usize, j0: usize, logits: &[f32], top: f32) {
        if top > self.best[r] {
            self.best[r] = top;
        }
        let floor = self.floor(r);
        if (top as f64) < floor {
            return;
        }
        self.candidates[r].retain(|&(_, l)| l as f64 >= floor);
        self.candidates[r].extend(
            (j0 as u32..)
                .zip(logits)
                .filter(|&(_, &l)| l as f64 >= floor)
                .map(|(j, &l)| (j, l)),
        );
    }
}

/// The prefix trie: node 0 is the empty prefix; `children[(node, token)]` is the node of the
/// prefix extended by `token`, `argmax[node]` the logit id decoded at that prefix's last step.
struct Cache {
    limit: usize,
    children: HashMap<(u32, u32), u32>,
    argmax: Vec<u32>,
    /// Incremented whenever the cache is emptied, so that a batch that looked nodes up
    /// before does not attach to stale ones.
    epoch: u64,
    stats: CacheStats,
}

impl Cache {
    fn new(limit: usize) -> Self {
        Self {
            limit,
            children: HashMap::new(),
            argmax: vec![u32::MAX],
            epoch: 0,
            stats: CacheStats::default(),
        }
    }

    fn clear(&mut self) {
        self.children = HashMap::new();
        self.argmax.truncate(1);
        self.epoch += 1;
    }
}

/// What the prefix cache did since the [`Frozen`] was made (or its cache last cleared).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CacheStats {
    /// Distinct token prefixes held.
    pub nodes: usize,
    /// Steps whose output came from the cache (their prefix was decoded by an earlier batch).
    pub cached: u64,
    /// Steps whose output came from another trajectory of the same batch with that prefix.
    pub shared: u64,
    /// Steps whose logits were computed.
    pub computed: u64,
}

impl CacheStats {
    /// Fraction of the steps decoded without computing their logits.
    pub fn hit_rate(&self) -> f64 {
        let all = self.cached + self.shared + self.computed;
        if all == 0 {
            0.0
        } else {
            (self.cached + self.shared) as f64 / all as f64
        }
    }
}

/// Where a step's output comes from while a batch is decoded.
#[derive(Clone, Copy)]
enum Slot {
    Known(u32),
    Row(usize),
}

/// The parent of a new prefix: a cache node, or another new prefix of the batch (a row).
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
enum Parent {
    Node(u32),
    Row(usize),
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
    /// [H, logits] row-major, `bias` [logits].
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

    fn decode_pass(&self, inputs: &[&[f64]]) -> Vec<Vec<f64>> {
        let tokens: Vec<Vec<u32>> = inputs.iter().map(|v| self.spec.tokens(v)).collect();
        let mut slots: Vec<Vec<Slot>> = tokens
            .iter()
            .map(|t| vec![Slot::Row(usize::MAX); t.len()])
            .collect();

        // Look the prefixes up in the cache: how deep each trajectory is known.
        let (caching, epoch, reached) = {
            let mut cache = self.lock_cache();
            let caching = cache.limit > 0;
            let mut reached = vec![(0usize, 0u32); tokens.len()];
            if caching {
                for (i, seq) in tokens.iter().enumerate() {
                    let mut node = 0;
                    let mut depth = 0;
                    while depth < seq.len() {
                        match cache.children.get(&(node, seq[depth])) {
                            Some(&child) => {
                                slots[i][depth] = Slot::Known(cache.argmax[child as usize]);
                                node = child;
                                depth += 1;
                            }
                            None => break,
                        }
                    }
                    reached[i] = (depth, node);
                    cache.stats.cached += depth as u64;
                }
            }
            (caching, cache.epoch, reached)
        };

        // The new prefixes, each once (a row): its parent, last token, and the trajectory
        // and step whose LSTM run provides its hidden state.
        let mut rows: Vec<(Parent, u32, usize, usize)> = Vec::new();
        let mut index: HashMap<(Parent, u32), usize> = HashMap::new();
        let mut shared = 0u64;
        for (i, seq) in tokens.iter().enumerate() {
            let (depth, node) = reached[i];
            let mut parent = Parent::Node(node);
            for t in depth..seq.len() {
                let key = (parent, seq[t]);
                let r = match caching.then(|| index.get(&key)).flatten() {
                    Some(&r) => {
                        shared += 1;
                        r
                    }
                    None => {
                        rows.push((parent, seq[t], i, t));
                        if caching {
                            index.insert(key, rows.len() - 1);
                        }
                        rows.len() - 1
                    }
                };
                slots[i][t] = Slot::Row(r);
                parent = Parent::Row(r);
            }
        }

        // Hidden states of the rows: one LSTM run per trajectory that owns a row, as far as
        // its last owned step.
        let h = self.spec.hidden;
        let mut states = vec![0.0; rows.len() * h];
        let mut owned: Vec<Vec<(usize, usize)>> = vec![Vec::new(); tokens.len()];
        for (r, &(_, _, i, t)) in rows.iter().enumerate() {
            owned[i].push((t, r));
        }
        for (i, steps) in owned.iter().enumerate() {
            if let Some(&(last, _)) = steps.last() {
                let mut next = steps.iter().peekable();
                self.run_lstm(&tokens[i][..=last], |t, state| {
                    if let Some(&(_, r)) = next.next_if(|&&(s, _)| s == t) {
                        states[r * h..(r + 1) * h].copy_from_slice(state);
                    }
                });
            }
        }
        let argmax = self.argmax_rows(&states);

        if caching {
            self.remember(&rows, &argmax, epoch, shared);
        }

        slots
            .iter()
            .map(|steps| {
                let mut out = vec![0.0; 2 * steps.len()];
                for (t, slot) in steps.iter().enumerate() {
                    let id = match *slot {
                        Slot::Known(id) => id,
                        Slot::Row(r) => argmax[r],
                    };
                    (out[t], out[steps.len() + t]) = self.spec.decode_id(id);
                }
                out
            })
            .collect()
    }

    /// Adds a batch's new prefixes to the cache, parents first (rows are made in that
    /// order). Another thread may have added some meanwhile: same prefix, same value.
    fn remember(
        &self,
        rows: &[(Parent, u32, usize, usize)],
        argmax: &[u32],
        epoch: u64,
        shared: u64,
    ) {
        let mut cache = self.lock_cache();
        cache.stats.shared += shared;
        cache.stats.computed += rows.len() as u64;
        if cache.argmax.len() + rows.len() > cache.limit {
            cache.clear();
        }
        let stale = cache.epoch != epoch;
        let mut node_of: Vec<Option<u32>> = vec![None; rows.len()];
        for (r, &(parent, token, _, _)) in rows.iter().enumerate() {
            let parent = match parent {
                Parent::Node(0) => Some(0),
                Parent::Node(n) => (!stale).then_some(n),
                Parent::Row(p) => node_of[p],
            };
            let Some(parent) = parent else { continue };
            let node = match cache.children.get(&(parent, token)) {
                Some(&node) => node,
                None if cache.argmax.len() < cache.limit => {
                    let node = cache.argmax.len() as u32;
                    cache.argmax.push(argmax[r]);
                    cache.children.insert((parent, token), node);
                    node
                }
                None => continue,
            };
            debug_assert_eq!(cache.argmax[node as usize], argmax[r]);
            node_of[r] = Some(node);
        }
    }

    /// Runs the LSTM over `tokens` from the zero state, handing each step's h_t to `visit`.
    /// Fixed order: z = x·Wx, then + h_k·U_k for k = 0..H, then + b.
    fn run_lstm(&self, tokens: &[u32], mut visit: impl FnMut(usize, &[f64])) {
        let h = self.spec.hidden;
        let g = 4 * h;
        let lstm = &self.weights.lstm;
        let (wx, rest) = lstm.split_at(g);
        let (u, b) = rest.split_at(g * h);
        let mut state = vec![0.0; h];
        let mut cell = vec![0.0; h];
        let mut z = vec![0.0; g];
        for (t, &token) in tokens.iter().enumerate() {
            let x = token as f64;
            for (zj, w) in z.iter_mut().zip(wx) {
                *zj = x * w;
            }
            accumulate(&mut z, &state, u);
            for (zj, bj) in z.iter_mut().zip(b) {
                *zj += bj;
            }
            for k in 0..h {
                let i = sigmoid(z[k]);
                let f = sigmoid(z[h + k]);
                let gg = z[2 * h + k].tanh();
                let o = sigmoid(z[3 * h + k]);
                cell[k] = f * cell[k] + i * gg;
                state[k] = o * cell[k].tanh();
            }
            visit(t, &state);
        }
    }

    /// The exact argmax (lowest index on ties) of the `f64` logits b_j + [`dot`](h, w_j) of
    /// each hidden state (`states` holds them, H values each).
    fn argmax_rows(&self, states: &[f64]) -> Vec<u32> {
        let h = self.spec.hidden;
        let w = &*self.weights;
        // A zero state gives λ_j = ±0 + b_j: the bias decides, and the f32 search would
        // see every logit tie.
        let (zero, live): (Vec<usize>, Vec<usize>) = (0..states.len() / h)
            .partition(|&r| states[r * h..(r + 1) * h].iter().all(|&v| v == 0.0));
        let mut out = vec![w.bias_argmax; states.len() / h];
        if zero.len() < out.len() {
            let compact: Vec<f64> = live
                .iter()
                .flat_map(|&r| &states[r * h..(r + 1) * h])
                .copied()
                .collect();
            for (&r, id) in live.iter().zip(self.search(&compact)) {
                out[r] = id;
            }
        }
        out
    }

    /// [`Frozen::argmax_rows`] by an `f32` search and an `f64` re-check.
    ///
    /// The logits are first computed in `f32`: ℓ_j = fl32(h·w_j + b_j). If e bounds
    /// |ℓ_j − L_j| and d bounds |λ_j − L_j| for every j (L exact, λ the `f64` value), the
    /// `f64` argmax j* satisfies ℓ_j* ≥ ℓ_max − 2(e + d), so only the logits that pass that
    /// test are recomputed in `f64`. With rounding of h and w to `f32` (2 roundings per
    /// product), H + 1 terms and any summation order, with or without fused multiply-adds,
    /// e ≤ γ_{H+3}(2⁻²⁴)·S with S = max|w|·Σ|h_k| + max|b| ≥ Σ|w_kj·h_k| + |b_j|;
    /// d ≤ γ_{H+2}(2⁻⁵³)·S; plus (H + 1)·2⁻¹⁴⁷ for underflow. The margin used is twice
    /// 2(e + d). On the thesis's hidden states it leaves about 1.002 candidates per state.
    fn search(&self, states: &[f64]) -> Vec<u32> {
        let h = self.spec.hidden;
        let w = &*self.weights;
        let rows = states.len() / h;
        let relative = gamma(h + 3, f32::EPSILON as f64 / 2.0) + gamma(h + 2, f64::EPSILON / 2.0);
        let underflow = (h + 1) as f64 * 2f64.powi(-147);
        let mut tracker = Tracker {
            margin: states
                .chunks_exact(h)
                .map(|s| {
                    let sum: f64 = s.iter().map(|v| v.abs()).sum();
                    4.0 * (relative * (w.max_kernel * sum + w.max_bias) + underflow)
                })
                .collect(),
            best: vec![f32::NEG_INFINITY; rows],
            candidates: vec![Vec::new(); rows],
        };
        let states32: Vec<f32> = states.iter().map(|&v| v as f32).collect();
        match &w.scan {
            Scan::Gemm { kernel, bias } => self.scan_gemm(&states32, kernel, bias, &mut tracker),
            #[cfg(target_arch = "x86_64")]
            Scan::Avx512 {
                panels,
                bias,
                proof,
            } => {
                // SAFETY: `Scan::Avx512` holds the detection's proof that the CPU has
                // AVX-512F; `panels` and `bias` are laid out as `Scan::new` built them.
                unsafe {
                    avx512::scan(
                        *proof,
                        &states32,
                        h,
                        self.spec.logits,
                        panels,
                        bias,
                        &mut tracker,
                    )
                }
            }
        }

        states
            .chunks_exact(h)
            .zip(&tracker.candidates)
            .enumerate()
            .map(|(r, (state, candidates))| {
                let floor = tracker.floor(r);
                let mut pick = (u32::MAX, f64::NEG_INFINITY);
                for &(j, l) in candidates {
                    if (l as f64) < floor {
                        continue;
                    }
                    let ju = j as usize;
                    let exact = dot(state, &w.kernel_t[ju * h..(ju + 1) * h]) + w.bias[ju];
                    if exact > pick.1 || pick.0 == u32::MAX {
                        pick = (j, exact);
                    }
                }
                pick.0
            })
            .collect()
    }

    /// The `f32` logits by `matrixmultiply::sgemm` on blocks of [`ROW_BLOCK`] states ×
    /// [`COLUMN_BLOCK`] logits, each block scanned while it is in cache.
    fn scan_gemm(&self, states32: &[f32], kernel: &[f32], bias: &[f32], tracker: &mut Tracker) {
        let (h, n) = (self.spec.hidden, self.spec.logits);
        let rows = states32.len() / h;
        let mut block = vec![0.0f32; ROW_BLOCK * COLUMN_BLOCK];
        // Column blocks outermost: a block of the kernel is read from memory once, then
        // re-packed from cache for the following row blocks.
        for j0 in (0..n).step_by(COLUMN_BLOCK) {
            let nb = COLUMN_BLOCK.min(n - j0);
            let bias = &bias[j0..j0 + nb];
            for r0 in (0..rows).step_by(ROW_BLOCK) {
                let m = ROW_BLOCK.min(rows - r0);
                // SAFETY: A is rows r0..r0+m of `states32` ([m, h], row stride h), B columns
                // j0..j0+nb of `kernel` ([h, nb] inside [h, n], row stride n), C the first
                // m·nb values of `block` ([m, nb], row stride nb); all in bounds, C disjoint.
                unsafe {
                    matrixmultiply::sgemm(
                        m,
                        h,
                        nb,
                        1.0,
                        states32[r0 * h..].as_ptr(),
                        h as isize,
                        1,
                        kernel[j0..].as_ptr(),
                        n as isize,
                        1,
                        0.0,
                        block.as_mut_ptr(),
                        nb as isize,
                        1,
                    );
                }
                for (rr, logits) in block[..m * nb].chunks_exact_mut(nb).enumerate() {
                    let top = add_and_max(logits, bias);
                    if top as f64 >= tracker.floor(r0 + rr) {
                        tracker.offer(r0 + rr, j0, logits, top);
                    }
                }
            }
        }
    }
}

/// The fused AVX-512 kernel of [`Kernel::Avx512`].
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    use super::Tracker;

    /// Hidden states per tile.
    pub const MR: usize = 8;
    /// Vectors of 16 logits per tile row (written out in [`tile`]).
    const NV: usize = 3;
    /// Logits per tile (and per panel of the packed kernel).
    pub const NR: usize = 16 * NV;
    /// Panels per column group: 32 × 24 KB of kernel, re-read from L2 for every tile.
    const GROUP: usize = 32;

    /// Offers every tile row with a logit at or above its floor to `tracker`.
    ///
    /// # Safety
    /// The CPU must have AVX-512F (what the `Avx512` proof it takes stands for); `panels`
    /// and `bias` as [`super::Scan::Avx512`] holds them for `n` logits and `h` hidden units.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn scan(
        _: super::Avx512,
        states32: &[f32],
        h: usize,
        n: usize,
        panels: &[f32],
        bias: &[f32],
        tracker: &mut Tracker,
    ) {
        let rows = states32.len() / h;
        let count = n.div_ceil(NR);
        assert!(panels.len() == count * h * NR && bias.len() == count * NR);
        // The states in tiles [tile][H][MR], zero rows as padding.
        let tiles = rows.div_ceil(MR);
        let mut packed = vec![0.0f32; tiles * h * MR];
        for (r, state) in states32.chunks_exact(h).enumerate() {
            for (k, &v) in state.iter().enumerate() {
                packed[(r / MR) * h * MR + k * MR + r % MR] = v;
            }
        }
        let mut out = [[0.0f32; NR]; MR];
        for g0 in (0..count).step_by(GROUP) {
            for t in 0..tiles {
                let a = &packed[t * h * MR..(t + 1) * h * MR];
                let live = MR.min(rows - t * MR);
                let mut floors = [f32::INFINITY; MR];
                for (r, f) in floors.iter_mut().enumerate().take(live) {
                    *f = tracker.floor32(t * MR + r);
                }
                for p in g0..(g0 + GROUP).min(count) {
                    let b = &panels[p * h * NR..(p + 1) * h * NR];
                    // SAFETY: this function's caller has AVX-512F (its # Safety); `b` is a
                    // whole panel and the bias slice NR wide, as `tile` reads them.
                    let flagged =
                        unsafe { tile(a, b, &bias[p * NR..(p + 1) * NR], &floors, &mut out) };
                    if flagged == 0 {
                        continue;
                    }
                    let width = NR.min(n - p * NR);
                    for (r, logits) in out.iter().enumerate().take(live) {
                        if flagged & (1 << r) != 0 {
                            let logits = &logits[..width];
                            let top = logits.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
                            tracker.offer(t * MR + r, p * NR, logits, top);
                            floors[r] = tracker.floor32(t * MR + r);
                        }
                    }
                }
            }
        }
    }

    /// The MR × NR logits of a tile, `a` the states [H][MR] and `b` the panel [H][NR]; rows
    /// with a logit ≥ their floor are flagged (bit r) and written to `out`.
    ///
    /// # Safety
    /// The CPU must have AVX-512F; `b` holds a whole panel and `bias` NR values.
    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn tile(
        a: &[f32],
        b: &[f32],
        bias: &[f32],
        floors: &[f32; MR],
        out: &mut [[f32; NR]; MR],
    ) -> u8 {
        // SAFETY: the caller has AVX-512F (# Safety). Each chunk `bk` holds NR = 16·NV
        // values, read 16 at a time at offsets 0, 16 and 32; `bias` holds NR values, read
        // at 16·v for v < NV; each `out[r]` holds NR, written at 16·v for v < NV.
        unsafe {
            debug_assert!(b.len() / NR == a.len() / MR && bias.len() == NR);
            let mut acc = [[_mm512_setzero_ps(); NV]; MR];
            for (ak, bk) in a.as_chunks::<MR>().0.iter().zip(b.as_chunks::<NR>().0) {
                let p = bk.as_ptr();
                let bv = [
                    _mm512_loadu_ps(p),
                    _mm512_loadu_ps(p.add(16)),
                    _mm512_loadu_ps(p.add(32)),
                ];
                for (&ar, acc) in ak.iter().zip(&mut acc) {
                    let av = _mm512_set1_ps(ar);
                    acc[0] = _mm512_fmadd_ps(av, bv[0], acc[0]);
                    acc[1] = _mm512_fmadd_ps(av, bv[1], acc[1]);
                    acc[2] = _mm512_fmadd_ps(av, bv[2], acc[2]);
                }
            }
            let mut flagged = 0u8;
            for (r, acc) in acc.iter_mut().enumerate() {
                let floor = _mm512_set1_ps(floors[r]);
                let mut hit = 0u16;
                for (v, acc) in acc.iter_mut().enumerate() {
                    *acc = _mm512_add_ps(*acc, _mm512_loadu_ps(bias[16 * v..].as_ptr()));
                    hit |= _mm512_cmp_ps_mask::<_CMP_GE_OQ>(*acc, floor);
                }
                if hit != 0 {
                    flagged |= 1 << r;
                    for (v, acc) in acc.iter().enumerate() {
                        _mm512_storeu_ps(out[r][16 * v..].as_mut_ptr(), *acc);
                    }
                }
            }
            flagged
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The `f32` kernels this CPU can run.
    fn kernels() -> Vec<Kernel> {
        let mut all = vec![Kernel::Gemm];
        if Kernel::detect() != Kernel::Gemm {
            all.push(Kernel::detect());
        }
        all
    }

    fn tiny() -> ThesisCode {
        ThesisCode {
            hidden: 2,
            logits: 10,
            ..ThesisCode::default()
        }
    }

    /// Random scaled trajectories of `steps` steps, a random walk so that the tokens vary.
    fn walks(count: usize, steps: usize, seed: u64) -> Vec<Vec<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..count)
            .map(|_| {
                let mut v = vec![0.0; 2 * steps];
                let (mut x, mut y) = (rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
                for t in 0..steps {
                    x = f64::clamp(x + rng.random_range(-0.2..0.2), -1.0, 1.0);
                    y = f64::clamp(y + rng.random_range(-0.2..0.2), -1.0, 1.0);
                    (v[t], v[steps + t]) = (x, y);
                }
                v
            })
            .collect()
    }

    fn refs(v: &[Vec<f64>]) -> Vec<&[f64]> {
        v.iter().map(|t| t.as_slice()).collect()
    }

    /// The pipeline written out naively: the LSTM gate by gate, every logit in `f64`, a
    /// linear argmax.
    fn naive_ids(frozen: &Frozen, scaled: &[f64]) -> Vec<u32> {
        let spec = frozen.spec();
        let (h, n) = (spec.hidden, spec.logits);
        let p = frozen.lstm_parameters();
        let wx = |col: usize| p[col];
        let u = |row: usize, col: usize| p[4 * h + row * 4 * h + col];
        let b = |col: usize| p[4 * h + 4 * h * h + col];
        let w = &frozen.weights;
        let (mut hs, mut cs) = (vec![0.0; h], vec![0.0; h]);
        let mut ids = Vec::new();
        for token in spec.tokens(scaled) {
            let x = token as f64;
            let pre = |gate: usize, k: usize, hs: &[f64]| {
                let col = gate * h + k;
                let mut z = x * wx(col);
                for (m, hm) in hs.iter().enumerate() {
                    z += hm * u(m, col);
                }
                z + b(col)
            };
            let mut next = vec![0.0; h];
            for k in 0..h {
                let i = 1.0 / (1.0 + (-pre(0, k, &hs)).exp());
                let f = 1.0 / (1.0 + (-pre(1, k, &hs)).exp());
                let g = pre(2, k, &hs).tanh();
                let o = 1.0 / (1.0 + (-pre(3, k, &hs)).exp());
                cs[k] = f * cs[k] + i * g;
                next[k] = o * cs[k].tanh();
            }
            hs = next;
            let logits: Vec<f64> = (0..n)
                .map(|j| dot(&hs, &w.kernel_t[j * h..(j + 1) * h]) + w.bias[j])
                .collect();
            let mut best = 0;
            for j in 1..n {
                if logits[j] > logits[best] {
                    best = j;
                }
            }
            ids.push(best as u32);
        }
        ids
    }

    fn decoded(spec: &ThesisCode, ids: &[u32]) -> Vec<f64> {
        let mut out = vec![0.0; 2 * ids.len()];
        for (t, &id) in ids.iter().enumerate() {
            (out[t], out[ids.len() + t]) = spec.decode_id(id);
        }
        out
    }

    #[test]
    fn tokenisation_by_hand() {
        let spec = ThesisCode::default();
        assert_eq!(spec.token_levels(), 27);
        assert_eq!(spec.token(-1.0, -1.0), 0);
        assert_eq!(spec.token(1.0, 1.0), 26 * 27 + 26);
        assert_eq!(spec.token(1.0, 1.0), 728);
        // (0 + 1)/0.075 = 13.33 → 13; (−0.5 + 1)/0.075 = 6.67 → 7.
        assert_eq!(spec.token(0.0, -0.5), 13 * 27 + 7);
        // Out of range clamps; 0.96 → 26.13 → 26.
        assert_eq!(spec.token(3.0, -7.0), 26 * 27);
        assert_eq!(spec.token(0.96, f64::NAN), 26 * 27);
        // Block layout: x's first, then y's.
        assert_eq!(spec.tokens(&[-1.0, 0.0, 1.0, -0.5]), vec![26, 13 * 27 + 7]);
    }

    #[test]
    fn decoding_an_id_by_hand() {
        let spec = ThesisCode::default();
        assert_eq!(spec.decode_levels(), 267);
        let (x, y) = spec.decode_id(267 * 5 + 7);
        assert!((x - (-1.0 + 0.0375)).abs() < 1e-12, "{x}");
        assert!((y - (-1.0 + 0.0525)).abs() < 1e-12, "{y}");
        assert_eq!(spec.decode_id(0), (-1.0, -1.0));
        // The last id the 71 288 logits reach is (266, 265); (266, 266) is never decoded.
        let (x, y) = spec.decode_id(LOGITS as u32 - 1);
        assert!((x - 0.995).abs() < 1e-12 && (y - 0.9875).abs() < 1e-12);
        assert_eq!(LOGITS + 1, 267 * 267);
    }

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

    /// More rows than a row block and more logits than a column block: the blocked `f32`
    /// search with its `f64` re-check finds the `f64` argmax.
    #[test]
    fn blocked_search_finds_the_f64_argmax() {
        let spec = ThesisCode {
            hidden: 16,
            logits: 2 * COLUMN_BLOCK + 123,
            ..ThesisCode::default()
        };
        let trajectories = walks(12, 50, 4);
        const { assert!(12 * 50 > 2 * ROW_BLOCK) };
        for kernel in kernels() {
            let frozen = Frozen::generate(&spec, 3, kernel).with_cache_limit(0);
            let out = frozen.decode_batch(&refs(&trajectories));
            for (t, o) in trajectories.iter().zip(&out) {
                assert_eq!(o, &decoded(&spec, &naive_ids(&frozen, t)));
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

    /// Trajectories sharing prefixes, duplicates, different lengths.
    fn overlapping(seed: u64) -> Vec<Vec<f64>> {
        let base = walks(6, 50, seed);
        let mut out = base.clone();
        let mut rng = ChaCha8Rng::seed_from_u64(seed + 100);
        for k in 0..30 {
            let mut v = base[k % 6].clone();
            let from = rng.random_range(0..50);
            for x in &mut v[from..50] {
                *x = rng.random_range(-1.0..1.0);
            }
            out.push(v);
        }
        out.push(
            base[0][..20]
                .iter()
                .chain(&base[0][50..70])
                .copied()
                .collect(),
        );
        out
    }

    #[test]
    fn the_cache_never_changes_a_result() {
        let spec = ThesisCode {
            hidden: 8,
            logits: 500,
            ..ThesisCode::default()
        };
        let trajectories = overlapping(2);
        let inputs = refs(&trajectories);
        let plain = Frozen::new(&spec, 9).with_cache_limit(0);
        let expected = plain.decode_batch(&inputs);
        assert_eq!(plain.cache_stats().nodes, 0);
        for (t, o) in trajectories.iter().zip(&expected) {
            assert_eq!(o, &decoded(&spec, &naive_ids(&plain, t)));
        }

        let cached = Frozen::new(&spec, 9);
        assert_eq!(cached.decode_batch(&inputs), expected);
        let first = cached.cache_stats();
        assert!(first.shared > 0 && first.cached == 0);
        assert_eq!(first.nodes as u64, first.computed);
        // Again, all from the cache; then one at a time; then in reverse order.
        assert_eq!(cached.decode_batch(&inputs), expected);
        assert_eq!(cached.cache_stats().computed, first.computed);
        for (v, e) in inputs.iter().zip(&expected) {
            assert_eq!(&cached.decode(v), e);
        }
        let mut reversed = inputs.clone();
        reversed.reverse();
        let mut back = cached.decode_batch(&reversed);
        back.reverse();
        assert_eq!(back, expected);

        // A cache too small for one batch keeps being emptied.
        let small = Frozen::new(&spec, 9).with_cache_limit(40);
        for _ in 0..3 {
            assert_eq!(small.decode_batch(&inputs), expected);
            assert!(small.cache_stats().nodes <= 40);
        }
        for (v, e) in inputs.iter().zip(&expected) {
            assert_eq!(&small.decode(v), e);
        }

        // Threads sharing one cache, each in its own order.
        let shared = Frozen::new(&spec, 9).with_cache_limit(300);
        std::thread::scope(|s| {
            for k in 0..4 {
                let shared = shared.clone();
                let (inputs, expected) = (&inputs, &expected);
                s.spawn(move || {
                    for round in 0..5 {
                        let order: Vec<usize> = (0..inputs.len())
                            .map(|i| (i * (2 * k + 1) + round) % inputs.len())
                            .collect();
                        let batch: Vec<&[f64]> = order.iter().map(|&i| inputs[i]).collect();
                        for (o, &i) in shared.decode_batch(&batch).iter().zip(&order) {
                            assert_eq!(o, &expected[i]);
                        }
                    }
                });
            }
        });
    }

    #[test]
    fn cache_statistics_count_steps() {
        let frozen = Frozen::new(&tiny(), 1);
        let v = walks(1, 50, 3).pop().unwrap();
        frozen.decode_batch(&[&v, &v]);
        let s = frozen.cache_stats();
        assert_eq!((s.cached, s.shared, s.computed, s.nodes), (0, 50, 50, 50));
        frozen.decode_batch(&[&v, &v]);
        assert_eq!(frozen.cache_stats().cached, 100);
        assert!((frozen.cache_stats().hit_rate() - 150.0 / 200.0).abs() < 1e-12);
        frozen.clear_cache();
        assert_eq!(frozen.cache_stats(), CacheStats::default());
    }

    /// A front end whose logits are its bias alone: the Dense kernel is 0.
    fn bias_only(bias: Vec<f64>, kernel: Kernel) -> Frozen {
        let spec = tiny();
        let lstm = Frozen::new(&spec, 0).lstm_parameters().to_vec();
        Frozen::from_parts(&spec, 0, lstm, &[0.0; 20], bias, kernel).with_cache_limit(0)
    }

    #[test]
    fn ties_go_to_the_lowest_index() {
        let v = walks(1, 50, 0).pop().unwrap();
        let id_of = |frozen: &Frozen| {
            let out = frozen.decode(&v);
            assert!(out[..50].iter().all(|&x| x == out[0]));
            assert!(out[50..].iter().all(|&y| y == out[50]));
            (out[0], out[50])
        };
        let spec = tiny();
        for kernel in kernels() {
            let mut bias = vec![0.0; 10];
            (bias[3], bias[7]) = (1.0, 1.0);
            assert_eq!(id_of(&bias_only(bias, kernel)), spec.decode_id(3));
            // All logits 0: id 0.
            assert_eq!(id_of(&bias_only(vec![0.0; 10], kernel)), spec.decode_id(0));
        }
    }

    #[test]
    fn differences_below_f32_resolution_are_resolved_in_f64() {
        let spec = tiny();
        for kernel in kernels() {
            // f32 sees ids 3 and 7 equal (1 + 1e-12 rounds to 1); f64 does not.
            let mut bias = vec![0.0; 10];
            (bias[3], bias[7]) = (1.0, 1.0 + 1e-12);
            let out = bias_only(bias, kernel).decode(&walks(1, 50, 0)[0]);
            assert_eq!((out[0], out[50]), spec.decode_id(7));
            let mut bias = vec![0.5; 10];
            (bias[2], bias[3]) = (1.0 + 1e-12, 1.0);
            let out = bias_only(bias, kernel).decode(&walks(1, 50, 0)[0]);
            assert_eq!((out[0], out[50]), spec.decode_id(2));
        }
    }
}
