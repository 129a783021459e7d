use super::{Kernel, KernelKind};
use crate::simd::Lanes;
use std::f64::consts::PI;

/// Cubic B-spline M4: `w(q) = 1 - 3q^2/2 + 3q^3/4` for `q < 1`, `(2 - q)^3 / 4` for `q < 2`;
/// `f(q) = 3 - 9q/4` and `3 (2 - q)^2 / (4q)`. `sigma_2 = 10 / (7 pi)`, `sigma_3 = 1 / pi`.
#[derive(Copy, Clone, Debug, Default)]
pub struct CubicSpline;

impl Kernel for CubicSpline {
    const KIND: KernelKind = KernelKind::CubicSpline;
    const SUPPORT: f64 = 2.0;
    fn sigma(n: usize) -> f64 {
        super::by_dimension(n, 10.0 / (7.0 * PI), 1.0 / PI)
    }
    #[inline(always)]
    fn w(q: f64) -> f64 {
        if q < 1.0 {
            1.0 - 1.5 * q * q + 0.75 * q * q * q
        } else if q < 2.0 {
            let t = 2.0 - q;
            0.25 * t * t * t
        } else {
            0.0
        }
    }
    #[inline(always)]
    fn f(q: f64) -> f64 {
        if q < 1.0 {
            3.0 - 2.25 * q
        } else if q < 2.0 {
            let t = 2.0 - q;
            0.75 * t * t / q
        } else {
            0.0
        }
    }
    #[inline(always)]
    fn w4<L: Lanes>(q: L) -> L {
        // Both pieces in every lane, then the one `w` takes (`1 - 1.5 q q + 0.75 q q q`
        // evaluated in `w`'s order).
        let inner = L::splat(1.0) - L::splat(1.5) * q * q + L::splat(0.75) * q * q * q;
        let t = L::splat(2.0) - q;
        let outer = L::splat(0.25) * t * t * t;
        let w = q.lt_select(L::splat(2.0), outer, L::splat(0.0));
        q.lt_select(L::splat(1.0), inner, w)
    }
    #[inline(always)]
    fn f4<L: Lanes>(q: L) -> L {
        let inner = L::splat(3.0) - L::splat(2.25) * q;
        let t = L::splat(2.0) - q;
        // `/ q` is inf at q = 0, a lane that takes `inner`.
        let outer = L::splat(0.75) * t * t / q;
        let f = q.lt_select(L::splat(2.0), outer, L::splat(0.0));
        q.lt_select(L::splat(1.0), inner, f)
    }
}
