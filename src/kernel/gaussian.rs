use super::{Kernel, KernelKind};
use std::f64::consts::PI;

/// `e^-9`, the Gaussian's value at the cut-off `q = 3`.
const E9: f64 = 1.234_098_040_866_795_5e-4;
/// `erf(3)`.
const ERF3: f64 = 0.999_977_909_503_001_4;

/// The paper's Gaussian (II.15 example), `W = exp(-q^2) / (pi^(n/2) h^n)`,
/// `F = 2 exp(-q^2) / (pi^(n/2) h^(n+2))`, truncated at `q = 3`.
///
/// A plain cut leaves `W` and `F` discontinuous at `3h` by `e^-9` of their peak: the
/// normalisation is then off by ~1e-4, and the jump of `F` makes the lattice sum of II.49 stall
/// near 1e-4 instead of converging with `h/dx`. So the truncation subtracts the quadratic
/// `e^-9 (10 - q^2)`, which makes `W` and `F` both vanish at the cut-off, and renormalises:
/// `w(q) = exp(-q^2) - e^-9 (10 - q^2)`, `f(q) = 2 (exp(-q^2) - e^-9)`,
/// `sigma_2 = 1 / (pi (1 - 50.5 e^-9))`, `sigma_3 = 1 / (pi^(3/2) erf(3) - 171.6 pi e^-9)`.
#[derive(Copy, Clone, Debug, Default)]
pub struct Gaussian;

impl Kernel for Gaussian {
    const KIND: KernelKind = KernelKind::Gaussian;
    const SUPPORT: f64 = 3.0;
    fn sigma(n: usize) -> f64 {
        super::by_dimension(
            n,
            1.0 / (PI * (1.0 - 50.5 * E9)),
            1.0 / (PI.powf(1.5) * ERF3 - 171.6 * PI * E9),
        )
    }
    #[inline(always)]
    fn w(q: f64) -> f64 {
        if q < 3.0 {
            (-q * q).exp() - E9 * (10.0 - q * q)
        } else {
            0.0
        }
    }
    #[inline(always)]
    fn f(q: f64) -> f64 {
        if q < 3.0 {
            2.0 * ((-q * q).exp() - E9)
        } else {
            0.0
        }
    }
}
