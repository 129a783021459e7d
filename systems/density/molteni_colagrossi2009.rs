//! Density by the continuity equation with density diffusion (delta-SPH), for scenes with a
//! free surface ([`DensityForm::Continuity`]).
//!
//! Summation density (II.13) counts the neighbours a particle has; at a free surface half
//! of them are missing, `rho` drops and the surface layer feels a spurious negative
//! pressure. Integrating the density instead keeps `rho = rho0` at a surface that has not
//! been compressed. The rate used is the time derivative of II.13 itself,
//!
//! `drho_i/dt = -m_i sum_j F(r_ij) u_ij . r_ij` (kg/(m^n s)),
//!
//! so that `V_i = m_i / rho_i` changes exactly as `1 / sum_j W_ij` would for the same motion
//! and the energy budget of II.7-II.11 still closes (up to the integration error), plus the
//! diffusion of Molteni & Colagrossi, Comput. Phys. Commun. 180 (2009) 861,
//!
//! `D_i = 2 delta h c0 sum_j (rho_j - rho_i) F(r_ij) V_j`,
//!
//! which damps the acoustic noise a bare continuity equation accumulates (fluid pairs only;
//! walls take part in the rate with their prescribed velocity).
//!
//! Integration over a step (the drift uses the constant `u_(n+1/2)`): the rate is evaluated
//! at the start of the drift (old neighbour list, [`continuity_predict`] in the Drift set)
//! and at its end (new list, [`continuity_density`] in the Density set) and the two are
//! averaged (trapezoidal rule, second order); the diffusion is taken at the start, explicitly.

use super::antuono2010::{RenormalisedDiffusion, renormalised_gradients};
use crate::clock::Clock;
use crate::components::{DenseIndex, Density, Fluid, HalfStep, Mass, Velocity, Volume, Wall};
use crate::dim::{Dim, Vector};
use crate::error::{SphError, SphResult};
use crate::kernel::{Kernel, KernelEval, SmoothingKernel};
use crate::neighbours::NeighbourList;
use crate::output::RunMetadata;
use crate::plugin::{Family, PairLists, Scene, SphPlugin};
use crate::schedule::RunStatus;
use crate::schedule::SphSystems;
use crate::simulation::{RefreshAfter, Simulation};
use crate::systems::decomposition::Halo;
use crate::systems::density::DensityForm;
use crate::systems::eos::Eos;
use crate::systems::gather;
use crate::systems::shifting::ParticleShifting;
use crate::with_kernel;
use bevy_ecs::prelude::*;

/// The continuity form with Molteni-Colagrossi diffusion: [`continuity_predict`] in the Drift
/// set (after the drift) and [`continuity_density`] in the Density set.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct ContinuityDensity {
    /// Diffusion coefficient `delta` (dimensionless; 0.1 is usual, 0 the bare equation).
    pub delta: f64,
}

impl<D: Dim> SphPlugin<D> for ContinuityDensity {
    fn name(&self) -> &'static str {
        "continuity_density"
    }
    fn pair_lists(&self, _scene: &Scene<'_, D>) -> PairLists {
        PairLists::FULL.because("the continuity rate and its diffusion have full-list passes")
    }
    fn family(&self) -> Option<Family> {
        Some(Family::of::<crate::systems::density::DensityFamily>())
    }
    fn validate(&self, scene: &Scene<'_, D>) -> SphResult<()> {
        crate::error::require_non_negative("density.delta", self.delta)?;
        if scene.plugin::<ParticleShifting>().is_some() {
            return Err(SphError::InvalidParameter {
                name: "density",
                value: f64::NAN,
                reason: "the continuity form integrates the density along the particles' motion; particle shifting moves them outside it (use one or the other)",
            });
        }
        Ok(())
    }
    fn describe(&self, m: &mut RunMetadata) {
        m.set(
            "density",
            DensityForm::Continuity { delta: self.delta }.name(),
        );
    }
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        sim.world_mut()
            .insert_resource(DensityForm::Continuity { delta: self.delta });
        sim.add_system(SphSystems::Drift, continuity_predict::<D>)
            .add_system(SphSystems::Density, continuity_density::<D>);
        // The density is state (a failed step restores it); the volumes follow from it.
        sim.on_refresh(
            RefreshAfter::FailedStep,
            SphSystems::Density,
            "volumes of the continuity density",
            |sim| {
                let world = sim.world_mut();
                for (m, rho, mut v) in world
                    .query_filtered::<(&Mass, &Density, &mut Volume), With<Fluid>>()
                    .iter_mut(world)
                {
                    v.0 = m.0 / rho.0;
                }
                Ok(())
            },
        );
        // The prediction sums, in the drift of the first step, over the neighbour list of the
        // restored positions, which the uninterrupted run had built in the step before:
        // build it (after the decomposition's first exchange in a distributed run), or the
        // first step would sum over the scene's initial list.
        sim.on_refresh(
            RefreshAfter::Restart,
            SphSystems::Neighbours,
            "neighbour list of the restored state",
            |sim| {
                crate::systems::decomposition::exchange::<D>(sim.world_mut());
                let exchanged = sim.take_error();
                sim.agree_across_ranks(exchanged)?;
                let mut listed = sim.run_once(crate::neighbours::find_neighbours::<D>);
                if listed.is_ok()
                    && sim
                        .world()
                        .contains_resource::<crate::systems::decomposition::Halo>()
                {
                    listed = sim.run_once(crate::systems::decomposition::index_halo);
                }
                sim.agree_across_ranks(listed)
            },
        );
        Ok(())
    }
}

/// Scratch of the continuity systems.
#[derive(Default)]
pub struct ContinuityScratch<D: Dim> {
    state: Vec<(D::Vector, f64, f64)>,
    out: Vec<(f64, f64)>,
    grads: Vec<D::Vector>,
}

/// `(sum_j F u_ij . r_ij, sum_j (rho_j - rho_i + (g_i + g_j) . r_ij / 2) F V_j)` of every
/// particle in cell order, with `state[j] = (u_j, rho_j, V_j)`; the second sum (fluid pairs
/// only) only if `diffusion`, with the renormalised gradients `g` of
/// [`antuono2010`](super::antuono2010) if given (Molteni & Colagrossi's term if empty).
pub fn continuity_sums<D: Dim, K: Kernel>(
    list: &NeighbourList<D>,
    h: f64,
    state: &[(D::Vector, f64, f64)],
    diffusion: bool,
    grads: &[D::Vector],
    out: &mut Vec<(f64, f64)>,
) {
    let kern = KernelEval::<D, K>::new(h);
    list.par_compute(out, |i| {
        if list.is_wall(i) {
            return (0.0, 0.0);
        }
        let (ui, rhoi, _) = state[i];
        let (mut div, mut diff) = (0.0, 0.0);
        list.for_each_neighbour(i, |j, rij| {
            let (uj, rhoj, vj) = state[j];
            let f = kern.f(rij.length());
            div += f * (ui - uj).dot(rij);
            if diffusion && !list.is_wall(j) {
                let jump = match grads {
                    [] => rhoj - rhoi,
                    g => rhoj - rhoi + 0.5 * (g[i] + g[j]).dot(rij),
                };
                diff += jump * f * vj;
            }
        });
        (div, diff)
    });
}

type FluidState<'a, D> = (
    &'a DenseIndex,
    &'a HalfStep<D>,
    &'a Mass,
    &'a mut Density,
    &'a mut Volume,
);

fn gather_state<D: Dim>(
    state: &mut Vec<(D::Vector, f64, f64)>,
    n: usize,
    fluid: &Query<FluidState<D>, (With<Fluid>, Without<Wall>)>,
    walls: &Query<(&DenseIndex, &Velocity<D>), (With<Wall>, Without<Fluid>)>,
) {
    gather(
        state,
        n,
        fluid
            .iter()
            .map(|(d, mid, _, rho, v)| (d.0, (mid.velocity, rho.0, v.0)))
            .chain(walls.iter().map(|(d, u)| (d.0, (u.0, 0.0, 0.0)))),
    );
}

/// Drift set, after the drift: `rho += dt/2 drhodt(r_n, u_(n+1/2)) + dt D(r_n)` with the
/// neighbour list of `r_n` (still the previous step's).
pub fn continuity_predict<D: Dim>(
    form: Res<DensityForm>,
    list: Res<NeighbourList<D>>,
    kernel: Res<SmoothingKernel>,
    eos: Res<Eos>,
    clock: Res<Clock>,
    renormalised: Option<Res<RenormalisedDiffusion>>,
    mut fluid: Query<FluidState<D>, (With<Fluid>, Without<Wall>)>,
    walls: Query<(&DenseIndex, &Velocity<D>), (With<Wall>, Without<Fluid>)>,
    halo: Option<Res<Halo>>,
    mut status: ResMut<RunStatus>,
    mut scratch: Local<ContinuityScratch<D>>,
) {
    let DensityForm::Continuity { delta } = *form else {
        return;
    };
    let ContinuityScratch { state, out, grads } = &mut *scratch;
    gather_state(state, list.len(), &fluid, &walls);
    let diffusion = delta != 0.0;
    grads.clear();
    if diffusion && renormalised.is_some() {
        with_kernel!(kernel.kind, K => renormalised_gradients::<D, K>(&list, kernel.h, state, grads));
        // The diffusion reads the neighbours' gradients: the ghosts' come from their owners.
        if let Some(halo) = halo.as_ref().filter(|_| status.error.is_none())
            && let Err(e) = halo.refresh_vectors(grads)
        {
            status.fail(e);
            return;
        }
    }
    with_kernel!(kernel.kind, K => continuity_sums::<D, K>(&list, kernel.h, state, diffusion, grads, out));
    let half = 0.5 * clock.dt;
    let diff = 2.0 * delta * kernel.h * eos.reference_sound_speed() * clock.dt;
    for (d, _, m, mut rho, _) in &mut fluid {
        let (div, dif) = out[d.0 as usize];
        rho.0 += -half * m.0 * div + diff * dif;
    }
}

/// Density set: `rho += dt/2 drhodt(r_(n+1), u_(n+1/2))`, then `V = m / rho`. At the first
/// evaluation it only sets `V`, from the spawned density (`rho <= 0`, the spawn default,
/// means the EOS reference density).
pub fn continuity_density<D: Dim>(
    list: Res<NeighbourList<D>>,
    kernel: Res<SmoothingKernel>,
    eos: Res<Eos>,
    clock: Res<Clock>,
    mut fluid: Query<FluidState<D>, (With<Fluid>, Without<Wall>)>,
    walls: Query<(&DenseIndex, &Velocity<D>), (With<Wall>, Without<Fluid>)>,
    mut scratch: Local<ContinuityScratch<D>>,
) {
    if !clock.ready {
        let rho0 = eos.reference_density();
        for (_, _, m, mut rho, mut v) in &mut fluid {
            if !(rho.0 > 0.0) {
                rho.0 = rho0;
            }
            v.0 = m.0 / rho.0;
        }
        return;
    }
    let ContinuityScratch { state, out, .. } = &mut *scratch;
    gather_state(state, list.len(), &fluid, &walls);
    with_kernel!(kernel.kind, K => continuity_sums::<D, K>(&list, kernel.h, state, false, &[], out));
    let half = 0.5 * clock.dt;
    for (d, _, m, mut rho, mut v) in &mut fluid {
        rho.0 -= half * m.0 * out[d.0 as usize].0;
        v.0 = m.0 / rho.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dim::D2;
    use crate::neighbours::find_neighbours;
    use crate::systems::density::summation_density;
    use crate::testing::LatticeWorld;
    use bevy_ecs::system::RunSystemOnce;
    use glam::DVec2;

    /// Under a uniform expansion `u = a r` the summation density of an open lattice falls;
    /// over one step the continuity rate reproduces the change of summation density of the
    /// interior particles to second order in `dt`: halving `dt` divides the mismatch by ~8
    /// (a per-step error of `O(dt^3)`).
    #[test]
    fn continuity_tracks_summation_to_third_order_per_step() {
        let mismatch = |dt: f64| {
            let mut world = LatticeWorld::<D2>::new([24, 24], 0.1, 1.5).open().build();
            world.insert_resource(DensityForm::Continuity { delta: 0.0 });
            let a = 0.3;
            world.run_system_once(find_neighbours::<D2>).unwrap();
            world.run_system_once(summation_density::<D2>).unwrap();
            let centre = DVec2::splat(1.2);
            for (r, mut mid) in world
                .query::<(&crate::components::Position<D2>, &mut HalfStep<D2>)>()
                .iter_mut(&mut world)
            {
                mid.velocity = (r.0 - centre) * a;
            }
            world.resource_mut::<Clock>().dt = dt;
            world.resource_mut::<Clock>().ready = true;
            world.run_system_once(continuity_predict::<D2>).unwrap();
            for (mut r, mid) in world
                .query::<(&mut crate::components::Position<D2>, &HalfStep<D2>)>()
                .iter_mut(&mut world)
            {
                r.0 += mid.velocity * dt;
            }
            world.run_system_once(find_neighbours::<D2>).unwrap();
            world.run_system_once(continuity_density::<D2>).unwrap();
            let integrated: Vec<(DVec2, f64)> = world
                .query::<(&crate::components::Position<D2>, &Density)>()
                .iter(&world)
                .map(|(r, rho)| (r.0, rho.0))
                .collect();
            world.run_system_once(summation_density::<D2>).unwrap();
            let mut worst: f64 = 0.0;
            for ((r, rho_c), rho_s) in integrated
                .iter()
                .zip(world.query::<&Density>().iter(&world))
            {
                if (*r - centre).abs().max_element() < 0.6 {
                    worst = worst.max((rho_c - rho_s.0).abs() / rho_s.0);
                }
            }
            worst
        };
        let (e1, e2) = (mismatch(0.02), mismatch(0.01));
        eprintln!("continuity vs summation after one step: dt 0.02 {e1:.3e}, 0.01 {e2:.3e}");
        assert!(e1 > 0.0 && e1 < 1e-4, "{e1}");
        assert!(e1 / e2 > 6.0, "order: {e1} / {e2}");
    }
}
