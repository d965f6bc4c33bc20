//! The heavy loops of the passes compiled once per instruction set: the [`Kernels`] trait,
//! the `kernels!` macro that implements it, and its three implementations. The one `unsafe`
//! call of the recurrent engine is here.

#[cfg(target_arch = "x86_64")]
use crate::encoder::isa::{Avx2, Avx512};

use super::cells::{
    gru_gates, gru_gates_backward, gru_outputs, gru_outputs_backward, lstm_cells,
    lstm_cells_backward,
};
use super::products::{add_outer, gemm, Panels, Sequences, Strided};
use super::recurrence::{add_input_gradients, add_inputs};
use super::{Real, Trace};

// The heavy loops: the products and the element-wise cell arithmetic of one step of a whole
// batch. Each is compiled once per instruction set from an `#[inline(always)]` body
// ([`Kernels`]), so the vector width is the CPU's while the default target stays the
// build's; the passes that call them are plain code.

/// The heavy loops compiled for one instruction set ([`Avx512`], [`Avx2`], [`Portable`]);
/// each method is the body of the same name. The implementing types are the proofs of
/// [`crate::encoder::isa`]: a kernel runs on a value of its type, which only run-time
/// detection makes, so a vector kernel cannot run on a CPU without its instructions.
pub(super) trait Kernels: Copy {
    /// Columns NR of an `f64` product tile.
    const NR: usize;
    /// Columns of a product tile of `T`s: NR for `f64`, 2·NR for `f32` (the same registers).
    fn nr<T: Real>() -> usize {
        if T::SINGLE {
            2 * Self::NR
        } else {
            Self::NR
        }
    }
    fn gemm<T: Real>(self, c: &mut [T], at: [usize; 2], a: Strided<T>, rows: usize, p: &Panels<T>);
    fn add_outer<T: Real>(
        self,
        dm: &mut [T],
        at: [usize; 3],
        x: Sequences<T>,
        d: Sequences<T>,
        rows: [usize; 2],
    );
    fn add_inputs<T: Real>(self, tr: &mut Trace<T>, t: usize, wb: [&[T]; 2]);
    fn add_input_gradients<T: Real>(self, tr: &Trace<T>, das: &[T], grads: [&mut [T]; 2]);
    fn lstm_cells<T: Real>(self, tr: &mut Trace<T>, t: usize);
    fn lstm_cells_backward<T: Real>(
        self,
        tr: &Trace<T>,
        t: usize,
        d_h: &[T],
        state: [&mut [T]; 2],
        da: &mut [T],
    );
    fn gru_gates<T: Real>(self, tr: &mut Trace<T>, t: usize);
    fn gru_outputs<T: Real>(self, tr: &mut Trace<T>, t: usize);
    fn gru_outputs_backward<T: Real>(
        self,
        tr: &Trace<T>,
        t: usize,
        d_h: &[T],
        dh: [&mut [T]; 2],
        da: &mut [T],
    );
    fn gru_gates_backward<T: Real>(
        self,
        tr: &Trace<T>,
        t: usize,
        d_reset: &[T],
        d_prev: &mut [T],
        da: &mut [T],
    );
}

/// Implements [`Kernels`] for `$isa` with `f64` tiles `$nr` wide (`f32` tiles twice as
/// wide: the same registers): each method runs its body for the element type `T`,
/// compiled with the target features `$features` when given (then `$isa` must be a proof
/// of [`crate::encoder::isa`] that the CPU has them). A `tiled` body takes the tile width
/// as its second generic argument.
macro_rules! kernels {
    ($isa:ty, $nr:literal $(, $features:literal)?) => {
        impl Kernels for $isa {
            const NR: usize = $nr;
            kernels! {
                @methods [$($features)?] [$nr];
                tiled fn gemm(
                    c: &mut [T], at: [usize; 2], a: Strided<T>, rows: usize, p: &Panels<T>
                ) => gemm;
                tiled fn add_outer(
                    dm: &mut [T], at: [usize; 3], x: Sequences<T>, d: Sequences<T>, rows: [usize; 2]
                ) => add_outer;
                plain fn add_inputs(tr: &mut Trace<T>, t: usize, wb: [&[T]; 2]) => add_inputs;
                tiled fn add_input_gradients(tr: &Trace<T>, das: &[T], grads: [&mut [T]; 2])
                    => add_input_gradients;
                plain fn lstm_cells(tr: &mut Trace<T>, t: usize) => lstm_cells;
                plain fn lstm_cells_backward(
                    tr: &Trace<T>, t: usize, d_h: &[T], state: [&mut [T]; 2], da: &mut [T]
                ) => lstm_cells_backward;
                plain fn gru_gates(tr: &mut Trace<T>, t: usize) => gru_gates;
                plain fn gru_outputs(tr: &mut Trace<T>, t: usize) => gru_outputs;
                plain fn gru_outputs_backward(
                    tr: &Trace<T>, t: usize, d_h: &[T], dh: [&mut [T]; 2], da: &mut [T]
                ) => gru_outputs_backward;
                plain fn gru_gates_backward(
                    tr: &Trace<T>, t: usize, d_reset: &[T], d_prev: &mut [T], da: &mut [T]
                ) => gru_gates_backward;
            }
        }
    };
    (@methods [$features:literal] [$nr:literal];
        $($kind:ident fn $f:ident($($arg:ident: $ty:ty),*) => $body:ident;)*) => {
        $(
            fn $f<T: Real>(self, $($arg: $ty),*) {
                #[target_feature(enable = $features)]
                fn compiled<T: Real>($($arg: $ty),*) {
                    kernels!(@call $kind $body [$nr] ($($arg),*))
                }
                // SAFETY: `self` is a proof of `crate::encoder::isa` (`Avx512` or `Avx2`),
                // which only run-time detection of these features makes.
                unsafe { compiled($($arg),*) }
            }
        )*
    };
    (@methods [] [$nr:literal];
        $($kind:ident fn $f:ident($($arg:ident: $ty:ty),*) => $body:ident;)*) => {
        $(
            fn $f<T: Real>(self, $($arg: $ty),*) {
                kernels!(@call $kind $body [$nr] ($($arg),*))
            }
        )*
    };
    (@call tiled $body:ident [$nr:literal] ($($arg:ident),*)) => {
        if T::SINGLE {
            $body::<T, { 2 * $nr }>($($arg),*)
        } else {
            $body::<T, $nr>($($arg),*)
        }
    };
    (@call plain $body:ident [$nr:literal] ($($arg:ident),*)) => {
        $body::<T>($($arg),*)
    };
}

// The AVX-512 kernels, run on the proof `isa::Avx512`.
#[cfg(target_arch = "x86_64")]
kernels!(Avx512, 32, "avx512f,fma");

// The AVX2 kernels, run on the proof `isa::Avx2`.
#[cfg(target_arch = "x86_64")]
kernels!(Avx2, 8, "avx2,fma");

/// The build target's kernels, for any CPU.
#[derive(Clone, Copy, Debug)]
pub(super) struct Portable;
kernels!(Portable, 8);
