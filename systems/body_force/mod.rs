//! Body force: adds `m_i f_i` (N) of II.19 for a uniform [`BodyForce`] `f` (m/s^2), e.g.
//! gravity. Its potential `U = -f . r` enters the energy diagnostics (II.7).

use crate::components::{Fluid, Force, Mass};
use crate::dim::{Dim, Vector};
use crate::error::{SphError, SphResult};
use crate::output::RunMetadata;
use crate::plugin::{Family, Scene, SphPlugin};

use crate::schedule::SphSystems;
use crate::simulation::Simulation;
use bevy_ecs::prelude::*;

/// A uniform body force: the force as a resource (its potential enters the energy
/// diagnostics) and [`body_force`] in the BodyForces set. Other forces, a user's included,
/// go in the same set after it and accumulate into [`Force`] in the order they were added.
impl<D: Dim> SphPlugin<D> for BodyForce<D> {
    fn name(&self) -> &'static str {
        "body_force"
    }
    fn family(&self) -> Option<Family> {
        Some(Family::of::<BodyForceFamily>())
    }
    fn validate(&self, _scene: &Scene<'_, D>) -> SphResult<()> {
        if !self.0.is_finite() {
            return Err(SphError::InvalidParameter {
                name: "body_force",
                value: f64::NAN,
                reason: "must be finite",
            });
        }
        Ok(())
    }
    fn describe(&self, m: &mut RunMetadata) {
        let v: Vec<f64> = (0..D::N).map(|k| self.0.get(k)).collect();
        m.set("body_force", format!("{v:?}"));
    }
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        sim.world_mut().insert_resource(*self);
        sim.add_system(SphSystems::BodyForces, body_force::<D>);
        Ok(())
    }
}

/// Adds `m_i f` to [`Force`].
pub fn body_force<D: Dim>(
    f: Res<BodyForce<D>>,
    mut particles: Query<(&Mass, &mut Force<D>), With<Fluid>>,
) {
    let g = f.0;
    crate::for_each_particle!(particles, |m, mut force| force.0 += g * m.0);
}

/// A uniform body force per unit mass `f` (m/s^2), e.g. gravity; its potential is
/// `U(r) = -f . r` (II.7).
#[derive(Resource, Copy, Clone, Debug, Default, PartialEq)]
pub struct BodyForce<D: Dim>(pub D::Vector);

/// The body-force family (a scene holds at most one plugin of it): the marker of
/// [`Family::of`](crate::plugin::Family::of).
pub enum BodyForceFamily {}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dim::D3;
    use crate::testing::LatticeWorld;
    use bevy_ecs::system::RunSystemOnce;
    use glam::DVec3;

    #[test]
    fn adds_weight() {
        let mut world = LatticeWorld::<D3>::new([2, 2, 2], 0.1, 1.3)
            .rho0(1000.0)
            .build();
        world.insert_resource(BodyForce::<D3>(DVec3::new(0.0, 0.0, -9.81)));
        for mut f in world.query::<&mut Force<D3>>().iter_mut(&mut world) {
            f.0 = DVec3::X;
        }
        world.run_system_once(body_force::<D3>).unwrap();
        for (m, f) in world.query::<(&Mass, &Force<D3>)>().iter(&world) {
            assert_eq!(f.0, DVec3::new(1.0, 0.0, -9.81 * m.0));
        }
    }
}
