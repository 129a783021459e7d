//! Particle shifting (opt-in), one file per method:
//!
//! - [`lind2012`]: Fickian shifting (Lind et al. 2012) with the diffusion coefficient of
//!   Skillen et al. (2013) and the anti-clumping term of Sun et al. (2017).
//! - [`adami2013`]: the transport-velocity formulation (Adami, Hu & Adams 2013): a background
//!   pressure drives the transport velocity, and the extra stress of the advection with it
//!   enters the momentum equation.
//! - [`sun2019`]: consistent shifting (Sun et al. 2019): the delta-plus shift as a velocity,
//!   with the convective terms of the extra motion in the momentum equation.

pub mod adami2013;
pub mod lind2012;
pub mod sun2019;

pub use adami2013::{TransportVelocity, transport_shift, transport_velocity};
pub use lind2012::{ParticleShifting, ShiftingWork, shift_particles};
pub use sun2019::{ConsistentShifting, consistent_shift_velocity};

use crate::dim::Dim;
use crate::error::SphResult;
use crate::output::RunMetadata;
use crate::plugin::{Family, SphPlugin};
use crate::schedule::SphSystems;
use crate::simulation::Simulation;

/// Shifting as a plugin: the parameters as a resource and [`shift_particles`] in the
/// Shifting set.
impl<D: Dim> SphPlugin<D> for ParticleShifting {
    fn name(&self) -> &'static str {
        "shifting_lind2012"
    }
    fn family(&self) -> Option<Family> {
        Some(Family::of::<ShiftingFamily>())
    }
    /// The shift moves particles without a force: not conservative.
    fn conserves_energy(&self) -> bool {
        false
    }
    fn describe(&self, m: &mut RunMetadata) {
        m.set("shifting", format!("{self:?}"));
    }
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        sim.world_mut().insert_resource(*self);
        sim.world_mut().init_resource::<ShiftingWork>();
        sim.add_system(SphSystems::Shifting, shift_particles::<D>);
        Ok(())
    }
}

/// The shifting family (a scene holds at most one plugin of it): the marker of
/// [`Family::of`](crate::plugin::Family::of).
pub enum ShiftingFamily {}
