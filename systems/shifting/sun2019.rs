//! Consistent shifting (opt-in; Sun, Colagrossi, Marrone, Antuono & Zhang 2019, Comput.
//! Methods Appl. Mech. Engrg. 348, 912-934, "A consistent approach to particle shifting in the
//! delta-Plus-SPH model"): the shift is a velocity `du`, particles move with `u + du`, and the
//! momentum equation carries the convective term of that extra motion, so that the velocity
//! a particle carries is the flow's velocity at the place it moves to.
//!
//! - The shift velocity, the delta-plus form of Sun et al. (2017) written per unit time:
//!   `du_i = A h |u|max sum_j [1 + R (W_ij / W(dx_i))^4] F(r_ij) r_ij V_j` (m/s), walls
//!   included in the sum (so the fluid is not drawn into them), zero on walls, and
//!   `|du_i| dt` capped at a fraction of `h`. Sun et al. write `Ma (2h) c0` for `A h |u|max`
//!   (`A = 2` with `|u|max = Ma c0`); [`ParticleShifting`](super::ParticleShifting) applies the
//!   same sum as a displacement `dt du_i` after the step instead.
//! - Moving with `u + du`, the particle's velocity changes by `(du . grad) u` more than the
//!   flow's. With the identity `rho (du . grad) u = div(rho u (x) du) - u div(rho du)`, the
//!   force on particle `i` (their arbitrary-Lagrangian-Eulerian terms) is
//!   `f_i = V_i [div(rho u (x) du)_i - u_i div(rho du)_i]` (N), discretised as
//!   `div(rho u (x) du)_i = -sum_j V_j F_ij [g_j (du_j . r_ij) + g_i (du_i . r_ij)]` with
//!   `g = rho u` (antisymmetric per pair: the first part keeps the total momentum) and
//!   `div(rho du)_i = -sum_j V_j F_ij (q_j - q_i) . r_ij` with `q = rho du` (zero for a uniform
//!   field). Both are zero on walls.
//! - The continuity equation's terms of the same formulation have nothing to act on with
//!   summation density (II.13), which follows the shifted positions by construction; with the
//!   continuity form ([`DensityForm::Continuity`](crate::systems::density::DensityForm::Continuity))
//!   they are not added.
//!
//! Like [`TransportVelocity`](super::TransportVelocity), `du` is evaluated at the force
//! evaluation's positions (the Pressure set) into [`TransportVelocityDifference`] and the
//! particles are moved by [`transport_shift`](super::transport_shift) (the Shifting set), so nothing crosses a step
//! boundary. [`ShiftingWork`] records the shift's compression work and `dt sum_i u_i . f_i`.

use crate::clock::Clock;
use crate::components::{DenseIndex, Density, Fluid, Force, Velocity, Volume};
use crate::dim::{Dim, Vector};
use crate::distributed::Ranks;
use crate::error::{SphResult, require_non_negative};
use crate::kernel::{Kernel, KernelEval, SmoothingKernel};
use crate::neighbours::NeighbourList;
use crate::plugin::{PairLists, Scene, SphPlugin};
use crate::schedule::RunStatus;
use crate::simulation::Simulation;
use crate::systems::gather;
use crate::systems::shifting::ShiftingWork;
use crate::systems::shifting::adami2013::TransportVelocityDifference;
use crate::systems::shifting::lind2012::{max_speed, owned_sum, shift_sums};
use crate::with_kernel;
use bevy_ecs::prelude::*;

/// Parameters of the consistent shifting; as a plugin it adds [`consistent_shift_velocity`]
/// to the Pressure set and [`transport_shift`](super::transport_shift) to the Shifting set.
#[derive(Resource, Copy, Clone, Debug, PartialEq)]
pub struct ConsistentShifting {
    /// `A` in `du = A h |u|max sum_j ...` (dimensionless; Sun et al. 2019: 2).
    pub coefficient: f64,
    /// `R`, the weight of the anti-clumping term (Sun et al. 2017: 0.2).
    pub tensile: f64,
    /// Cap on `|du| dt` as a fraction of `h`.
    pub max_fraction: f64,
    /// Add the force `V_i [div(rho u (x) du) - u div(rho du)]` (the consistency terms);
    /// without them the method is the shift alone, evaluated as a velocity.
    pub ale_terms: bool,
}

impl Default for ConsistentShifting {
    /// Sun et al.'s (2019) set-up: `A = 2`, `R = 0.2`, the terms on; the cap as
    /// [`ParticleShifting`](super::ParticleShifting)'s, 0.05 h per step.
    fn default() -> Self {
        Self {
            coefficient: 2.0,
            tensile: 0.2,
            max_fraction: 0.05,
            ale_terms: true,
        }
    }
}

/// Scratch of [`consistent_shift_velocity`].
#[derive(Default)]
pub struct ConsistentScratch<D: Dim> {
    vol: Vec<f64>,
    w_ref: Vec<f64>,
    momentum: Vec<D::Vector>,
    flux: Vec<D::Vector>,
    sums: Vec<(D::Vector, f64)>,
    power: Vec<f64>,
}

/// Per particle `(sum_j V_j F_ij [g_j (d_j . r_ij) + g_i (d_i . r_ij)],
/// sum_j V_j F_ij (q_j - q_i) . r_ij)` with `g = rho u`, `d = du`, `q = rho du` (all zero on
/// walls): minus the discrete `div(rho u (x) du)` (kg m^-n s^-2 ... per unit volume) and minus
/// `div(rho du)` (kg m^-n s^-1).
pub fn consistency_sums<D: Dim, K: Kernel>(
    list: &NeighbourList<D>,
    h: f64,
    vol: &[f64],
    momentum: &[D::Vector],
    shift: &[D::Vector],
    flux: &[D::Vector],
    out: &mut Vec<(D::Vector, f64)>,
) {
    let kern = KernelEval::<D, K>::new(h);
    list.par_compute(out, |i| {
        if list.is_wall(i) {
            return Default::default();
        }
        let (gi, di, qi) = (momentum[i], shift[i], flux[i]);
        let (mut stress, mut divergence) = (D::Vector::ZERO, 0.0);
        list.for_each_neighbour(i, |j, rij| {
            let w = kern.f(rij.length()) * vol[j];
            stress += (gi * di.dot(rij) + momentum[j] * shift[j].dot(rij)) * w;
            divergence += (flux[j] - qi).dot(rij) * w;
        });
        (stress, divergence)
    });
}

/// Computes the shift velocity `du` at this force evaluation's positions into
/// [`TransportVelocityDifference`] and, with [`ConsistentShifting::ale_terms`], adds
/// `V_i [div(rho u (x) du) - u div(rho du)]_i` to [`Force`].
#[allow(clippy::too_many_arguments)]
pub fn consistent_shift_velocity<D: Dim>(
    params: Res<ConsistentShifting>,
    list: Res<NeighbourList<D>>,
    kernel: Res<SmoothingKernel>,
    clock: Res<Clock>,
    ranks: Option<Res<Ranks>>,
    mut status: ResMut<RunStatus>,
    mut difference: ResMut<TransportVelocityDifference<D>>,
    mut work_done: ResMut<ShiftingWork>,
    mut fluid: Query<(&DenseIndex, &Volume, &Density, &Velocity<D>, &mut Force<D>), With<Fluid>>,
    walls: super::WallVolumes,
    mut scratch: Local<ConsistentScratch<D>>,
) {
    let ConsistentScratch {
        vol,
        w_ref,
        momentum,
        flux,
        sums,
        power,
    } = &mut *scratch;
    let n = list.len();
    let values = &mut difference.values;
    values.clear();
    values.resize(n, D::Vector::ZERO);
    let u_max = match max_speed(
        &list,
        fluid.iter().map(|(d, .., u, _)| (d.0, u.0)),
        ranks.as_deref(),
    ) {
        Ok(u) => u,
        Err(e) => {
            status.fail(e);
            return;
        }
    };
    let strength = params.coefficient * kernel.h * u_max;
    if strength == 0.0 {
        return;
    }
    super::gather_volumes(vol, n, fluid.iter().map(|(d, v, ..)| (d.0, v.0)), &walls);
    with_kernel!(kernel.kind, K => shift_sums::<D, K>(&list, kernel.h, params.tensile, vol, w_ref, values));
    // The cap on the step's displacement, as a speed.
    let cap = if clock.dt > 0.0 {
        params.max_fraction * kernel.h / clock.dt
    } else {
        f64::INFINITY
    };
    for (i, du) in values.iter_mut().enumerate() {
        if list.is_wall(i) {
            *du = D::Vector::ZERO;
            continue;
        }
        *du *= strength;
        let len = du.length();
        if len > cap {
            *du *= cap / len;
        }
    }
    if !params.ale_terms {
        return;
    }
    // Walls carry neither momentum nor a shift here.
    gather(
        momentum,
        n,
        fluid.iter().map(|(d, _, rho, u, _)| (d.0, u.0 * rho.0)),
    );
    gather(
        flux,
        n,
        fluid
            .iter()
            .map(|(d, _, rho, ..)| (d.0, values[d.0 as usize] * rho.0)),
    );
    with_kernel!(kernel.kind, K => consistency_sums::<D, K>(&list, kernel.h, vol, momentum, values, flux, sums));
    power.clear();
    power.resize(n, 0.0);
    for (d, v, _, u, mut f) in &mut fluid {
        let i = d.0 as usize;
        let (stress, divergence) = sums[i];
        // V_i [div(rho u (x) du) - u div(rho du)], both sums being minus the divergences.
        let fi = (u.0 * divergence - stress) * v.0;
        f.0 += fi;
        power[i] = u.0.dot(fi);
    }
    work_done.kinetic += clock.dt * owned_sum(&list, power);
}

impl<D: Dim> SphPlugin<D> for ConsistentShifting {
    fn name(&self) -> &'static str {
        "consistent_shifting_sun2019"
    }
    fn pair_lists(&self, _scene: &Scene<'_, D>) -> PairLists {
        PairLists::FULL.because("the consistent shifting's pair sums have full-list passes only")
    }
    super::shifting_plugin_methods!();
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        for (name, value) in [
            ("ConsistentShifting::coefficient", self.coefficient),
            ("ConsistentShifting::tensile", self.tensile),
            ("ConsistentShifting::max_fraction", self.max_fraction),
        ] {
            require_non_negative(name, value)?;
        }
        super::add_velocity_shift(sim, *self, consistent_shift_velocity::<D>);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::components::Position;
    use crate::dim::D2;
    use crate::error::SphError;
    use crate::neighbours::find_neighbours;
    use crate::systems::density::summation_density;
    use crate::systems::shifting::velocity_tests::{
        evaluate_and_shift, max_velocity_difference, spread_before_and_after, with_velocity_shift,
    };

    use crate::testing::LatticeWorld;
    use bevy_ecs::system::RunSystemOnce;
    use glam::DVec2;
    use std::f64::consts::PI;

    /// On a periodic lattice the shift sum vanishes by symmetry: no shift and no force,
    /// whatever the flow.
    #[test]
    fn a_lattice_is_a_fixed_point() {
        let world = LatticeWorld::<D2>::new([12, 12], 0.1, 1.5)
            .velocity(|r| DVec2::new((2.0 * PI * r.y / 1.2).sin(), 0.3))
            .build();
        let mut world = with_velocity_shift(world, ConsistentShifting::default(), 0.01);
        evaluate_and_shift(&mut world, consistent_shift_velocity::<D2>);
        let du = max_velocity_difference(&world);
        // Round-off of sums of O(1) terms times A h |u|max = 0.45 m^2/s.
        assert!(du < 1e-12, "max |du| = {du:e}");
        for f in world.query::<&Force<D2>>().iter(&world) {
            assert!(
                f.0.length() < 1e-9,
                "consistency force {} on a lattice",
                f.0
            );
        }
    }

    /// On a disordered block the shift evens the particles out as the displacement form
    /// does (the same set-up as `lind2012`'s test: density spread at least halved in 20
    /// steps).
    #[test]
    fn the_shift_evens_out_a_disordered_block() {
        let world = LatticeWorld::<D2>::new([16, 16], 0.1, 1.5)
            .perturbed(0.35, 7)
            .velocity(|_| DVec2::X)
            .build();
        let params = ConsistentShifting {
            max_fraction: 0.2,
            ..Default::default()
        };
        let mut world = with_velocity_shift(world, params, 0.05);
        let (before, after) = spread_before_and_after(&mut world, consistent_shift_velocity::<D2>);
        assert!(
            after < 0.5 * before,
            "density spread {before:e} -> {after:e}"
        );
    }

    /// The first part of the force, `V_i div(rho u (x) du)`, is antisymmetric per pair: with
    /// a velocity field whose `div(rho du)` part is removed (the sums computed directly), its
    /// total over a periodic block is zero to round-off.
    #[test]
    fn the_divergence_part_keeps_the_total_momentum() {
        let mut world = LatticeWorld::<D2>::new([14, 14], 0.1, 1.5)
            .perturbed(0.2, 3)
            .velocity(|r| DVec2::new((2.0 * PI * r.y / 1.4).sin(), (2.0 * PI * r.x / 1.4).cos()))
            .build();
        world.run_system_once(find_neighbours::<D2>).unwrap();
        world.run_system_once(summation_density::<D2>).unwrap();
        let n = world.resource::<NeighbourList<D2>>().len();
        let (mut vol, mut g, mut d) = (vec![0.0; n], vec![DVec2::ZERO; n], vec![DVec2::ZERO; n]);
        let mut q = world.query::<(&DenseIndex, &Volume, &Density, &Velocity<D2>, &Position<D2>)>();
        for (i, v, rho, u, r) in q.iter(&world) {
            let i = i.0 as usize;
            vol[i] = v.0;
            g[i] = u.0 * rho.0;
            d[i] = DVec2::new((r.0.x * 3.0).sin(), (r.0.y * 2.0).cos()) * 1e-3;
        }
        let list = world.resource::<NeighbourList<D2>>();
        let mut sums = Vec::new();
        consistency_sums::<D2, crate::kernel::WendlandC2>(list, 0.15, &vol, &g, &d, &d, &mut sums);
        let total: DVec2 = sums.iter().zip(&vol).map(|(s, v)| s.0 * *v).sum();
        let scale: f64 = sums
            .iter()
            .zip(&vol)
            .map(|(s, v)| (s.0 * *v).length())
            .sum();
        assert!(scale > 0.0);
        assert!(
            total.length() < 1e-12 * scale,
            "total {total} against {scale:e}"
        );
    }

    /// `div(rho du)` of the sums is exact to first order: for `q = rho du` linear in
    /// position on a regular lattice, `-sum_j V_j F (q_j - q_i) . r_ij = G : sum_j V_j F r_ij
    /// (x) r_ij = div q`, the lattice sum of the kernel's second moment being the identity up
    /// to its aliasing error (far below 1% at h/dx 2).
    #[test]
    fn the_flux_divergence_is_consistent_on_a_lattice() {
        let mut world = LatticeWorld::<D2>::new([20, 20], 0.05, 2.0).build();
        world.run_system_once(find_neighbours::<D2>).unwrap();
        world.run_system_once(summation_density::<D2>).unwrap();
        let n = world.resource::<NeighbourList<D2>>().len();
        let (mut vol, mut q) = (vec![0.0; n], vec![DVec2::ZERO; n]);
        let mut pos = vec![DVec2::ZERO; n];
        let mut query = world.query::<(&DenseIndex, &Volume, &Position<D2>)>();
        for (i, v, r) in query.iter(&world) {
            vol[i.0 as usize] = v.0;
            pos[i.0 as usize] = r.0;
        }
        // q = (0.3 (x - 0.5), 0.7 (y - 0.5)), div q = 1.0: the periodic wrap makes it a
        // sawtooth, so only particles a support (0.2) away from the jump are read.
        for (i, r) in pos.iter().enumerate() {
            q[i] = DVec2::new(0.3 * (r.x - 0.5), 0.7 * (r.y - 0.5));
        }
        let zero = vec![DVec2::ZERO; n];
        let list = world.resource::<NeighbourList<D2>>();
        let mut sums = Vec::new();
        consistency_sums::<D2, crate::kernel::WendlandC2>(
            list, 0.1, &vol, &zero, &zero, &q, &mut sums,
        );
        let mut checked = 0;
        for (i, r) in pos.iter().enumerate() {
            if (r.x - 0.5).abs() < 0.2 && (r.y - 0.5).abs() < 0.2 {
                let div = -sums[i].1;
                assert!((div - 1.0).abs() < 0.01, "div q = {div} at {r}");
                checked += 1;
            }
        }
        assert!(checked >= 36);
    }

    #[test]
    fn negative_parameters_are_refused() {
        let err = Simulation::<D2>::builder()
            .kernel(crate::kernel::KernelKind::WendlandC2, 0.1)
            .eos(crate::systems::eos::WeaklyCompressible::linear(1.0, 10.0))
            .add_plugin(ConsistentShifting {
                coefficient: -1.0,
                ..Default::default()
            })
            .build()
            .unwrap_err();
        assert!(
            matches!(err, SphError::InvalidParameter { name, .. } if name == "ConsistentShifting::coefficient"),
            "{err}"
        );
    }
}
