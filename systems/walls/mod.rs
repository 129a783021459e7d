//! Solid walls: fixed layers of [`Wall`](crate::components::Wall) particles that complete
//! the kernel support of the fluid near a boundary.
//!
//! - [`adami2012`]: the generalised wall boundary condition of Adami, Hu & Adams (2012):
//!   wall pressure extrapolated from the fluid with the body force, wall velocity mirrored
//!   for no-slip; [`adami2012::move_walls`] moves walls with their prescribed velocity.
//! - [`penetration`]: fluid particles inside a wall found every step, an error by default or
//!   put back on the surface and counted.
//! - [`motion`]: wall bodies in prescribed rigid motion (shaken, pitching, rotating), with
//!   the wall acceleration of eq. 27.
//! - [`work`]: the work walls do on the fluid, so that the energy balance closes with walls.
//!
//! How walls enter the other systems (each only when the scene has walls):
//! - neighbours: walls are in the list, flagged by `NeighbourList::wall`;
//! - summation density (II.13): walls count in `sum_j W_ij` like fluid particles, which is
//!   why a wall needs as many layers as the kernel support is wide;
//! - pressure (II.19): `(p_w V_w^2 + p_i V_i^2) F(r_iw) r_iw`, with the wall's constant
//!   volume `V_w` and extrapolated `p_w`; the wall itself is not pushed;
//! - dissipation: the pair force with the wall's [`WallSlipVelocity`]
//!   (no-slip), or no wall pairs at all (free-slip). The fluid particle gets the whole pair's
//!   heating measured in the wall's frame, `-(u_i - u_w) . Q_iw`, so a fixed wall's friction
//!   turns kinetic energy into heat without loss.

pub mod adami2012;
pub mod motion;
pub mod penetration;
pub mod work;

use crate::components::{Pressure, WallSlipVelocity};
use crate::dim::Dim;
use crate::error::SphResult;
use crate::output::RunMetadata;
use crate::plugin::{Family, PairLists, Scene, SphPlugin};

use crate::schedule::SphSystems;
use crate::simulation::Simulation;
use crate::systems::decomposition::refresh_wall_ghosts;
use bevy_ecs::prelude::Resource;

/// The wall treatment of Adami, Hu & Adams (2012): the boundary as a resource,
/// [`adami2012::move_walls`] in the Drift set (after the fluid's drift),
/// [`penetration::wall_penetration`] in the Neighbours set (after the search),
/// [`adami2012::extrapolate_walls`] and [`work::wall_pressure_power`] in the Walls set and
/// [`work::accumulate_wall_work`] in the Kick set.
impl<D: Dim> SphPlugin<D> for WallBoundary {
    fn name(&self) -> &'static str {
        "walls_adami2012"
    }
    fn pair_lists(&self, _scene: &Scene<'_, D>) -> PairLists {
        PairLists::FULL_EXACT
            .because("the wall layers and the extrapolation are sized by the kernel support")
    }
    fn family(&self) -> Option<Family> {
        Some(Family::of::<WallsFamily>())
    }
    /// Walls do work on the fluid (a moving wall; the extrapolated wall pressure), and the
    /// plugin accounts for it in [`work::WallWork`]: the balance `E - W_walls` is checked.
    fn conserves_energy(&self) -> bool {
        true
    }
    /// The surface velocity of sliding walls (`surface_vx, surface_vy[, surface_vz]`, m/s,
    /// null elsewhere), so that a restart keeps a lid sliding.
    fn columns(&self, columns: &mut crate::output::ParticleColumns) {
        use crate::dim::Vector;
        for (k, name) in ["surface_vx", "surface_vy", "surface_vz"]
            .into_iter()
            .take(D::N)
            .enumerate()
        {
            columns
                .add_f64::<crate::components::SurfaceVelocity<D>>(name, "m/s", move |s| s.0.get(k));
        }
    }
    /// Per step: the fluid particles found inside a wall, those put back on its surface, and
    /// the deepest of them (m), over every rank.
    fn diagnostics_columns(&self) -> &'static [crate::systems::diagnostics::DiagnosticsColumn] {
        &penetration::PENETRATION_COLUMNS
    }
    fn describe(&self, m: &mut RunMetadata) {
        m.set("walls", self.slip.name());
        m.set("wall_penetration", format!("{:?}", self.penetration));
    }
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        sim.world_mut().insert_resource(*self);
        sim.world_mut()
            .insert_resource(penetration::WallPenetrationCount::default());
        sim.world_mut().init_resource::<work::WallWork>();
        sim.add_system(SphSystems::Drift, adami2012::move_walls::<D>)
            .add_system(SphSystems::Neighbours, penetration::wall_penetration::<D>)
            .add_system(SphSystems::Walls, adami2012::extrapolate_walls::<D>)
            // A distributed run: each rank extrapolates the walls it owns, and its wall
            // ghosts take their owners' values (nothing without a decomposition).
            .add_system(SphSystems::Walls, refresh_wall_ghosts::<Pressure>)
            .add_system(
                SphSystems::Walls,
                refresh_wall_ghosts::<WallSlipVelocity<D>>,
            )
            .add_system(SphSystems::Walls, work::wall_pressure_power::<D>)
            .add_system(SphSystems::BodyForces, work::reduce_wall_power)
            .add_system(SphSystems::Kick, work::accumulate_wall_work)
            .add_system(SphSystems::Kick, penetration::report_penetration);
        Ok(())
    }
}

/// How wall particles act on the fluid's dissipation term.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq)]
pub enum WallSlip {
    /// No-slip: the wall shows the fluid the mirrored velocity `2 u_w - u~_w` (Adami, Hu &
    /// Adams 2012), so the fluid's velocity goes to `u_w` at the wall surface.
    #[default]
    NoSlip,
    /// Free-slip: walls take no part in the dissipation term (no shear stress at the wall);
    /// pressure still keeps the fluid out.
    FreeSlip,
}

impl WallSlip {
    /// Name, for metadata.
    pub fn name(self) -> &'static str {
        match self {
            WallSlip::NoSlip => "no-slip",
            WallSlip::FreeSlip => "free-slip",
        }
    }
}

/// The wall treatment of a scene with [`Wall`](crate::components::Wall) particles: the
/// generalised wall boundary condition of Adami, Hu & Adams (2012), see `systems::walls`.
#[derive(Resource, Copy, Clone, Debug, Default, PartialEq)]
pub struct WallBoundary {
    /// Velocity condition for the dissipation term.
    pub slip: WallSlip,
    /// What a fluid particle found inside a wall does to the run (default: an error).
    pub penetration: crate::systems::walls::penetration::WallPenetration,
}

/// The wall-treatment family (a scene holds at most one plugin of it): the marker of
/// [`Family::of`](crate::plugin::Family::of).
pub enum WallsFamily {}
