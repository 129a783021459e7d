//! Density and volume by summation, the self term included:
//! `V_i = 1 / sum_j W_ij` (II.16, m^n) and `rho_i = m_i sum_j W_ij = m_i / V_i` (II.13, kg/m^n);
//! wall particles count in the sum like fluid particles.
//!
//! [`molteni_colagrossi2009`]: the continuity equation with density diffusion, for
//! free-surface scenes (opt-in, [`DensityForm::Continuity`](crate::systems::density::DensityForm)).
//! [`antuono2010`]: the same with the renormalised density gradient in the diffusion, which
//! keeps the hydrostatic state (delta-SPH).

pub mod antuono2010;
pub mod molteni_colagrossi2009;

use crate::components::{DenseIndex, Density, Fluid, Mass, Volume};
use crate::dim::Dim;
use crate::error::SphResult;
use crate::kernel::{Kernel, KernelEval, SmoothingKernel};
use crate::neighbours::{NeighbourList, Scatter};
use crate::output::RunMetadata;
use crate::plugin::{Family, SphPlugin};

use crate::schedule::SphSystems;
use crate::simd::{Lanes, ParticleLoop, ScatterLoop};
use crate::simulation::{RefreshAfter, Simulation};
use crate::with_kernel;
use bevy_ecs::prelude::*;

/// Summation density (II.13, II.16), the paper's form and the default:
/// [`summation_density`] in the Density set.
#[derive(Copy, Clone, Debug, Default)]
pub struct SummationDensity;

impl<D: Dim> SphPlugin<D> for SummationDensity {
    fn name(&self) -> &'static str {
        "summation_density"
    }
    fn family(&self) -> Option<Family> {
        Some(Family::of::<DensityFamily>())
    }
    fn describe(&self, m: &mut RunMetadata) {
        m.set("density", DensityForm::Summation.name());
    }
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        sim.world_mut().insert_resource(DensityForm::Summation);
        sim.add_system(SphSystems::Density, summation_density::<D>);
        // The density and the volumes of a restored state, from its positions.
        sim.on_refresh(
            RefreshAfter::FailedStep,
            SphSystems::Density,
            "summation density",
            |sim| sim.run_once(summation_density::<D>),
        );
        Ok(())
    }
}

/// `sum_j W_ij` over the neighbour list, the self term `W(0)` included (m^-n): the self term
/// plus the neighbours summed four lanes at a time ([`crate::simd`]).
pub fn kernel_sums<D: Dim, K: Kernel>(list: &NeighbourList<D>, h: f64, out: &mut Vec<f64>) {
    list.par_compute_lanes(
        out,
        &KernelSums::<D, K> {
            list,
            kern: KernelEval::new(h),
        },
    );
}

/// The pass of [`kernel_sums`] (a full list) and [`half_kernel_sums`] (a half list).
struct KernelSums<'a, D: Dim, K: Kernel> {
    list: &'a NeighbourList<D>,
    kern: KernelEval<D, K>,
}

impl<D: Dim, K: Kernel> ParticleLoop for KernelSums<'_, D, K> {
    type Out = f64;
    #[inline(always)]
    fn particle<L: Lanes>(&self, i: usize) -> f64 {
        let kern = self.kern;
        let mut sum = L::splat(0.0);
        self.list
            .for_each_neighbour_x4(i, kern.radius_sq(), &mut sum, |sum, _, _, r2: L| {
                *sum = *sum + kern.w4(r2.sqrt());
            });
        kern.w0() + sum.sum()
    }
}

/// [`kernel_sums`] over a half list ([`NeighbourList::rebuild_half`]): each pair's `W_ij`
/// computed once and added to both particles ([`NeighbourList::par_scatter_lanes`]). The
/// same sums to round-off (another summation order), the same bits for any thread count.
pub fn half_kernel_sums<D: Dim, K: Kernel>(list: &NeighbourList<D>, h: f64, out: &mut Vec<f64>) {
    list.par_scatter_lanes(
        out,
        &KernelSums::<D, K> {
            list,
            kern: KernelEval::new(h),
        },
    );
}

impl<D: Dim, K: Kernel> ScatterLoop for KernelSums<'_, D, K> {
    type Out = f64;
    #[inline(always)]
    fn particle<L: Lanes>(&self, i: usize, out: &mut Scatter<'_, f64>) {
        let kern = self.kern;
        let mut sum = L::splat(0.0);
        self.list
            .for_each_neighbour_x4(i, kern.radius_sq(), &mut sum, |sum, j, _, r2: L| {
                let w = kern.w4(r2.sqrt());
                *sum = *sum + w;
                let w = w.to_array();
                // Padded lanes carry `j = i` and `W = 0`.
                for k in 0..4 {
                    if j[k] != i {
                        out.update(j[k], |o| *o += w[k]);
                    }
                }
            });
        out.update(i, |o| *o += kern.w0() + sum.sum());
    }
}

/// II.13 and II.16: writes [`Volume`] and [`Density`] of every fluid particle.
pub fn summation_density<D: Dim>(
    list: Res<NeighbourList<D>>,
    kernel: Res<SmoothingKernel>,
    mut particles: Query<(&DenseIndex, &Mass, &mut Volume, &mut Density), With<Fluid>>,
    mut sums: Local<Vec<f64>>,
) {
    if list.is_half() {
        with_kernel!(kernel.kind, K => half_kernel_sums::<D, K>(&list, kernel.h, &mut sums));
    } else {
        with_kernel!(kernel.kind, K => kernel_sums::<D, K>(&list, kernel.h, &mut sums));
    }
    let sums = &*sums;
    let one = |d: &DenseIndex, m: &Mass, v: &mut Volume, rho: &mut Density| {
        let s = sums[d.0 as usize];
        v.0 = 1.0 / s;
        rho.0 = m.0 * s;
    };
    crate::for_each_particle!(particles, |d, m, mut v, mut rho| one(d, m, v, rho));
}

/// How the density (and so the volume `V = m / rho`) of a fluid particle is obtained.
#[derive(Resource, Copy, Clone, Debug, Default, PartialEq)]
pub enum DensityForm {
    /// Summation (II.13, II.16), the paper's form: `rho_i = m_i sum_j W_ij`. Exact energy
    /// budget; at a free surface the missing neighbours lower `rho` (the kernel's truncated
    /// support), so a free surface feels a spurious tension.
    #[default]
    Summation,
    /// The continuity equation in the volume form consistent with II.19,
    /// `drho_i/dt = -m_i sum_j F(r_ij) u_ij . r_ij` (the time derivative of II.13), plus the
    /// density diffusion of Molteni & Colagrossi (2009),
    /// `2 delta h c0 sum_j (rho_j - rho_i) F(r_ij) V_j` (kg/(m^n s)), which damps the
    /// acoustic noise the continuity form lets grow. A free surface keeps `rho = rho0`.
    /// `delta = 0` gives the bare continuity equation, whose energy budget closes like the
    /// summation's up to the time-integration error.
    Continuity {
        /// Diffusion coefficient `delta` (dimensionless; 0.1 is usual).
        delta: f64,
    },
}

impl DensityForm {
    /// Name, for metadata.
    pub fn name(&self) -> String {
        match self {
            DensityForm::Summation => "summation (II.13)".into(),
            DensityForm::Continuity { delta } => {
                format!("continuity (time derivative of II.13), delta-SPH diffusion delta={delta}")
            }
        }
    }
}

/// The density-form family (a scene holds at most one plugin of it): the marker of
/// [`Family::of`](crate::plugin::Family::of).
pub enum DensityFamily {}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dim::{D2, D3};
    use crate::kernel::KernelKind;
    use crate::neighbours::find_neighbours;
    use crate::testing::{LatticeWorld, rel_err};
    use bevy_ecs::system::RunSystemOnce;

    fn max_density_error<D: Dim>(world: &mut World, rho0: f64) -> f64 {
        world.run_system_once(find_neighbours::<D>).unwrap();
        world.run_system_once(summation_density::<D>).unwrap();
        world
            .query::<&Density>()
            .iter(world)
            .map(|r| rel_err(r.0, rho0))
            .fold(0.0, f64::max)
    }

    /// On a periodic lattice with `m = rho0 dx^n`, `rho_i = rho0 dx^n sum_j W_ij` is a lattice
    /// quadrature of `int W = 1`: its error falls quickly with `h/dx` (Wendland C2: ~1% at
    /// 1.3, far below at 2), so the test checks the value and that it converges.
    #[test]
    fn lattice_gives_rest_density_to_kernel_accuracy() {
        let e13 = max_density_error::<D2>(
            &mut LatticeWorld::<D2>::new([20, 20], 0.05, 1.3).build(),
            1000.0,
        );
        let e20 = max_density_error::<D2>(
            &mut LatticeWorld::<D2>::new([20, 20], 0.05, 2.0).build(),
            1000.0,
        );
        eprintln!("max |rho/rho0 - 1|: h/dx 1.3 {e13:.3e}, 2.0 {e20:.3e}");
        assert!(e13 < 0.02, "h/dx = 1.3: {e13}");
        assert!(
            e20 < 0.25 * e13,
            "no convergence: {e13} at 1.3, {e20} at 2.0"
        );
        let e3 = max_density_error::<D3>(
            &mut LatticeWorld::<D3>::new([10, 10, 10], 0.1, 2.0).build(),
            1.0e3,
        );
        assert!(e3 < 5e-3, "3D h/dx = 2: {e3}");
        for kind in KernelKind::ALL {
            let e = max_density_error::<D2>(
                &mut LatticeWorld::<D2>::new([24, 24], 0.05, 2.0)
                    .kernel(kind)
                    .build(),
                1000.0,
            );
            assert!(e < 1e-2, "{kind}: {e}");
        }
    }

    #[test]
    fn volume_times_density_is_mass() {
        let mut world = LatticeWorld::<D2>::new([10, 10], 0.1, 1.5)
            .perturbed(0.3, 9)
            .build();
        world.run_system_once(find_neighbours::<D2>).unwrap();
        world.run_system_once(summation_density::<D2>).unwrap();
        for (m, v, rho) in world.query::<(&Mass, &Volume, &Density)>().iter(&world) {
            assert!(rel_err(v.0 * rho.0, m.0) < 1e-14);
        }
    }
}
