//! Density diffusion with the renormalised density gradient of Antuono, Colagrossi, Marrone &
//! Molteni (2010), Comput. Phys. Commun. 181, 532 (the delta-SPH scheme; also Antuono et al.
//! 2012, Comput. Phys. Commun. 183, 2570), on top of the continuity form of
//! [`molteni_colagrossi2009`](super::molteni_colagrossi2009):
//!
//! `D_i = delta h c0 sum_j psi_ij . grad_i W_ij V_j` (kg/(m^n s)), with
//! `psi_ij = 2 (rho_j - rho_i) r_ji / |r_ji|^2 - (<grad rho>_i^L + <grad rho>_j^L)`,
//! `<grad rho>_i^L = sum_j (rho_j - rho_i) L_i grad_i W_ij V_j`,
//! `L_i = [sum_j r_ji (x) grad_i W_ij V_j]^-1`.
//!
//! With `grad_i W_ij = F_ij r_ji` this is `2 delta h c0 sum_j [rho_j - rho_i + (g_i + g_j) . r_ij / 2] F_ij V_j`:
//! Molteni & Colagrossi's term less the part a linear density field gives. For a linear
//! field (the hydrostatic state, `rho = rho0 (1 + g (H - y) / c0^2)`) every pair's `psi_ij`
//! vanishes, wherever the kernel support is cut (a free surface, a wall) as in the bulk, so
//! the diffusion no longer drives the hydrostatic density away from equilibrium, which
//! Molteni & Colagrossi's term does near the surface. Fluid pairs only; where `L_i` is
//! singular (a particle with fewer than `n` neighbours in independent directions) its
//! gradient is taken as zero, which is Molteni & Colagrossi's term for that particle.

use super::molteni_colagrossi2009::ContinuityDensity;
use crate::dim::{Dim, Vector};
use crate::error::SphResult;
use crate::kernel::{Kernel, KernelEval};
use crate::neighbours::NeighbourList;
use crate::output::RunMetadata;
use crate::plugin::{Family, PairLists, Scene, SphPlugin};
use crate::simulation::Simulation;
use crate::systems::density::DensityForm;
use bevy_ecs::prelude::*;
use glam::{DMat3, DVec3};

/// The continuity form with Antuono et al.'s (2010) renormalised density diffusion: the
/// systems of [`ContinuityDensity`] with [`RenormalisedDiffusion`] present.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Antuono2010 {
    /// Diffusion coefficient `delta` (dimensionless; 0.1 is usual).
    pub delta: f64,
}

/// Marker resource: the continuity systems add the renormalised-gradient correction of
/// Antuono et al. (2010) to the density diffusion.
#[derive(Resource, Copy, Clone, Debug, Default, PartialEq)]
pub struct RenormalisedDiffusion;

impl<D: Dim> SphPlugin<D> for Antuono2010 {
    fn name(&self) -> &'static str {
        "continuity_density_antuono2010"
    }
    fn pair_lists(&self, _scene: &Scene<'_, D>) -> PairLists {
        PairLists::FULL.because("the renormalised gradient has a full-list pass")
    }
    fn family(&self) -> Option<Family> {
        Some(Family::of::<crate::systems::density::DensityFamily>())
    }
    fn validate(&self, scene: &Scene<'_, D>) -> SphResult<()> {
        <ContinuityDensity as SphPlugin<D>>::validate(
            &ContinuityDensity { delta: self.delta },
            scene,
        )
    }
    fn describe(&self, m: &mut RunMetadata) {
        m.set(
            "density",
            format!(
                "{}, renormalised gradient (Antuono et al. 2010)",
                DensityForm::Continuity { delta: self.delta }.name()
            ),
        );
    }
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        sim.world_mut().insert_resource(RenormalisedDiffusion);
        <ContinuityDensity as SphPlugin<D>>::build(&ContinuityDensity { delta: self.delta }, sim)
    }
}

/// `<grad rho>_i^L` (kg/m^(n+1)) of every fluid particle, from `state[j] = (u_j, rho_j, V_j)`
/// (walls: `V_j = 0`, so they do not take part).
pub fn renormalised_gradients<D: Dim, K: Kernel>(
    list: &NeighbourList<D>,
    h: f64,
    state: &[(D::Vector, f64, f64)],
    out: &mut Vec<D::Vector>,
) {
    let kern = KernelEval::<D, K>::new(h);
    list.par_compute(out, |i| {
        if list.is_wall(i) {
            return D::Vector::ZERO;
        }
        let (_, rhoi, _) = state[i];
        let mut m = DMat3::ZERO;
        let mut b = DVec3::ZERO;
        list.for_each_neighbour(i, |j, rij| {
            let (_, rhoj, vj) = state[j];
            if list.is_wall(j) {
                return;
            }
            // grad_i W_ij = F r_ji; r_ji (x) grad_i W_ij V_j = F V_j r_ij (x) r_ij.
            let r = rij.to_3d();
            let w = kern.f(rij.length()) * vj;
            m += DMat3::from_cols(r * (r.x * w), r * (r.y * w), r * (r.z * w));
            b -= r * ((rhoj - rhoi) * w);
        });
        if D::N == 2 {
            m.z_axis.z = 1.0;
        }
        // A particle without support in every direction keeps the plain term.
        let det = m.determinant();
        let scale = m.x_axis.x + m.y_axis.y + if D::N == 3 { m.z_axis.z } else { 0.0 };
        if !(det.abs() > 1e-6 * scale.powi(D::N as i32)) {
            return D::Vector::ZERO;
        }
        let g = m.inverse() * b;
        D::Vector::from_slice(&g.to_array()[..D::N])
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::Clock;
    use crate::components::{Density, HalfStep, Position};
    use crate::dim::D2;
    use crate::neighbours::find_neighbours;
    use crate::systems::density::molteni_colagrossi2009::continuity_predict;
    use crate::testing::LatticeWorld;
    use bevy_ecs::system::RunSystemOnce;
    use glam::DVec2;

    /// The diffusion's change of density over one step, at rest, on an open, slightly
    /// disordered block whose density is linear in `y` (the hydrostatic state):
    /// `(max over the block, max over the interior)` of `|d rho|` over the density range.
    fn diffusion_of_linear_field(renormalised: bool) -> (f64, f64) {
        let mut world = LatticeWorld::<D2>::new([16, 16], 0.1, 2.0)
            .perturbed(0.1, 11)
            .open()
            .build();
        world.insert_resource(DensityForm::Continuity { delta: 0.1 });
        if renormalised {
            world.insert_resource(RenormalisedDiffusion);
        }
        world.run_system_once(find_neighbours::<D2>).unwrap();
        world
            .run_system_once(crate::systems::density::summation_density::<D2>)
            .unwrap();
        let slope = 10.0; // kg/m^3 per m
        for (r, mut rho, mut mid) in world
            .query::<(&Position<D2>, &mut Density, &mut HalfStep<D2>)>()
            .iter_mut(&mut world)
        {
            rho.0 = 1000.0 + slope * (1.6 - r.0.y);
            mid.velocity = DVec2::ZERO;
        }
        let before: Vec<(DVec2, f64)> = world
            .query::<(&Position<D2>, &Density)>()
            .iter(&world)
            .map(|(r, rho)| (r.0, rho.0))
            .collect();
        world.resource_mut::<Clock>().dt = 1e-3;
        world.resource_mut::<Clock>().ready = true;
        world.run_system_once(continuity_predict::<D2>).unwrap();
        let (mut all, mut interior): (f64, f64) = (0.0, 0.0);
        for ((r, rho0), rho) in before.iter().zip(world.query::<&Density>().iter(&world)) {
            let change = (rho.0 - rho0).abs() / (slope * 1.6);
            all = all.max(change);
            if r.min_element() > 0.45 && r.max_element() < 1.1 {
                interior = interior.max(change);
            }
        }
        (all, interior)
    }

    /// A linear density field is a fixed point of Antuono et al.'s diffusion everywhere, the
    /// block's edges (a cut support, like a free surface) included, to round-off; Molteni &
    /// Colagrossi's term changes it at the edges, and on a disordered arrangement inside.
    #[test]
    fn linear_density_is_kept() {
        let (mc_all, mc_interior) = diffusion_of_linear_field(false);
        let (an_all, an_interior) = diffusion_of_linear_field(true);
        eprintln!(
            "max |d rho| / range: Molteni-Colagrossi {mc_all:.3e} (interior {mc_interior:.3e}), Antuono {an_all:.3e} (interior {an_interior:.3e})"
        );
        assert!(mc_all > 1e-4, "{mc_all}");
        assert!(an_all < 1e-12, "{an_all}");
        // On the disordered block Molteni & Colagrossi's term moves the interior too, far
        // above the round-off that bounds Antuono's everywhere.
        assert!(mc_interior > 1e4 * 1e-12, "{mc_interior}");
    }
}
