//! The spatial dimension as a type, so that 2D and 3D share one code path.
//!
//! Every component, kernel and system is generic over [`Dim`]; [`D2`] and [`D3`] pick the
//! vector type (`glam::DVec2` / `glam::DVec3`, SI metres when used for positions) and `n`,
//! the `n` of the paper's formulas (II.15, II.39, II.42, II.43).

use glam::{DVec2, DVec3};
use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// The vector operations the SPH systems need, implemented by `DVec2` and `DVec3`.
pub trait Vector:
    Copy
    + Clone
    + Debug
    + Default
    + PartialEq
    + Send
    + Sync
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Neg<Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign<f64>
{
    /// Number of components.
    const DIM: usize;
    /// The zero vector.
    const ZERO: Self;
    /// Dot product.
    fn dot(self, other: Self) -> f64;
    /// Squared Euclidean norm.
    fn length_squared(self) -> f64;
    /// Euclidean norm.
    fn length(self) -> f64 {
        self.length_squared().sqrt()
    }
    /// Component `k` (`k < n`).
    fn get(self, k: usize) -> f64;
    /// Sets component `k` (`k < n`).
    fn set(&mut self, k: usize, value: f64);
    /// Builds a vector from the first `n` entries of `c`.
    fn from_slice(c: &[f64]) -> Self;
    /// `self x other` as a 3D vector (2D vectors lie in the z = 0 plane), used for torque and
    /// angular momentum.
    fn cross3(self, other: Self) -> DVec3;
    /// Embeds the vector in 3D (z = 0 in 2D).
    fn to_3d(self) -> DVec3;
    /// Whether every component is finite.
    fn is_finite(self) -> bool;
    /// A vector with every component equal to `v`.
    fn splat(v: f64) -> Self;
}

/// The [`Vector`] methods that `DVec2` and `DVec3` implement alike (glam's own).
macro_rules! glam_vector {
    ($v:ident, $n:literal, [$($k:literal),*], cross3 |$a:ident, $b:ident| $cross:expr, to_3d |$c:ident| $to3:expr) => {
        impl Vector for $v {
            const DIM: usize = $n;
            const ZERO: Self = $v::ZERO;
            #[inline(always)]
            fn dot(self, other: Self) -> f64 {
                $v::dot(self, other)
            }
            #[inline(always)]
            fn length_squared(self) -> f64 {
                $v::length_squared(self)
            }
            #[inline(always)]
            fn get(self, k: usize) -> f64 {
                self[k]
            }
            #[inline(always)]
            fn set(&mut self, k: usize, value: f64) {
                self[k] = value;
            }
            fn from_slice(c: &[f64]) -> Self {
                $v::new($(c[$k]),*)
            }
            #[inline(always)]
            fn cross3(self, other: Self) -> DVec3 {
                let ($a, $b) = (self, other);
                $cross
            }
            fn to_3d(self) -> DVec3 {
                let $c = self;
                $to3
            }
            fn is_finite(self) -> bool {
                $v::is_finite(self)
            }
            fn splat(v: f64) -> Self {
                $v::splat(v)
            }
        }
    };
}

glam_vector!(
    DVec2,
    2,
    [0, 1],
    cross3 | a,
    b | DVec3::new(0.0, 0.0, a.perp_dot(b)),
    to_3d | a | a.extend(0.0)
);
glam_vector!(
    DVec3,
    3,
    [0, 1, 2],
    cross3 | a,
    b | a.cross(b),
    to_3d | a | a
);

/// A spatial dimension: the vector type and `n`.
pub trait Dim: Copy + Clone + Debug + Default + PartialEq + Send + Sync + 'static {
    /// `n`, the number of spatial dimensions.
    const N: usize;
    /// The vector type (`DVec2` or `DVec3`).
    type Vector: Vector;
    /// A short name for metadata and messages (`"2d"`, `"3d"`).
    const NAME: &'static str;
}

/// Two dimensions: `n = 2`, vectors are [`DVec2`].
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq, Hash)]
pub struct D2;

/// Three dimensions: `n = 3`, vectors are [`DVec3`].
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq, Hash)]
pub struct D3;

impl Dim for D2 {
    const N: usize = 2;
    type Vector = DVec2;
    const NAME: &'static str = "2d";
}

impl Dim for D3 {
    const N: usize = 3;
    type Vector = DVec3;
    const NAME: &'static str = "3d";
}

/// `h^n` for dimension `D`, without a `powi` in hot paths.
#[inline(always)]
pub fn pow_n<D: Dim>(x: f64) -> f64 {
    match D::N {
        2 => x * x,
        3 => x * x * x,
        _ => x.powi(D::N as i32),
    }
}
