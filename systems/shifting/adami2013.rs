//! The transport-velocity formulation (opt-in; Adami, Hu & Adams 2013, J. Comput. Phys. 241,
//! 292-307): particles are advected with a transport velocity `u~` that a constant background
//! pressure `p_b` pushes towards a uniform arrangement, and the momentum equation carries the
//! difference between the two velocities.
//!
//! - The transport velocity (their eq. 13), over the half step of the velocity-Verlet scheme:
//!   `u~_i - u_i = (dt / 2) a_b,i`, `a_b,i = -(p_b / m_i) sum_j (V_i^2 + V_j^2) grad_i W_ij
//!   = (p_b / m_i) sum_j (V_i^2 + V_j^2) F(r_ij) r_ij` (m/s^2), walls included, so that the
//!   fluid is not drawn into them.
//! - The drift `r += dt u~` is the plain drift plus the shift `dr_i = dt (u~_i - u_i)
//!   = (dt^2 / 2) a_b,i` (m), applied after the closing kick (the Shifting set).
//! - The extra stress of the advection with `u~` (their eqs. 10, 14): `A = rho u (x) (u~ - u)`,
//!   `m_i du_i/dt += sum_j (V_i^2 + V_j^2) (A_i + A_j) / 2 . grad_i W_ij
//!   = -sum_j (V_i^2 + V_j^2) [rho_i u_i (du~_i . r_ij) + rho_j u_j (du~_j . r_ij)] F(r_ij) / 2`
//!   (N), with `du~ = u~ - u` and `A = 0` on walls. It is antisymmetric in the pair, so the
//!   total momentum is kept.
//!
//! Both are evaluated at the force evaluation's positions (the Pressure set), so nothing has to
//! cross a step boundary and a restart continues bit for bit. Like any shift the formulation
//! is not conservative: [`ShiftingWork`] records what it does (the shift's compression work
//! to first order, and `dt sum_i u_i . f_A,i` of the extra stress).

use crate::clock::Clock;
use crate::components::Volume;
use crate::components::{DenseIndex, Density, Fluid, Force, Mass, Position, Pressure, Velocity};
use crate::dim::{Dim, Vector};
use crate::domain::Domain;
use crate::error::{SphResult, require_non_negative};
use crate::kernel::{Kernel, KernelEval, SmoothingKernel};
use crate::neighbours::NeighbourList;
use crate::plugin::{PairLists, Scene, SphPlugin};
use crate::simulation::Simulation;
use crate::systems::density::DensityForm;
use crate::systems::gather;
use crate::systems::shifting::ShiftingWork;
use crate::systems::shifting::lind2012::{compression_work, owned_sum};
use crate::with_kernel;
use bevy_ecs::prelude::*;

/// Parameters of the transport-velocity formulation; as a plugin it adds
/// [`transport_velocity`] to the Pressure set and [`transport_shift`] to the Shifting set.
#[derive(Resource, Copy, Clone, Debug, PartialEq)]
pub struct TransportVelocity {
    /// The background pressure `p_b` (Pa; N/m in 2D). Adami et al. (2013) use the EOS's
    /// reference pressure, `rho0 c0^2` for the linear EOS ([`TransportVelocity::for_sound_speed`]).
    pub background_pressure: f64,
    /// Add the extra stress `A = rho u (x) (u~ - u)` to the momentum equation (their eq. 10);
    /// without it the formulation is a shift of strength `p_b dt^2 / (2 m)` alone.
    pub extra_stress: bool,
}

impl TransportVelocity {
    /// `p_b = rho0 c0^2` (Pa), with the extra stress: the set-up of Adami et al. (2013).
    pub fn for_sound_speed(rho0: f64, c0: f64) -> Self {
        Self {
            background_pressure: rho0 * c0 * c0,
            extra_stress: true,
        }
    }
}

/// `u~_i - u_i` of every particle of this step's [`NeighbourList`], in its cell order (m/s;
/// zero on walls): written by [`transport_velocity`], read by [`transport_shift`].
#[derive(Resource, Clone, Debug, Default)]
pub struct TransportVelocityDifference<D: Dim> {
    /// Per dense index (m/s).
    pub values: Vec<D::Vector>,
}

/// Scratch of [`transport_velocity`].
#[derive(Default)]
pub struct TransportScratch<D: Dim> {
    vol: Vec<f64>,
    mass: Vec<f64>,
    momentum: Vec<D::Vector>,
    sums: Vec<D::Vector>,
    stress: Vec<D::Vector>,
    power: Vec<f64>,
}

/// `sum_j (V_i^2 + V_j^2) F(r_ij) r_ij` (m^(2n) m^-(n+2) m = m^(n-1)), every particle.
pub fn background_sums<D: Dim, K: Kernel>(
    list: &NeighbourList<D>,
    h: f64,
    vol: &[f64],
    out: &mut Vec<D::Vector>,
) {
    let kern = KernelEval::<D, K>::new(h);
    list.par_compute(out, |i| {
        let vi2 = vol[i] * vol[i];
        let mut acc = D::Vector::ZERO;
        list.for_each_neighbour(i, |j, rij| {
            acc += rij * ((vi2 + vol[j] * vol[j]) * kern.f(rij.length()));
        });
        acc
    });
}

/// The extra-stress force `-sum_j (V_i^2 + V_j^2) [g_i (d_i . r_ij) + g_j (d_j . r_ij)]
/// F(r_ij) / 2` (N) with `g = rho u` and `d = u~ - u` (both zero on walls), every particle.
pub fn extra_stress_sums<D: Dim, K: Kernel>(
    list: &NeighbourList<D>,
    h: f64,
    vol: &[f64],
    momentum: &[D::Vector],
    difference: &[D::Vector],
    out: &mut Vec<D::Vector>,
) {
    let kern = KernelEval::<D, K>::new(h);
    list.par_compute(out, |i| {
        if list.is_wall(i) {
            return D::Vector::ZERO;
        }
        let (vi2, gi, di) = (vol[i] * vol[i], momentum[i], difference[i]);
        let mut acc = D::Vector::ZERO;
        list.for_each_neighbour(i, |j, rij| {
            let pair = gi * di.dot(rij) + momentum[j] * difference[j].dot(rij);
            acc -= pair * (0.5 * (vi2 + vol[j] * vol[j]) * kern.f(rij.length()));
        });
        acc
    });
}

/// Computes `u~ - u = (dt / 2) a_b` at this force evaluation's positions into
/// [`TransportVelocityDifference`] and, with [`TransportVelocity::extra_stress`], adds the
/// extra-stress force to [`Force`].
#[allow(clippy::too_many_arguments)]
pub fn transport_velocity<D: Dim>(
    params: Res<TransportVelocity>,
    list: Res<NeighbourList<D>>,
    kernel: Res<SmoothingKernel>,
    clock: Res<Clock>,
    mut difference: ResMut<TransportVelocityDifference<D>>,
    mut work_done: ResMut<ShiftingWork>,
    mut fluid: Query<
        (
            &DenseIndex,
            &Volume,
            &Mass,
            &Density,
            &Velocity<D>,
            &mut Force<D>,
        ),
        With<Fluid>,
    >,
    walls: super::WallVolumes,
    mut scratch: Local<TransportScratch<D>>,
) {
    let TransportScratch {
        vol,
        mass,
        momentum,
        sums,
        stress,
        power,
    } = &mut *scratch;
    let n = list.len();
    super::gather_volumes(vol, n, fluid.iter().map(|(d, v, ..)| (d.0, v.0)), &walls);
    // Walls keep mass 0 here: they have no transport velocity.
    gather(mass, n, fluid.iter().map(|(d, _, m, ..)| (d.0, m.0)));
    with_kernel!(kernel.kind, K => background_sums::<D, K>(&list, kernel.h, vol, sums));
    let half_step = 0.5 * clock.dt * params.background_pressure;
    let values = &mut difference.values;
    values.clear();
    values.extend(sums.iter().zip(mass.iter()).map(|(&s, &m)| {
        if m > 0.0 {
            s * (half_step / m)
        } else {
            D::Vector::ZERO
        }
    }));
    if !params.extra_stress {
        return;
    }
    gather(
        momentum,
        n,
        fluid.iter().map(|(d, _, _, rho, u, _)| (d.0, u.0 * rho.0)),
    );
    with_kernel!(kernel.kind, K => extra_stress_sums::<D, K>(&list, kernel.h, vol, momentum, values, stress));
    power.clear();
    power.resize(n, 0.0);
    for (d, _, _, _, u, mut f) in &mut fluid {
        let i = d.0 as usize;
        f.0 += stress[i];
        power[i] = u.0.dot(stress[i]);
    }
    work_done.kinetic += clock.dt * owned_sum(&list, power);
}

/// Moves the fluid particles by `dr = dt (u~ - u)` after the closing kick (the rest of the
/// drift with the transport velocity) and records the shift's compression work.
#[allow(clippy::too_many_arguments)]
pub fn transport_shift<D: Dim>(
    list: Res<NeighbourList<D>>,
    kernel: Res<SmoothingKernel>,
    clock: Res<Clock>,
    domain: Res<Domain<D>>,
    density_form: Option<Res<DensityForm>>,
    difference: Res<TransportVelocityDifference<D>>,
    mut work_done: ResMut<ShiftingWork>,
    mut fluid: Query<(&DenseIndex, &Volume, &Pressure, &mut Position<D>), With<Fluid>>,
    mut scratch: Local<(Vec<D::Vector>, Vec<f64>, Vec<f64>)>,
) {
    if difference.values.len() != list.len() {
        // No force evaluation on this list (e.g. the system was added without
        // `transport_velocity`): nothing to shift by.
        return;
    }
    let (delta, pv2, work) = &mut *scratch;
    delta.clear();
    delta.extend(difference.values.iter().map(|&d| d * clock.dt));
    if matches!(density_form.as_deref(), None | Some(DensityForm::Summation)) {
        gather(
            pv2,
            list.len(),
            fluid.iter().map(|(d, v, p, _)| (d.0, p.0 * v.0 * v.0)),
        );
        with_kernel!(kernel.kind, K => compression_work::<D, K>(&list, kernel.h, pv2, delta, work));
        work_done.mechanical += owned_sum(&list, work);
    }
    let delta = &*delta;
    crate::for_each_particle!(fluid, |d, _, _, mut r| r.0 =
        domain.wrap(r.0 + delta[d.0 as usize]));
}

impl<D: Dim> SphPlugin<D> for TransportVelocity {
    fn name(&self) -> &'static str {
        "transport_velocity_adami2013"
    }
    fn pair_lists(&self, _scene: &Scene<'_, D>) -> PairLists {
        PairLists::FULL.because("the transport velocity's pair sums have full-list passes only")
    }
    super::shifting_plugin_methods!();
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        require_non_negative(
            "TransportVelocity::background_pressure",
            self.background_pressure,
        )?;
        super::add_velocity_shift(sim, *self, transport_velocity::<D>);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dim::D2;
    use crate::error::SphError;
    use crate::kernel::WendlandC2;
    use crate::neighbours::find_neighbours;
    use crate::systems::density::summation_density;
    use crate::systems::pressure::clear_forces;
    use crate::systems::shifting::velocity_tests::{
        evaluate_and_shift, max_velocity_difference, spread_before_and_after, with_velocity_shift,
    };
    use crate::testing::LatticeWorld;
    use bevy_ecs::system::RunSystemOnce;
    use glam::DVec2;
    use std::f64::consts::PI;

    /// A [`LatticeWorld`] with the formulation's resources (rho0 = 1000 kg/m^2).
    fn with_transport(world: World, background_pressure: f64, dt: f64) -> World {
        let params = TransportVelocity {
            background_pressure,
            extra_stress: true,
        };
        with_velocity_shift(world, params, dt)
    }

    /// On a periodic lattice `sum_j (V_i^2 + V_j^2) F r_ij` vanishes by symmetry: no transport
    /// velocity, no extra stress, no shift, whatever the flow.
    #[test]
    fn a_lattice_is_a_fixed_point() {
        let world = LatticeWorld::<D2>::new([12, 12], 0.1, 1.5)
            .velocity(|r| DVec2::new((2.0 * PI * r.y / 1.2).sin(), 0.3))
            .build();
        let mut world = with_transport(world, 1e4, 0.01);
        let before: Vec<DVec2> = world
            .query::<&Position<D2>>()
            .iter(&world)
            .map(|p| p.0)
            .collect();
        evaluate_and_shift(&mut world, transport_velocity::<D2>);
        let du = max_velocity_difference(&world);
        // Round-off of sums of O(1e-3) m/s terms (the scale of one pair's share).
        assert!(du < 1e-12, "max |u~ - u| = {du:e}");
        for (p, q) in world.query::<&Position<D2>>().iter(&world).zip(before) {
            assert!((p.0 - q).length() < 1e-12, "{} moved from {q}", p.0);
        }
        for f in world.query::<&Force<D2>>().iter(&world) {
            assert!(f.0.length() < 1e-9, "extra stress {} on a lattice", f.0);
        }
    }

    /// The background pressure pushes a disordered arrangement towards a uniform one: the
    /// spread of summation density falls (shift `dt^2 p_b / rho ~ 0.04 h^2` per step).
    #[test]
    fn the_background_pressure_reduces_disorder() {
        let world = LatticeWorld::<D2>::new([16, 16], 0.1, 1.5)
            .perturbed(0.35, 7)
            .build();
        let mut world = with_transport(world, 1e4, 0.01);
        let (before, after) = spread_before_and_after(&mut world, transport_velocity::<D2>);
        assert!(
            after < 0.5 * before,
            "density spread {before:.3e} -> {after:.3e}"
        );
    }

    /// The extra stress is antisymmetric in each pair: on a disordered arrangement with a
    /// flow it changes no particle's momentum sum, to round-off of the largest force.
    #[test]
    fn the_extra_stress_keeps_momentum() {
        let world = LatticeWorld::<D2>::new([14, 14], 0.1, 1.5)
            .perturbed(0.3, 11)
            .velocity(|r| DVec2::new((5.0 * r.y).sin() + 0.2, (4.0 * r.x).cos()))
            .build();
        let mut world = with_transport(world, 1e4, 0.01);
        world.run_system_once(find_neighbours::<D2>).unwrap();
        world.run_system_once(summation_density::<D2>).unwrap();
        world.run_system_once(clear_forces::<D2>).unwrap();
        world.run_system_once(transport_velocity::<D2>).unwrap();
        let forces: Vec<DVec2> = world
            .query::<&Force<D2>>()
            .iter(&world)
            .map(|f| f.0)
            .collect();
        let largest = forces.iter().map(|f| f.length()).fold(0.0, f64::max);
        let total: DVec2 = forces.iter().sum();
        assert!(largest > 0.0);
        assert!(
            total.length() < 1e-12 * largest * forces.len() as f64,
            "sum {total} of forces up to {largest:e}"
        );
        // The work recorded is the extra stress's power times dt (these forces are the
        // extra stress alone: cleared before), to round-off of the sum.
        let (mut power, mut scale) = (0.0, 0.0);
        for (u, f) in world.query::<(&Velocity<D2>, &Force<D2>)>().iter(&world) {
            power += u.0.dot(f.0);
            scale += u.0.length() * f.0.length();
        }
        let work = world.resource::<ShiftingWork>().kinetic;
        assert!(
            power.abs() > 1e-6 * scale,
            "a flow the stress does work on: {power}"
        );
        assert!(
            (work - 0.01 * power).abs() <= 1e-12 * 0.01 * scale,
            "recorded work {work}, dt sum u.f = {}",
            0.01 * power
        );
    }

    /// The pair sum is `V_i div A` of `A = g (x) d`: for `g = (sin 2 pi x, 0)` and a uniform
    /// `d = (d0, 0)` on a periodic lattice, `div A = 2 pi d0 cos 2 pi x`, and the kernel's
    /// smoothing error, `O((k h)^2)` at fixed h/dx, falls 4x when the spacing halves.
    #[test]
    fn the_extra_stress_is_the_divergence_of_a_at_second_order() {
        let error = |n: usize| {
            let dx = 1.0 / n as f64;
            let mut world = LatticeWorld::<D2>::new([n, n], dx, 2.0).build();
            world.run_system_once(find_neighbours::<D2>).unwrap();
            let list = world.resource::<NeighbourList<D2>>();
            let vol = vec![dx * dx; list.len()];
            let g: Vec<DVec2> = list
                .positions
                .iter()
                .map(|r| DVec2::new((2.0 * PI * r.x).sin(), 0.0))
                .collect();
            let d0 = 0.1;
            let d = vec![DVec2::new(d0, 0.0); list.len()];
            let mut out = Vec::new();
            extra_stress_sums::<D2, WendlandC2>(list, 2.0 * dx, &vol, &g, &d, &mut out);
            list.positions
                .iter()
                .zip(&out)
                .map(|(r, f)| {
                    let exact = DVec2::new(2.0 * PI * d0 * (2.0 * PI * r.x).cos(), 0.0);
                    (*f / (dx * dx) - exact).length() / (2.0 * PI * d0)
                })
                .fold(0.0, f64::max)
        };
        let (coarse, fine) = (error(20), error(40));
        let order = (coarse / fine).log2();
        eprintln!("max relative error {coarse:.3e} -> {fine:.3e}, order {order:.3}");
        assert!(coarse < 0.1, "{coarse}");
        assert!((order - 2.0).abs() < 0.2, "order {order}");
    }

    #[test]
    fn a_negative_background_pressure_is_refused() {
        let result = Simulation::<D2>::builder()
            .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
            .kernel(crate::kernel::KernelKind::WendlandC2, 0.1)
            .eos(crate::systems::eos::WeaklyCompressible::linear(1.0, 10.0))
            .add_plugin(TransportVelocity {
                background_pressure: -1.0,
                extra_stress: true,
            })
            .build();
        match result {
            Err(SphError::InvalidParameter { value, .. }) => assert_eq!(value, -1.0),
            Err(other) => panic!("another error: {other}"),
            Ok(_) => panic!("a negative background pressure was accepted"),
        }
    }
}
