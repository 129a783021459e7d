use super::{Kernel, KernelKind};
use crate::simd::Lanes;
use std::f64::consts::PI;

/// Wendland C4: `w(q) = (1 - q/2)^6 (35/12 q^2 + 3q + 1)` for `q < 2`, so
/// `f(q) = -w'(q)/q = 7/3 (1 - q/2)^5 (5q + 2)`. `sigma_2 = 9 / (4 pi)`,
/// `sigma_3 = 495 / (256 pi)` (Wendland 1995; Dehnen & Aly 2012, Table 1, with support `2h`).
/// Smoother than C2 (its Fourier transform is positive too), meant for larger `h/dx`.
#[derive(Copy, Clone, Debug, Default)]
pub struct WendlandC4;

impl Kernel for WendlandC4 {
    const KIND: KernelKind = KernelKind::WendlandC4;
    const SUPPORT: f64 = 2.0;
    fn sigma(n: usize) -> f64 {
        super::by_dimension(n, 9.0 / (4.0 * PI), 495.0 / (256.0 * PI))
    }
    #[inline(always)]
    fn w(q: f64) -> f64 {
        if q < 2.0 {
            let t = 1.0 - 0.5 * q;
            let t2 = t * t;
            t2 * t2 * t2 * ((35.0 / 12.0 * q + 3.0) * q + 1.0)
        } else {
            0.0
        }
    }
    #[inline(always)]
    fn f(q: f64) -> f64 {
        if q < 2.0 {
            let t = 1.0 - 0.5 * q;
            let t2 = t * t;
            7.0 / 3.0 * (t2 * t2 * t) * (5.0 * q + 2.0)
        } else {
            0.0
        }
    }
    #[inline(always)]
    fn w4<L: Lanes>(q: L) -> L {
        let t = L::splat(1.0) - L::splat(0.5) * q;
        let t2 = t * t;
        let w = t2 * t2 * t2 * ((L::splat(35.0 / 12.0) * q + L::splat(3.0)) * q + L::splat(1.0));
        q.lt_select(L::splat(2.0), w, L::splat(0.0))
    }
    #[inline(always)]
    fn f4<L: Lanes>(q: L) -> L {
        let t = L::splat(1.0) - L::splat(0.5) * q;
        let t2 = t * t;
        let f = L::splat(7.0 / 3.0) * (t2 * t2 * t) * (L::splat(5.0) * q + L::splat(2.0));
        q.lt_select(L::splat(2.0), f, L::splat(0.0))
    }
}
