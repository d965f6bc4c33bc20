//! The element type of the recurrent engine: `f64`, the default, in which every result is
//! bit-reproducible against the earlier builds, and `f32`, TensorFlow's (the thesis's)
//! training precision, whose products run twice as many lanes per instruction and move half
//! the bytes. Parameters are stored and optimised in `f64` either way; a pass in `f32`
//! rounds them on the way in and widens its gradients on the way out.

use std::cell::{Cell, RefCell};
use std::fmt::Debug;
use std::iter::Sum;
use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};
use std::thread::LocalKey;

use super::buffers::{buffer, recycle};

/// A floating-point type the engine computes in.
pub trait Real:
    Copy
    + Debug
    + Default
    + PartialEq
    + PartialOrd
    + Send
    + Sync
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + Sum
{
    const ZERO: Self;
    const ONE: Self;
    /// Whether this is `f32` (whose product tiles are twice as many lanes wide).
    const SINGLE: bool;
    /// `v` rounded to this type.
    fn of(v: f64) -> Self;
    /// The value as an `f64` (exact).
    fn wide(self) -> f64;
    /// `self·a + b` with one rounding.
    fn mul_add(self, a: Self, b: Self) -> Self;
    /// eˣ, branch-free so that loops over it vectorise (see the implementations).
    fn exp(self) -> Self;
    /// This thread's spare buffers of this type (`super::buffers::recycle`).
    fn spares() -> &'static LocalKey<RefCell<Vec<Vec<Self>>>>;
    /// Runs `pass` on parameters (or any `f64` values) in this type: `p` itself for `f64`;
    /// for `f32` a rounded copy, in one of the thread's spare buffers.
    fn with_params<R>(p: &[f64], pass: impl FnOnce(&[Self]) -> R) -> R;
    /// Runs `pass`, which adds gradients of this type into the slice it is given, and adds
    /// them into `grads`: in place for `f64`; for `f32` into zeros, then widened and added.
    fn add_gradients<R>(grads: &mut [f64], pass: impl FnOnce(&mut [Self]) -> R) -> R;
}

thread_local! {
    /// Big buffers of this thread's finished passes, for its next passes. A pass over a
    /// batch needs megabytes; the C allocator hands blocks that size back to the system on
    /// free, and taking them again costs a page fault per 4 KiB (measured: about 5 000 per
    /// forward and backward of 32 samples, a third of its time). Per thread and per type,
    /// so no locks.
    static SPARE_F64: RefCell<Vec<Vec<f64>>> = const { RefCell::new(Vec::new()) };
    static SPARE_F32: RefCell<Vec<Vec<f32>>> = const { RefCell::new(Vec::new()) };
    /// The thread's `f32` gradient buffer, all zeros between uses ([`Real::add_gradients`]
    /// zeroes what it widens, so no use pays for a pass to clear it).
    static ZEROS_F32: Cell<Vec<f32>> = const { Cell::new(Vec::new()) };
}

const LN2_HI: f64 = 0.693_147_180_369_123_8;
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;

impl Real for f64 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    const SINGLE: bool = false;

    #[inline(always)]
    fn of(v: f64) -> Self {
        v
    }

    #[inline(always)]
    fn wide(self) -> f64 {
        self
    }

    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        f64::mul_add(self, a, b)
    }

    /// eˣ to about 1 ulp, branch-free so that loops over it vectorise: x = n·ln 2 + r with
    /// |r| ≤ ln 2 / 2 (n by the 1.5·2⁵² rounding trick), e^r by its Taylor series to r¹³
    /// (remainder < 4e−18), 2ⁿ by building the exponent bits. x is clamped to [−708, 709],
    /// where 2ⁿ is a normal number (e^−708 ≈ 3e−308, e^709 ≈ 8e307); NaN stays NaN.
    #[inline(always)]
    fn exp(self) -> Self {
        let x = self;
        const SHIFT: f64 = 6_755_399_441_055_744.0;
        // 1/13!, 1/12!, …, 1/2!, 1, 1.
        const TAYLOR: [f64; 14] = [
            1.0 / 6_227_020_800.0,
            1.0 / 479_001_600.0,
            1.0 / 39_916_800.0,
            1.0 / 3_628_800.0,
            1.0 / 362_880.0,
            1.0 / 40_320.0,
            1.0 / 5_040.0,
            1.0 / 720.0,
            1.0 / 120.0,
            1.0 / 24.0,
            1.0 / 6.0,
            0.5,
            1.0,
            1.0,
        ];
        let x = x.clamp(-708.0, 709.0);
        let shifted = x.mul_add(std::f64::consts::LOG2_E, SHIFT);
        let n = shifted - SHIFT;
        let r = n.mul_add(-LN2_LO, n.mul_add(-LN2_HI, x));
        let mut p = TAYLOR[0];
        for c in &TAYLOR[1..] {
            p = p.mul_add(r, *c);
        }
        // The low bits of `shifted` hold n; n + 1023 fills the 11 exponent bits.
        p * f64::from_bits(shifted.to_bits().wrapping_add(1023) << 52)
    }

    fn spares() -> &'static LocalKey<RefCell<Vec<Vec<Self>>>> {
        &SPARE_F64
    }

    fn with_params<R>(p: &[f64], pass: impl FnOnce(&[Self]) -> R) -> R {
        pass(p)
    }

    fn add_gradients<R>(grads: &mut [f64], pass: impl FnOnce(&mut [Self]) -> R) -> R {
        pass(grads)
    }
}

const LN2_HI_F32: f32 = 0.693_145_75;
const LN2_LO_F32: f32 = 1.428_606_8e-6;

impl Real for f32 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    const SINGLE: bool = true;

    #[inline(always)]
    fn of(v: f64) -> Self {
        v as f32
    }

    #[inline(always)]
    fn wide(self) -> f64 {
        f64::from(self)
    }

    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        f32::mul_add(self, a, b)
    }

    /// eˣ to about 1 ulp of `f32`, as the `f64` version: x = n·ln 2 + r with |r| ≤ ln 2 / 2
    /// (n by the 1.5·2²³ rounding trick, ln 2 split so that n·ln2_hi is exact), e^r by its
    /// Taylor series to r⁷ (remainder < 6e−9), 2ⁿ by building the exponent bits. x is
    /// clamped to [−87, 88], where 2ⁿ is a normal number; NaN stays NaN.
    #[inline(always)]
    fn exp(self) -> Self {
        const SHIFT: f32 = 12_582_912.0;
        // 1/7!, 1/6!, …, 1/2!, 1, 1.
        const TAYLOR: [f32; 8] = [
            1.0 / 5_040.0,
            1.0 / 720.0,
            1.0 / 120.0,
            1.0 / 24.0,
            1.0 / 6.0,
            0.5,
            1.0,
            1.0,
        ];
        let x = self.clamp(-87.0, 88.0);
        let shifted = x.mul_add(std::f32::consts::LOG2_E, SHIFT);
        let n = shifted - SHIFT;
        let r = n.mul_add(-LN2_LO_F32, n.mul_add(-LN2_HI_F32, x));
        let mut p = TAYLOR[0];
        for c in &TAYLOR[1..] {
            p = p.mul_add(r, *c);
        }
        // The low bits of `shifted` hold n; n + 127 fills the 8 exponent bits.
        p * f32::from_bits(shifted.to_bits().wrapping_add(127) << 23)
    }

    fn spares() -> &'static LocalKey<RefCell<Vec<Vec<Self>>>> {
        &SPARE_F32
    }

    fn with_params<R>(p: &[f64], pass: impl FnOnce(&[Self]) -> R) -> R {
        let mut narrow = buffer(p.len());
        narrow.extend(p.iter().map(|&v| v as f32));
        let result = pass(&narrow);
        recycle(narrow);
        result
    }

    fn add_gradients<R>(grads: &mut [f64], pass: impl FnOnce(&mut [Self]) -> R) -> R {
        let mut narrow = ZEROS_F32.take();
        if narrow.len() != grads.len() {
            narrow = vec![0.0; grads.len()];
        }
        let result = pass(&mut narrow);
        for (g, n) in grads.iter_mut().zip(narrow.iter_mut()) {
            *g += f64::from(*n);
            *n = 0.0;
        }
        ZEROS_F32.set(narrow);
        result
    }
}
