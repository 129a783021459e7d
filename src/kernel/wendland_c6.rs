use super::{Kernel, KernelKind};
use crate::simd::Lanes;
use std::f64::consts::PI;

/// Wendland C6: `w(q) = (1 - q/2)^8 (4 q^3 + 25/4 q^2 + 4q + 1)` for `q < 2`, so
/// `f(q) = -w'(q)/q = 11/4 (1 - q/2)^7 (8 q^2 + 7q + 2)`. `sigma_2 = 39 / (14 pi)`,
/// `sigma_3 = 1365 / (512 pi)` (Wendland 1995; Dehnen & Aly 2012, Table 1, with support `2h`).
/// The smoothest of the three Wendland kernels, meant for the largest `h/dx`.
#[derive(Copy, Clone, Debug, Default)]
pub struct WendlandC6;

#[inline(always)]
fn t7(q: f64) -> f64 {
    let t = 1.0 - 0.5 * q;
    let t2 = t * t;
    let t4 = t2 * t2;
    t4 * t2 * t
}

impl Kernel for WendlandC6 {
    const KIND: KernelKind = KernelKind::WendlandC6;
    const SUPPORT: f64 = 2.0;
    fn sigma(n: usize) -> f64 {
        super::by_dimension(n, 39.0 / (14.0 * PI), 1365.0 / (512.0 * PI))
    }
    #[inline(always)]
    fn w(q: f64) -> f64 {
        if q < 2.0 {
            let t = 1.0 - 0.5 * q;
            t7(q) * t * (((4.0 * q + 25.0 / 4.0) * q + 4.0) * q + 1.0)
        } else {
            0.0
        }
    }
    #[inline(always)]
    fn f(q: f64) -> f64 {
        if q < 2.0 {
            11.0 / 4.0 * t7(q) * ((8.0 * q + 7.0) * q + 2.0)
        } else {
            0.0
        }
    }
    #[inline(always)]
    fn w4<L: Lanes>(q: L) -> L {
        let t = L::splat(1.0) - L::splat(0.5) * q;
        let t2 = t * t;
        let t4 = t2 * t2;
        let p =
            ((L::splat(4.0) * q + L::splat(25.0 / 4.0)) * q + L::splat(4.0)) * q + L::splat(1.0);
        let w = t4 * t2 * t * t * p;
        q.lt_select(L::splat(2.0), w, L::splat(0.0))
    }
    #[inline(always)]
    fn f4<L: Lanes>(q: L) -> L {
        let t = L::splat(1.0) - L::splat(0.5) * q;
        let t2 = t * t;
        let t4 = t2 * t2;
        let p = (L::splat(8.0) * q + L::splat(7.0)) * q + L::splat(2.0);
        let f = L::splat(11.0 / 4.0) * (t4 * t2 * t) * p;
        q.lt_select(L::splat(2.0), f, L::splat(0.0))
    }
}
