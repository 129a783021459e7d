//! The Monaghan-Cleary-Gingold dissipation (II.43), the default: the artificial viscosity of
//! Monaghan & Gingold (1983) with the constant set for a Newtonian fluid (Cleary 1998;
//! Monaghan 2005, Rep. Prog. Phys. 68, 1703),
//! `Q_i^V = -2 (n+2) mu sum_j F(r_ij) (u_ij . e_ij) e_ij V_i V_j` (N), `e_ij = r_ij / |r_ij|`,
//! `Phi_D = (n+2) mu sum_i sum_j F(r_ij) (u_ij . e_ij)^2 V_i V_j` (W).
//!
//! Pair forces are central and vanish for rigid motion, so linear and angular momentum are
//! conserved to round-off. Its continuum limit (II.39-II.42) is the Navier-Stokes viscous
//! term with `lambda = mu`, i.e. bulk viscosity `kappa = mu (1 + 2/n)`.

use super::DissipationModel;
use crate::dim::Vector;
use crate::simd::Lanes;
use crate::systems::dissipation::Viscosity;
use bevy_ecs::prelude::*;

/// The MCG model with shear viscosity `mu` (Pa s):
/// `Q_ij / (F V_i V_j) = -2 (n+2) mu (u_ij . r_ij) r_ij / r_ij^2`.
#[derive(Resource, Copy, Clone, Debug, PartialEq)]
pub struct MonaghanClearyGingold {
    /// Shear viscosity `mu` (Pa s).
    pub mu: f64,
}

impl MonaghanClearyGingold {
    /// With shear viscosity `mu` (Pa s).
    pub fn new(mu: f64) -> Self {
        Self { mu }
    }
}

impl DissipationModel for MonaghanClearyGingold {
    fn name(&self) -> &'static str {
        "mcg"
    }
    fn viscosity(&self) -> Viscosity {
        Viscosity {
            mu: self.mu,
            lambda: self.mu,
        }
    }
    #[inline(always)]
    fn pair<V: Vector>(&self, uij: V, rij: V, r2: f64) -> V {
        // Loop-invariant: hoisted out of the pair loop.
        let coefficient = 2.0 * (V::DIM as f64 + 2.0) * self.mu;
        rij * (-coefficient * uij.dot(rij) / r2)
    }
    #[inline(always)]
    fn pair4<V: Vector, L: Lanes>(&self, uij: [L; 3], rij: [L; 3], r2: L) -> [L; 3] {
        // `pair`'s operations lane by lane: the dot product left to right, then the scale.
        let coefficient = 2.0 * (V::DIM as f64 + 2.0) * self.mu;
        let mut dot = uij[0] * rij[0];
        for k in 1..V::DIM {
            dot = dot + uij[k] * rij[k];
        }
        let c = L::splat(-coefficient) * dot / r2;
        [rij[0] * c, rij[1] * c, rij[2] * c]
    }
}
