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
