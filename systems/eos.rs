//! Equation of state: `p_i = rho_i^2 de/drho |_s` (II.3) and `T_i = de/ds |_rho` (II.4) from
//! the scene's [`Eos`].

use crate::components::{Density, Entropy, Fluid, Pressure, Temperature};
use crate::eos::Eos;
use bevy_ecs::prelude::*;

/// What the EOS pass found that the time-step control needs.
#[derive(Resource, Copy, Clone, Debug, Default, PartialEq)]
pub struct EosSummary {
    /// Largest isentropic sound speed over the particles (m/s).
    pub max_sound_speed: f64,
}

/// Writes [`Pressure`] and [`Temperature`] from [`Density`] and [`Entropy`].
pub fn equation_of_state(
    eos: Res<Eos>,
    mut summary: ResMut<EosSummary>,
    mut particles: Query<(&Density, &Entropy, &mut Pressure, &mut Temperature), With<Fluid>>,
) {
    let mut c_max = 0.0f64;
    for (rho, s, mut p, mut t) in &mut particles {
        let st = eos.state(rho.0, s.0);
        p.0 = st.pressure;
        t.0 = st.temperature;
        c_max = c_max.max(st.sound_speed);
    }
    summary.max_sound_speed = c_max;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dim::D2;
    use crate::eos::{EquationOfState, IdealGas};
    use crate::testing::LatticeWorld;
    use bevy_ecs::system::RunSystemOnce;

    #[test]
    fn writes_the_eos_state_per_particle() {
        let mut world = LatticeWorld::<D2>::new([3, 3], 0.1, 1.3).build();
        let gas = IdealGas::new(1.4, 717.5, 1.2, 2.15e5, 0.0);
        world.insert_resource(Eos::new(gas));
        let mut k = 0.0;
        for (mut rho, mut s) in world
            .query::<(&mut Density, &mut Entropy)>()
            .iter_mut(&mut world)
        {
            rho.0 = 1.2 * (1.0 + 0.01 * k);
            s.0 = 3.0 * k;
            k += 1.0;
        }
        world.run_system_once(equation_of_state).unwrap();
        let mut c_max = 0.0f64;
        for (rho, s, p, t) in world
            .query::<(&Density, &Entropy, &Pressure, &Temperature)>()
            .iter(&world)
        {
            let st = gas.state(rho.0, s.0);
            assert_eq!((p.0, t.0), (st.pressure, st.temperature));
            c_max = c_max.max(st.sound_speed);
        }
        assert_eq!(world.resource::<EosSummary>().max_sound_speed, c_max);
    }
}
