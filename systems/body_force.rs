//! Body force: adds `m_i f_i` (N) of II.19 for a uniform [`BodyForce`] `f` (m/s^2), e.g.
//! gravity. Its potential `U = -f . r` enters the energy diagnostics (II.7).

use crate::components::{Fluid, Force, Mass};
use crate::dim::Dim;
use crate::resources::BodyForce;
use bevy_ecs::prelude::*;

/// Adds `m_i f` to [`Force`].
pub fn body_force<D: Dim>(
    f: Res<BodyForce<D>>,
    mut particles: Query<(&Mass, &mut Force<D>), With<Fluid>>,
) {
    let g = f.0;
    for (m, mut force) in &mut particles {
        force.0 += g * m.0;
    }
}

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
