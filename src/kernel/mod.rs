//! Smoothing kernels `W(r; h)` and `F(r; h) = -(1/r) dW/dr` (II.14).
//!
//! Every kernel is radial and normalised (II.15): `S_n int_0^R W(r) r^(n-1) dr = 1`, with
//! `S_n` the area of the unit sphere (`2 pi` in 2D, `4 pi` in 3D), and consequently
//! `int_0^R F(r) r^(n+1) dr = n / S_n` (the paper prints a minus sign there; it is a slip, the
//! positive sign is the one that yields the identity II.49, `int r' (x) r' F dV' = I`).
//!
//! A kernel is written as `W = sigma_n / h^n * w(q)`, `F = sigma_n / h^(n+2) * f(q)` with
//! `q = r / h`, `f(q) = -w'(q) / q`, and support radius `R = support * h`. The shape functions
//! are monomorphised into the pair loops through [`with_kernel!`](crate::with_kernel); the
//! runtime choice is the [`SmoothingKernel`] resource.

mod cubic_spline;
mod gaussian;
mod quintic_spline;
mod wendland_c2;
mod wendland_c4;
mod wendland_c6;

pub use cubic_spline::CubicSpline;
pub use gaussian::Gaussian;
pub use quintic_spline::QuinticSpline;
pub use wendland_c2::WendlandC2;
pub use wendland_c4::WendlandC4;
pub use wendland_c6::WendlandC6;

use crate::dim::{Dim, pow_n};
use crate::simd::Lanes;
use bevy_ecs::prelude::Resource;
use std::marker::PhantomData;

/// `sigma_2` for `n = 2`, `sigma_3` for `n = 3`: the normalisation of a kernel by dimension.
///
/// # Panics
/// For any other `n` (ecsph's dimensions are 2 and 3).
#[inline]
pub fn by_dimension(n: usize, sigma_2: f64, sigma_3: f64) -> f64 {
    match n {
        2 => sigma_2,
        3 => sigma_3,
        _ => unimplemented!("ecsph supports n = 2 and n = 3"),
    }
}

/// A radial SPH kernel, as dimensionless shape functions of `q = r / h`.
pub trait Kernel: Copy + Send + Sync + 'static {
    /// Which [`KernelKind`] this is.
    const KIND: KernelKind;
    /// Support radius in units of `h`: `W(r) = 0` for `r >= support * h`.
    const SUPPORT: f64;
    /// Normalisation constant `sigma_n` for `n = 2, 3` (II.15).
    fn sigma(n: usize) -> f64;
    /// Shape `w(q)`, `q >= 0`.
    fn w(q: f64) -> f64;
    /// `f(q) = -w'(q) / q >= 0`, finite at `q = 0`.
    fn f(q: f64) -> f64;
    /// `w` of two arguments, each lane equal to `w` bit for bit; a kernel overrides it with
    /// branch-free lanes so that the two share vector instructions (where the scalar form
    /// already inlines to the same instructions per lane, this default serves).
    #[inline(always)]
    fn w2(q: [f64; 2]) -> [f64; 2] {
        [Self::w(q[0]), Self::w(q[1])]
    }
    /// `f` of two arguments, as [`w2`](Self::w2).
    #[inline(always)]
    fn f2(q: [f64; 2]) -> [f64; 2] {
        [Self::f(q[0]), Self::f(q[1])]
    }
    /// `w` of four lanes, each equal to `w` bit for bit (zero from `q >= support` on); a
    /// kernel overrides it with branch-free lanes for the vector unit.
    #[inline(always)]
    fn w4<L: Lanes>(q: L) -> L {
        L::from_array(crate::simd::map4(q.to_array(), Self::w))
    }
    /// `f` of four lanes, as [`w4`](Self::w4).
    #[inline(always)]
    fn f4<L: Lanes>(q: L) -> L {
        L::from_array(crate::simd::map4(q.to_array(), Self::f))
    }
}

/// The kernels ecsph provides.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq, Hash)]
pub enum KernelKind {
    /// Wendland C2 (Wendland 1995; Dehnen & Aly 2012), support `2h`. The default: positive
    /// Fourier transform, so no pairing instability at large `h/dx`.
    #[default]
    WendlandC2,
    /// Cubic B-spline M4 (Monaghan & Lattanzio 1985), support `2h`.
    CubicSpline,
    /// Quintic B-spline M6 (Morris, Fox & Zhu 1997), support `3h`.
    QuinticSpline,
    /// The paper's Gaussian `exp(-q^2) / (pi^(n/2) h^n)`, truncated smoothly at `3h`.
    Gaussian,
    /// Wendland C4 (Wendland 1995; Dehnen & Aly 2012), support `2h`: smoother than C2, for
    /// `h/dx` of 2 and more.
    WendlandC4,
    /// Wendland C6 (Wendland 1995; Dehnen & Aly 2012), support `2h`: the smoothest, for the
    /// largest `h/dx`.
    WendlandC6,
}

impl KernelKind {
    /// Every kernel, for sweeps and property tests.
    pub const ALL: [KernelKind; 6] = [
        KernelKind::WendlandC2,
        KernelKind::CubicSpline,
        KernelKind::QuinticSpline,
        KernelKind::Gaussian,
        KernelKind::WendlandC4,
        KernelKind::WendlandC6,
    ];

    /// Support radius in units of `h`.
    pub fn support(self) -> f64 {
        crate::with_kernel!(self, K => K::SUPPORT)
    }

    /// Lower-case name used in metadata and command lines.
    pub fn name(self) -> &'static str {
        match self {
            KernelKind::WendlandC2 => "wendland_c2",
            KernelKind::CubicSpline => "cubic_spline",
            KernelKind::QuinticSpline => "quintic_spline",
            KernelKind::Gaussian => "gaussian",
            KernelKind::WendlandC4 => "wendland_c4",
            KernelKind::WendlandC6 => "wendland_c6",
        }
    }

    /// Parses [`KernelKind::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }
}

impl std::fmt::Display for KernelKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Runs `$body` with the type alias `$K` bound to the kernel type of `$kind`, so that the
/// body's loops are monomorphised per kernel: one branch per call instead of one per pair.
#[macro_export]
macro_rules! with_kernel {
    ($kind:expr, $K:ident => $body:expr) => {
        match $kind {
            $crate::kernel::KernelKind::WendlandC2 => {
                type $K = $crate::kernel::WendlandC2;
                $body
            }
            $crate::kernel::KernelKind::CubicSpline => {
                type $K = $crate::kernel::CubicSpline;
                $body
            }
            $crate::kernel::KernelKind::QuinticSpline => {
                type $K = $crate::kernel::QuinticSpline;
                $body
            }
            $crate::kernel::KernelKind::Gaussian => {
                type $K = $crate::kernel::Gaussian;
                $body
            }
            $crate::kernel::KernelKind::WendlandC4 => {
                type $K = $crate::kernel::WendlandC4;
                $body
            }
            $crate::kernel::KernelKind::WendlandC6 => {
                type $K = $crate::kernel::WendlandC6;
                $body
            }
        }
    };
}

/// The scene's kernel and smoothing length `h` (m), one for all particles.
#[derive(Resource, Copy, Clone, Debug, PartialEq)]
pub struct SmoothingKernel {
    /// Which kernel.
    pub kind: KernelKind,
    /// Smoothing length `h` (m).
    pub h: f64,
}

impl SmoothingKernel {
    /// Kernel `kind` with smoothing length `h` (m).
    pub fn new(kind: KernelKind, h: f64) -> Self {
        Self { kind, h }
    }

    /// Support radius `R = support * h` (m).
    pub fn radius(&self) -> f64 {
        self.kind.support() * self.h
    }

    /// `W(r; h)` (m^-n), dispatching on the kind (for tests and set-up, not pair loops).
    pub fn w<D: Dim>(&self, r: f64) -> f64 {
        crate::with_kernel!(self.kind, K => KernelEval::<D, K>::new(self.h).w(r))
    }

    /// `F(r; h) = -(1/r) dW/dr` (m^-(n+2)), dispatching on the kind.
    pub fn f<D: Dim>(&self, r: f64) -> f64 {
        crate::with_kernel!(self.kind, K => KernelEval::<D, K>::new(self.h).f(r))
    }
}

impl Default for SmoothingKernel {
    fn default() -> Self {
        Self::new(KernelKind::WendlandC2, 1.0)
    }
}

/// A kernel of type `K` in dimension `D` with its constants folded for one `h`: what the
/// pair loops call.
#[derive(Copy, Clone, Debug)]
pub struct KernelEval<D: Dim, K: Kernel> {
    inv_h: f64,
    alpha_w: f64,
    alpha_f: f64,
    radius_sq: f64,
    _m: PhantomData<(D, K)>,
}

impl<D: Dim, K: Kernel> KernelEval<D, K> {
    /// Folds the constants for smoothing length `h` (m).
    pub fn new(h: f64) -> Self {
        let sigma = K::sigma(D::N);
        let hn = pow_n::<D>(h);
        Self {
            inv_h: 1.0 / h,
            alpha_w: sigma / hn,
            alpha_f: sigma / (hn * h * h),
            radius_sq: (K::SUPPORT * h) * (K::SUPPORT * h),
            _m: PhantomData,
        }
    }

    /// Square of the support radius (m^2).
    #[inline(always)]
    pub fn radius_sq(&self) -> f64 {
        self.radius_sq
    }

    /// `W(r; h)` (m^-n).
    #[inline(always)]
    pub fn w(&self, r: f64) -> f64 {
        self.alpha_w * K::w(r * self.inv_h)
    }

    /// `F(r; h) = -(1/r) dW/dr` (m^-(n+2)), so that `grad_i W_ij = -r_ij F(r_ij)` (II.14).
    #[inline(always)]
    pub fn f(&self, r: f64) -> f64 {
        self.alpha_f * K::f(r * self.inv_h)
    }

    /// `W` of two distances at once, each lane equal to [`w`](Self::w) bit for bit.
    #[inline(always)]
    pub fn w2(&self, r: [f64; 2]) -> [f64; 2] {
        let q = [r[0] * self.inv_h, r[1] * self.inv_h];
        let w = K::w2(q);
        [self.alpha_w * w[0], self.alpha_w * w[1]]
    }

    /// `F` of two distances at once, each lane equal to [`f`](Self::f) bit for bit.
    #[inline(always)]
    pub fn f2(&self, r: [f64; 2]) -> [f64; 2] {
        let q = [r[0] * self.inv_h, r[1] * self.inv_h];
        let f = K::f2(q);
        [self.alpha_f * f[0], self.alpha_f * f[1]]
    }

    /// `W` of four distances in lanes, each lane equal to [`w`](Self::w) bit for bit.
    #[inline(always)]
    pub fn w4<L: Lanes>(&self, r: L) -> L {
        L::splat(self.alpha_w) * K::w4(r * L::splat(self.inv_h))
    }

    /// `F` of four distances in lanes, each lane equal to [`f`](Self::f) bit for bit.
    #[inline(always)]
    pub fn f4<L: Lanes>(&self, r: L) -> L {
        L::splat(self.alpha_f) * K::f4(r * L::splat(self.inv_h))
    }

    /// `W(0; h)`, the self term of the density sum (II.13).
    #[inline(always)]
    pub fn w0(&self) -> f64 {
        self.alpha_w * K::w(0.0)
    }
}

#[cfg(test)]
mod tests;
