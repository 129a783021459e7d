//! Pressure force (II.19): `m_i du_i/dt = sum_j (p_j V_j^2 + p_i V_i^2) F(r_ij) r_ij` (N),
//! using `grad_i W_ij = -r_ij F(r_ij)` (II.14).
//!
//! Like every force system it adds to [`Force`], which [`clear_forces`] (of the core, first in
//! the Pressure set) zeroes each step: a scene may replace or drop the pressure force and
//! the accumulator still starts from zero.

pub mod bonet_lok1999;

pub use bonet_lok1999::{BonetLok1999, corrected_pressure_force};

use crate::components::{DenseIndex, Fluid, Force, Pressure, Volume, Wall};
use crate::dim::{Dim, Vector};
use crate::error::SphResult;
use crate::kernel::{Kernel, KernelEval, SmoothingKernel};
use crate::neighbours::NeighbourList;
use crate::plugin::{Family, PairLists, Scene, SphPlugin};
use crate::schedule::SphSystems;
use crate::simd::{Lanes, ParticleLoop, map4};
use crate::simulation::Simulation;
use crate::systems::gather;
use crate::with_kernel;
use bevy_ecs::prelude::*;

/// The pressure force of II.19: [`pressure_force`] in the Pressure set.
#[derive(Copy, Clone, Debug, Default)]
pub struct PressureForce;

impl<D: Dim> SphPlugin<D> for PressureForce {
    fn name(&self) -> &'static str {
        "pressure_force"
    }
    fn pair_lists(&self, scene: &Scene<'_, D>) -> PairLists {
        // II.19's half-list form is the fused pressure and dissipation pass, which a scene
        // has when it has a dissipation model (and does not ask for separate loops, which
        // refuse half lists themselves).
        let fused = scene
            .family::<crate::systems::dissipation::DissipationFamily>()
            .is_some();
        PairLists {
            half: fused,
            skin: true,
            why: "without a dissipation model to fuse with, II.19 has a full-list pass only",
        }
    }
    fn family(&self) -> Option<Family> {
        Some(Family::of::<PressureFamily>())
    }
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        sim.add_system(SphSystems::Pressure, pressure_force::<D>);
        Ok(())
    }
}

/// Opens the force accumulator of the step: sets every fluid particle's [`Force`] to zero.
pub fn clear_forces<D: Dim>(mut particles: Query<&mut Force<D>, With<Fluid>>) {
    crate::for_each_particle!(particles, |mut f| f.0 = D::Vector::ZERO);
}

/// Scratch of the pressure system.
#[derive(Default)]
pub struct PressureScratch<D: Dim> {
    pv2: Vec<f64>,
    force: Vec<D::Vector>,
}

/// The pair sum of II.19 for `pv2[i] = p_i V_i^2`, into `out` (N): four neighbours at a time
/// in lanes ([`crate::simd`]).
pub fn pressure_sums<D: Dim, K: Kernel>(
    list: &NeighbourList<D>,
    h: f64,
    pv2: &[f64],
    out: &mut Vec<D::Vector>,
) {
    list.par_compute_lanes(
        out,
        &PressureSums::<D, K> {
            list,
            kern: KernelEval::new(h),
            pv2,
        },
    );
}

struct PressureSums<'a, D: Dim, K: Kernel> {
    list: &'a NeighbourList<D>,
    kern: KernelEval<D, K>,
    pv2: &'a [f64],
}

impl<D: Dim, K: Kernel> ParticleLoop for PressureSums<'_, D, K> {
    type Out = D::Vector;
    #[inline(always)]
    fn particle<L: Lanes>(&self, i: usize) -> D::Vector {
        let (kern, pv2) = (self.kern, self.pv2);
        let pi = L::splat(pv2[i]);
        let mut acc = [L::splat(0.0); 3];
        self.list
            .for_each_neighbour_x4(i, kern.radius_sq(), &mut acc, |acc, j, rij, r2: L| {
                let f = kern.f4(r2.sqrt());
                let s = (L::from_array(map4(j, |j| pv2[j])) + pi) * f;
                for (k, a) in acc.iter_mut().enumerate().take(D::N) {
                    *a = *a + L::from_array(map4(rij, |r| r.get(k))) * s;
                }
            });
        let mut out = D::Vector::ZERO;
        for (k, a) in acc.iter().enumerate().take(D::N) {
            out.set(k, a.sum());
        }
        out
    }
}

/// II.19: adds the pressure force to [`Force`]. Wall particles enter with their
/// extrapolated pressure and constant volume.
pub fn pressure_force<D: Dim>(
    list: Res<NeighbourList<D>>,
    kernel: Res<SmoothingKernel>,
    mut particles: PressureParticles<D>,
    walls: Query<(&DenseIndex, &Pressure, &Volume), (With<Wall>, Without<Fluid>)>,
    mut scratch: Local<PressureScratch<D>>,
) {
    let PressureScratch { pv2, force } = &mut *scratch;
    gather(
        pv2,
        list.len(),
        particles
            .iter()
            .map(|(d, p, v, _)| (d.0, p.0 * v.0 * v.0))
            .chain(walls.iter().map(|(d, p, v)| (d.0, p.0 * v.0 * v.0))),
    );
    with_kernel!(kernel.kind, K => pressure_sums::<D, K>(&list, kernel.h, pv2, force));
    add_to_forces(&mut particles, force);
}

/// The fluid particles a pressure system reads and pushes.
pub(crate) type PressureParticles<'w, 's, D> = Query<
    'w,
    's,
    (
        &'static DenseIndex,
        &'static Pressure,
        &'static Volume,
        &'static mut Force<D>,
    ),
    With<Fluid>,
>;

/// `F_i += force[dense index of i]` for every fluid particle, in parallel over bevy's table
/// slices.
pub(crate) fn add_to_forces<D: Dim>(particles: &mut PressureParticles<D>, force: &[D::Vector]) {
    crate::for_each_particle!(particles, |d, _, _, mut f| f.0 += force[d.0 as usize]);
}

/// The pressure-force family (a scene holds at most one plugin of it): the marker of
/// [`Family::of`](crate::plugin::Family::of).
pub enum PressureFamily {}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::components::Position;
    use crate::dim::D2;
    use crate::neighbours::find_neighbours;
    use crate::systems::eos::Eos;
    use crate::systems::{density::summation_density, eos::equation_of_state};
    use crate::testing::LatticeWorld;
    use bevy_ecs::system::RunSystemOnce;
    use glam::{DVec2, DVec3};

    fn evaluate(world: &mut World) {
        world.run_system_once(find_neighbours::<D2>).unwrap();
        world.run_system_once(summation_density::<D2>).unwrap();
        world.run_system_once(equation_of_state::<Eos>).unwrap();
        world.run_system_once(pressure_force::<D2>).unwrap();
    }

    #[test]
    fn pressure_forces_cancel_in_pairs() {
        let mut world = LatticeWorld::<D2>::new([16, 16], 0.1, 1.5)
            .perturbed(0.3, 1)
            .open()
            .build();
        evaluate(&mut world);
        let (mut sum, mut torque, mut scale) = (DVec2::ZERO, DVec3::ZERO, 0.0);
        for (r, f) in world.query::<(&Position<D2>, &Force<D2>)>().iter(&world) {
            sum += f.0;
            torque += r.0.cross3(f.0);
            scale += f.0.length();
        }
        assert!(scale > 0.0);
        assert!(
            sum.length() < 1e-13 * scale,
            "net force {sum} vs scale {scale}"
        );
        // Central forces: no net torque either.
        assert!(torque.length() < 1e-13 * scale * 1.6, "net torque {torque}");
    }

    /// A uniform pressure on a periodic lattice exerts no force (the lattice is symmetric);
    /// a pressure gradient `p = G x` pushes towards low pressure with `F / V ~ -G`.
    #[test]
    fn uniform_pressure_no_force_gradient_pushes_down_the_gradient() {
        let mut world = LatticeWorld::<D2>::new([20, 20], 0.05, 2.0).build();
        evaluate(&mut world);
        for f in world.query::<&Force<D2>>().iter(&world) {
            assert!(f.0.length() < 1e-9, "{}", f.0);
        }
        // Open lattice, p = G x: interior particles feel -G V (kernel accuracy ~1e-2).
        let mut world = LatticeWorld::<D2>::new([30, 30], 0.05, 2.0).open().build();
        world.run_system_once(find_neighbours::<D2>).unwrap();
        world.run_system_once(summation_density::<D2>).unwrap();
        let g = 1.0e3;
        for (r, mut p) in world
            .query::<(&Position<D2>, &mut Pressure)>()
            .iter_mut(&mut world)
        {
            p.0 = g * r.0.x;
        }
        world.run_system_once(pressure_force::<D2>).unwrap();
        let mut checked = 0;
        for (r, v, f) in world
            .query::<(&Position<D2>, &Volume, &Force<D2>)>()
            .iter(&world)
        {
            let c = DVec2::splat(0.75);
            if (r.0 - c).abs().max_element() < 0.3 {
                let grad = -f.0 / v.0;
                assert!(
                    (grad.x - g).abs() < 0.02 * g && grad.y.abs() < 0.02 * g,
                    "{grad} at {}",
                    r.0
                );
                checked += 1;
            }
        }
        assert!(checked > 100);
    }
}
