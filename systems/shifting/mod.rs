//! Particle shifting (opt-in), one file per method:
//!
//! - [`lind2012`]: Fickian shifting (Lind et al. 2012) with the diffusion coefficient of
//!   Skillen et al. (2013) and the anti-clumping term of Sun et al. (2017).
//! - [`adami2013`]: the transport-velocity formulation (Adami, Hu & Adams 2013): a background
//!   pressure drives the transport velocity, and the extra stress of the advection with it
//!   enters the momentum equation.
//! - [`sun2019`]: consistent shifting (Sun et al. 2019): the delta-plus shift as a velocity,
//!   with the convective terms of the extra motion in the momentum equation.

/// The plugin methods every shifting method shares, written once: its family (one shifting
/// method per scene), its work term [`SHIFTING_WORK`], the energy check off and the method's
/// parameters in the run metadata (key `shifting`).
///
/// The work term holds the shift's compression energy to first order in the shift only,
/// which a disordered start exceeds (a perturbed box: 0.17 of the initial kinetic energy
/// unaccounted in the first step): hence `conserves_energy() == false`.
macro_rules! shifting_plugin_methods {
    () => {
        /// One of the shifting methods: it takes the place of another.
        fn family(&self) -> Option<$crate::plugin::Family> {
            Some($crate::plugin::Family::of::<
                $crate::systems::shifting::ShiftingFamily,
            >())
        }
        /// The shift moves particles without a force: the energy it adds (a velocity
        /// form's extra motion included) is a work term.
        fn work_terms(&self) -> &'static [&'static str] {
            &[$crate::systems::shifting::SHIFTING_WORK]
        }
        /// Its work is held to first order in the shift only: the energy check stays off.
        fn conserves_energy(&self) -> bool {
            false
        }
        fn describe(&self, m: &mut $crate::output::RunMetadata) {
            m.set("shifting", format!("{self:?}"));
        }
    };
}
pub(crate) use shifting_plugin_methods;

pub mod adami2013;
pub mod lind2012;
pub mod sun2019;

pub use adami2013::{TransportVelocity, transport_shift, transport_velocity};
pub use lind2012::{ParticleShifting, ShiftingWork, shift_particles};
pub use sun2019::{ConsistentShifting, consistent_shift_velocity};

use crate::dim::Dim;
use crate::error::SphResult;
use crate::plugin::SphPlugin;
use crate::schedule::SphSystems;
use crate::simulation::Simulation;
use crate::systems::diagnostics::ExternalWork;
use bevy_ecs::prelude::*;

/// Shifting as a plugin: the parameters as a resource and [`shift_particles`] in the
/// Shifting set.
impl<D: Dim> SphPlugin<D> for ParticleShifting {
    fn name(&self) -> &'static str {
        "shifting_lind2012"
    }
    shifting_plugin_methods!();
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        sim.world_mut().insert_resource(*self);
        sim.world_mut().init_resource::<ShiftingWork>();
        sim.add_system(SphSystems::Shifting, shift_particles::<D>)
            .add_system(SphSystems::Timestep, account_shifting_work);
        Ok(())
    }
}

/// The shifting family (a scene holds at most one plugin of it): the marker of
/// [`Family::of`](crate::plugin::Family::of).
pub enum ShiftingFamily {}

/// The work term of every shifting method ([`ExternalWork`], column `work_shifting`): the
/// energy the shift has put into the fluid, [`ShiftingWork::total`].
pub const SHIFTING_WORK: &str = "shifting";

/// Adds this step's increase of [`ShiftingWork`] to the work term [`SHIFTING_WORK`]: the
/// diagnostics' `work_shifting`, so that `total - work_shifting` is the balance of a shifted
/// run. In the Timestep set, after the shift.
pub fn account_shifting_work(
    work: Res<ShiftingWork>,
    mut external: ResMut<ExternalWork>,
    mut accounted: Local<f64>,
    mut status: ResMut<crate::schedule::RunStatus>,
) {
    let total = work.total();
    if let Err(e) = external.add(SHIFTING_WORK, total - *accounted) {
        status.fail(e);
    }
    *accounted = total;
}

/// The wall particles' volumes, which the velocity forms' pair sums read beside the fluid's.
pub type WallVolumes<'w, 's> = Query<
    'w,
    's,
    (
        &'static crate::components::DenseIndex,
        &'static crate::components::Volume,
    ),
    (
        With<crate::components::Wall>,
        Without<crate::components::Fluid>,
    ),
>;

/// `V` of the fluid (`(dense index, V)` pairs) and of the walls into `vol`, in list order
/// (m^n).
fn gather_volumes(
    vol: &mut Vec<f64>,
    n: usize,
    fluid: impl Iterator<Item = (u32, f64)>,
    walls: &WallVolumes,
) {
    let walls = walls.iter().map(|(d, v)| (d.0, v.0));
    crate::systems::gather(vol, n, fluid.chain(walls));
}

/// What the two velocity forms of shifting ([`TransportVelocity`], [`ConsistentShifting`])
/// add alike: their parameters as a resource, the shifting work and the velocity difference
/// they record, `velocity` (the method's pair system) in the Pressure set and
/// [`transport_shift`] in the Shifting set.
fn add_velocity_shift<D: Dim, R: Resource + Copy, M, N>(
    sim: &mut Simulation<D>,
    params: R,
    velocity: impl IntoScheduleConfigs<bevy_ecs::system::ScheduleSystem, M>
    + bevy_ecs::schedule::IntoSystemSet<N>
    + Copy,
) {
    let world = sim.world_mut();
    world.insert_resource(params);
    world.init_resource::<ShiftingWork>();
    world.init_resource::<adami2013::TransportVelocityDifference<D>>();
    sim.add_system(SphSystems::Pressure, velocity);
    sim.add_system(SphSystems::Shifting, transport_shift::<D>)
        .add_system(SphSystems::Timestep, account_shifting_work);
}

/// The set-ups the velocity forms' tests share.
#[cfg(test)]
mod velocity_tests {
    use super::adami2013::TransportVelocityDifference;
    use super::*;
    use crate::clock::Clock;
    use crate::dim::D2;
    use crate::neighbours::find_neighbours;
    use crate::systems::density::summation_density;
    use crate::systems::pressure::clear_forces;
    use bevy_ecs::system::RunSystemOnce;

    /// Puts a velocity form's parameters and what it records into a lattice world (rho0 =
    /// 1000 kg/m^2), with the step `dt` (s).
    pub(crate) fn with_velocity_shift<R: Resource>(mut world: World, params: R, dt: f64) -> World {
        world.insert_resource(params);
        world.init_resource::<ShiftingWork>();
        world.init_resource::<TransportVelocityDifference<D2>>();
        world.resource_mut::<Clock>().dt = dt;
        world
    }

    /// One force evaluation's share of the method (`velocity`, its pair system), then the
    /// shift.
    pub(crate) fn evaluate_and_shift<M>(
        world: &mut World,
        velocity: impl IntoSystem<(), (), M> + Copy,
    ) {
        world.run_system_once(find_neighbours::<D2>).unwrap();
        world.run_system_once(summation_density::<D2>).unwrap();
        world.run_system_once(clear_forces::<D2>).unwrap();
        world.run_system_once(velocity).unwrap();
        world.run_system_once(transport_shift::<D2>).unwrap();
    }

    /// 20 steps of [`evaluate_and_shift`] with `velocity`: returns the relative spread of
    /// summation density before and after.
    pub(crate) fn spread_before_and_after<M>(
        world: &mut World,
        velocity: impl IntoSystem<(), (), M> + Copy,
    ) -> (f64, f64) {
        use super::lind2012::tests::density_spread;
        let before = density_spread(world);
        for _ in 0..20 {
            evaluate_and_shift(world, velocity);
        }
        (before, density_spread(world))
    }

    /// The largest `|u~ - u|` the method recorded (m/s).
    pub(crate) fn max_velocity_difference(world: &World) -> f64 {
        world
            .resource::<TransportVelocityDifference<D2>>()
            .values
            .iter()
            .map(|d| d.length())
            .fold(0.0, f64::max)
    }
}
