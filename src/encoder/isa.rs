//! The instruction sets the numeric kernels are compiled for, detected at run time: the one
//! detector of both numeric engines ([`super::recurrent`], [`super::thesis_code`]).
//!
//! A kernel compiled with `#[target_feature]` may only run on a CPU that has the feature, so
//! calling one is `unsafe`. The proofs here make those calls sound by construction: an
//! [`Isa`] of kind [`Kind::Avx512`] or [`Kind::Avx2`], and an [`Avx512`], can only be made
//! by [`Isa::best`], [`Isa::available`] and [`Avx512::detect`], which ask the CPU; code
//! that holds one may run the matching kernels.

/// Proof that the CPU has AVX-512F and FMA. Only [`Avx512::detect`] makes one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Avx512(());

impl Avx512 {
    /// The proof, when the CPU has AVX-512F and FMA (the detection is cached by `std`).
    pub fn detect() -> Option<Self> {
        #[cfg(target_arch = "x86_64")]
        if is_x86_feature_detected!("avx512f") && is_x86_feature_detected!("fma") {
            return Some(Avx512(()));
        }
        None
    }
}

/// Proof that the CPU has AVX2 and FMA. Only [`Isa::best`] and [`Isa::available`] make one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Avx2(());

impl Avx2 {
    fn detect() -> Option<Self> {
        #[cfg(target_arch = "x86_64")]
        if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
            return Some(Avx2(()));
        }
        None
    }
}

/// Which kernels an [`Isa`] runs; the vector kinds carry their proof.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// 512-bit vectors with FMA.
    Avx512(Avx512),
    /// 256-bit vectors with FMA.
    Avx2(Avx2),
    /// The build's own target: any CPU.
    Portable,
}

/// An instruction set this CPU has (all of them give the same bits).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Isa(Kind);

impl Isa {
    /// The best the CPU has.
    pub fn best() -> Self {
        Self::available()
            .pop()
            .expect("the portable kernels run everywhere")
    }

    /// Every instruction set the CPU has, the portable one first and the best last (for
    /// tests that compare the paths bit for bit).
    pub fn available() -> Vec<Self> {
        let mut all = vec![Isa(Kind::Portable)];
        all.extend(Avx2::detect().map(|p| Isa(Kind::Avx2(p))));
        all.extend(Avx512::detect().map(|p| Isa(Kind::Avx512(p))));
        all
    }

    /// The portable kernels, which need no proof.
    pub const fn portable() -> Self {
        Isa(Kind::Portable)
    }

    /// Its kernels, with the proof they need.
    pub fn kind(self) -> Kind {
        self.0
    }
}

/// Defines `fn $name(isa: Isa, shape: $shape, args…) -> $ret`, which runs
/// `$pass(shape, args…)` (an `#[inline(always)]` pass of one sample through a small
/// network). Where `shape` is `$constant` (the built-in tasks' size) the pass is compiled
/// with it as a constant, so that the compiler knows every loop's bounds (it drops their
/// checks, unrolls and vectorises them for that shape): once with 256-bit vectors, run
/// where `isa` has AVX2, and once for any x86-64. Any other shape runs the pass sized at
/// run time. AVX2 is enabled without FMA, so a multiply and an add stay two roundings: the
/// arithmetic, and so every bit, is the same on every path.
macro_rules! shaped {
    ($shape:ty = $constant:expr;
     $(#[$doc:meta])* fn $name:ident($($arg:ident: $ty:ty),*) -> $ret:ty = $pass:ident) => {
        $(#[$doc])*
        pub(super) fn $name(isa: $crate::encoder::isa::Isa, shape: $shape, $($arg: $ty),*) -> $ret {
            if shape != $constant {
                return $pass(shape, $($arg),*);
            }
            match isa.kind() {
                #[cfg(target_arch = "x86_64")]
                $crate::encoder::isa::Kind::Avx2(_) | $crate::encoder::isa::Kind::Avx512(_) => {
                    #[target_feature(enable = "avx2")]
                    fn compiled($($arg: $ty),*) -> $ret {
                        $pass($constant, $($arg),*)
                    }
                    // SAFETY: both proofs are made only where the CPU has AVX2.
                    unsafe { compiled($($arg),*) }
                }
                _ => $pass($constant, $($arg),*),
            }
        }
    };
}
pub(crate) use shaped;

/// The element types the peak loop ([`Isa::multiply_adds`]) is measured in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Width {
    F64,
    F32,
}

/// Registers of independent multiply-add chains in a peak loop: enough to cover the
/// latency of two FMA units (4 to 5 cycles each).
const CHAINS: usize = 8;

/// `rounds` multiply-adds on [`CHAINS`] registers of `$vector` (each op `$fma` of
/// `$set1` constants), returning their sum so that none is optimised away. The chains
/// start apart and converge to ½ (v·½ + ¼), so no value is subnormal.
macro_rules! peak_loop {
    ($name:ident, $features:literal, $t:ty, $vector:ty, $set1:ident, $fma:ident, $add:ident, $store:ident, $lanes:literal) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $features)]
        fn $name(rounds: usize) -> f64 {
            use std::arch::x86_64::*;
            let m: $vector = $set1(std::hint::black_box(0.5));
            let a: $vector = $set1(std::hint::black_box(0.25));
            let mut acc: [$vector; CHAINS] =
                std::array::from_fn(|i| $set1(1.0 + i as $t / CHAINS as $t));
            for _ in 0..rounds {
                for v in acc.iter_mut() {
                    *v = $fma(*v, m, a);
                }
            }
            let sum = acc[1..].iter().fold(acc[0], |s, v| $add(s, *v));
            let mut out = [0.0 as $t; $lanes];
            // SAFETY: `out` holds one vector's lanes.
            unsafe { $store(out.as_mut_ptr(), sum) };
            out.iter().map(|&v| f64::from(v)).sum()
        }
    };
}
peak_loop!(
    avx512_f64,
    "avx512f,fma",
    f64,
    __m512d,
    _mm512_set1_pd,
    _mm512_fmadd_pd,
    _mm512_add_pd,
    _mm512_storeu_pd,
    8
);
peak_loop!(
    avx512_f32,
    "avx512f,fma",
    f32,
    __m512,
    _mm512_set1_ps,
    _mm512_fmadd_ps,
    _mm512_add_ps,
    _mm512_storeu_ps,
    16
);
peak_loop!(
    avx2_f64,
    "avx2,fma",
    f64,
    __m256d,
    _mm256_set1_pd,
    _mm256_fmadd_pd,
    _mm256_add_pd,
    _mm256_storeu_pd,
    4
);
peak_loop!(
    avx2_f32,
    "avx2,fma",
    f32,
    __m256,
    _mm256_set1_ps,
    _mm256_fmadd_ps,
    _mm256_add_ps,
    _mm256_storeu_ps,
    8
);

/// The portable peak loop: a multiply and an add per step (a fused multiply-add is a
/// library call without the FMA instruction), on `N` scalar chains.
fn portable<T, const N: usize>(rounds: usize) -> f64
where
    T: Copy + From<f32> + Into<f64> + std::ops::Mul<Output = T> + std::ops::Add<Output = T>,
{
    let (m, a) = (
        std::hint::black_box(T::from(0.5)),
        std::hint::black_box(T::from(0.25)),
    );
    let mut acc: [T; N] = std::array::from_fn(|i| T::from(1.0 + i as f32 / N as f32));
    for _ in 0..rounds {
        for v in acc.iter_mut() {
            *v = *v * m + a;
        }
    }
    acc.iter().map(|&v| v.into()).sum()
}

impl Isa {
    /// Runs `rounds` rounds of independent multiply-add chains in `width` on this
    /// instruction set's widest vectors and returns the floating-point operations done (a
    /// multiply-add is two): the machine's peak, for `aurora bench`, which no real kernel
    /// beats.
    pub fn multiply_adds(self, width: Width, rounds: usize) -> usize {
        // The proofs `Avx512` and `Avx2` are only made where the CPU has the features these
        // loops are compiled for.
        let (sum, lanes) = match (self.kind(), width) {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: this is an `Avx512` proof (above).
            (Kind::Avx512(_), Width::F64) => (unsafe { avx512_f64(rounds) }, 8),
            #[cfg(target_arch = "x86_64")]
            // SAFETY: this is an `Avx512` proof (above).
            (Kind::Avx512(_), Width::F32) => (unsafe { avx512_f32(rounds) }, 16),
            #[cfg(target_arch = "x86_64")]
            // SAFETY: this is an `Avx2` proof (above).
            (Kind::Avx2(_), Width::F64) => (unsafe { avx2_f64(rounds) }, 4),
            #[cfg(target_arch = "x86_64")]
            // SAFETY: this is an `Avx2` proof (above).
            (Kind::Avx2(_), Width::F32) => (unsafe { avx2_f32(rounds) }, 8),
            (_, Width::F64) => (portable::<f64, 16>(rounds), 16 / CHAINS),
            (_, Width::F32) => (portable::<f32, 32>(rounds), 32 / CHAINS),
        };
        std::hint::black_box(sum);
        2 * rounds * CHAINS * lanes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_detected_sets_are_what_the_cpu_reports() {
        let all = Isa::available();
        assert_eq!(all[0], Isa::portable());
        assert_eq!(Isa::best(), *all.last().unwrap());
        #[cfg(target_arch = "x86_64")]
        {
            let fma = is_x86_feature_detected!("fma");
            let avx512 = fma && is_x86_feature_detected!("avx512f");
            let avx2 = fma && is_x86_feature_detected!("avx2");
            assert_eq!(Avx512::detect().is_some(), avx512);
            assert_eq!(all.len(), 1 + usize::from(avx2) + usize::from(avx512));
        }
    }
}
