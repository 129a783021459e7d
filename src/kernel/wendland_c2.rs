use super::{Kernel, KernelKind};
use crate::simd::Lanes;
use std::f64::consts::PI;

/// Wendland C2: `w(q) = (1 - q/2)^4 (2q + 1)` for `q < 2`, so `f(q) = 5 (1 - q/2)^3`.
/// `sigma_2 = 7 / (4 pi)`, `sigma_3 = 21 / (16 pi)` (Dehnen & Aly 2012, with support `2h`).
#[derive(Copy, Clone, Debug, Default)]
pub struct WendlandC2;

impl Kernel for WendlandC2 {
    const KIND: KernelKind = KernelKind::WendlandC2;
    const SUPPORT: f64 = 2.0;
    fn sigma(n: usize) -> f64 {
        super::by_dimension(n, 7.0 / (4.0 * PI), 21.0 / (16.0 * PI))
    }
    #[inline(always)]
    fn w(q: f64) -> f64 {
        if q < 2.0 {
            let t = 1.0 - 0.5 * q;
            let t2 = t * t;
            t2 * t2 * (2.0 * q + 1.0)
        } else {
            0.0
        }
    }
    #[inline(always)]
    fn w2(q: [f64; 2]) -> [f64; 2] {
        // Branch-free, lane by lane the same operations as `w`.
        let t = [1.0 - 0.5 * q[0], 1.0 - 0.5 * q[1]];
        let t2 = [t[0] * t[0], t[1] * t[1]];
        let w = [
            t2[0] * t2[0] * (2.0 * q[0] + 1.0),
            t2[1] * t2[1] * (2.0 * q[1] + 1.0),
        ];
        [
            if q[0] < 2.0 { w[0] } else { 0.0 },
            if q[1] < 2.0 { w[1] } else { 0.0 },
        ]
    }
    #[inline(always)]
    fn f2(q: [f64; 2]) -> [f64; 2] {
        let t = [1.0 - 0.5 * q[0], 1.0 - 0.5 * q[1]];
        let f = [5.0 * t[0] * t[0] * t[0], 5.0 * t[1] * t[1] * t[1]];
        [
            if q[0] < 2.0 { f[0] } else { 0.0 },
            if q[1] < 2.0 { f[1] } else { 0.0 },
        ]
    }
    #[inline(always)]
    fn w4<L: Lanes>(q: L) -> L {
        let t = L::splat(1.0) - L::splat(0.5) * q;
        let t2 = t * t;
        let w = t2 * t2 * (L::splat(2.0) * q + L::splat(1.0));
        q.lt_select(L::splat(2.0), w, L::splat(0.0))
    }
    #[inline(always)]
    fn f4<L: Lanes>(q: L) -> L {
        let t = L::splat(1.0) - L::splat(0.5) * q;
        let f = L::splat(5.0) * t * t * t;
        q.lt_select(L::splat(2.0), f, L::splat(0.0))
    }
    #[inline(always)]
    fn f(q: f64) -> f64 {
        if q < 2.0 {
            let t = 1.0 - 0.5 * q;
            5.0 * t * t * t
        } else {
            0.0
        }
    }
}
