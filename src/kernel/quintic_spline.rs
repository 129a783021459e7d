use super::{Kernel, KernelKind};
use std::f64::consts::PI;

/// Quintic B-spline M6: `w(q) = (3-q)^5 - 6 (2-q)^5 + 15 (1-q)^5`, each term only where its
/// base is positive, support `3h`; `sigma_2 = 7 / (478 pi)`, `sigma_3 = 1 / (120 pi)`
/// (Morris, Fox & Zhu 1997). For `q < 1`, `f(q) = 120 - 120 q^2 + 50 q^3` (expanded, to avoid
/// the cancellation of the three terms near `q = 0`).
#[derive(Copy, Clone, Debug, Default)]
pub struct QuinticSpline;

#[inline(always)]
fn p4(t: f64) -> f64 {
    let t2 = t * t;
    t2 * t2
}

impl Kernel for QuinticSpline {
    const KIND: KernelKind = KernelKind::QuinticSpline;
    const SUPPORT: f64 = 3.0;
    fn sigma(n: usize) -> f64 {
        super::by_dimension(n, 7.0 / (478.0 * PI), 1.0 / (120.0 * PI))
    }
    #[inline(always)]
    fn w(q: f64) -> f64 {
        let a = 3.0 - q;
        let b = 2.0 - q;
        let c = 1.0 - q;
        if q < 1.0 {
            a * p4(a) - 6.0 * b * p4(b) + 15.0 * c * p4(c)
        } else if q < 2.0 {
            a * p4(a) - 6.0 * b * p4(b)
        } else if q < 3.0 {
            a * p4(a)
        } else {
            0.0
        }
    }
    #[inline(always)]
    fn f(q: f64) -> f64 {
        if q < 1.0 {
            120.0 - 120.0 * q * q + 50.0 * q * q * q
        } else if q < 2.0 {
            (5.0 * p4(3.0 - q) - 30.0 * p4(2.0 - q)) / q
        } else if q < 3.0 {
            5.0 * p4(3.0 - q) / q
        } else {
            0.0
        }
    }
}
