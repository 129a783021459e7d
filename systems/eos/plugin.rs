//! Equation of state: `p_i = rho_i^2 de/drho |_s` (II.3) and `T_i = de/ds |_rho` (II.4) from
//! the scene's equation of state ([`crate::systems::eos`]).
//!
//! [`EosPlugin`] puts the equation of state `E` into the World twice: as itself, read by
//! [`equation_of_state::<E>`](equation_of_state), which calls
//! [`EquationOfState::pressures_and_temperatures`] statically, 64 particles at a time, and
//! boxed as [`Eos`], for the per-step uses that dispatch dynamically once per call or per
//! block (reference density, sound speed, the energy diagnostics). A new equation of state is a type implementing
//! [`EquationOfState`] and `Resource`, in any crate.

use crate::components::{Density, Entropy, Fluid, Ghost, Pressure, Temperature};
use crate::dim::Dim;
use crate::error::SphResult;
use crate::output::RunMetadata;
use crate::plugin::{Family, Scene, SphPlugin};
use crate::schedule::SphSystems;
use crate::simulation::{RefreshAfter, Simulation};
use crate::systems::PARTICLE_CHUNK as CHUNK;
use crate::systems::eos::{Eos, EquationOfState};
use bevy_ecs::prelude::*;
use rayon::prelude::*;

/// The equation-of-state plugin: `E` (as itself and as [`Eos`]) and
/// [`equation_of_state::<E>`](equation_of_state) in the Eos set.
#[derive(Copy, Clone, Debug)]
pub struct EosPlugin<E>(pub E);

impl<D: Dim, E: EquationOfState + Resource + Clone> SphPlugin<D> for EosPlugin<E> {
    fn name(&self) -> &'static str {
        "eos"
    }
    fn family(&self) -> Option<Family> {
        Some(Family::of::<crate::systems::eos::EosFamily>())
    }
    fn validate(&self, _scene: &Scene<'_, D>) -> SphResult<()> {
        for (name, value) in [
            ("eos reference density", self.0.reference_density()),
            ("eos reference sound speed", self.0.reference_sound_speed()),
        ] {
            crate::error::require_positive(name, value)?;
        }
        Ok(())
    }
    fn describe(&self, m: &mut RunMetadata) {
        m.set("eos", self.0.describe());
        m.set(
            "internal_energy_reference",
            format!("{:e}", self.0.reference_energy()),
        );
    }
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        sim.world_mut().insert_resource(Eos::new(self.0.clone()));
        sim.world_mut().insert_resource(self.0.clone());
        sim.add_system(SphSystems::Eos, equation_of_state::<E>);
        // The pressures and temperatures of a restored state, from its density and entropy.
        sim.on_refresh(
            RefreshAfter::FailedStep,
            SphSystems::Eos,
            "equation of state",
            |sim| sim.run_once(equation_of_state::<Eos>),
        );
        Ok(())
    }
}

/// What the EOS pass found that the time-step control needs.
#[derive(Resource, Copy, Clone, Debug, Default, PartialEq)]
pub struct EosSummary {
    /// Largest isentropic sound speed over the particles this rank owns (m/s; ghosts of a
    /// distributed run left out: the time step reduces it over the ranks).
    pub max_sound_speed: f64,
}

/// Writes [`Pressure`] and [`Temperature`] from [`Density`] and [`Entropy`] with the
/// equation of state `E` (static dispatch; `E = Eos` for the boxed one).
pub fn equation_of_state<E: EquationOfState + Resource>(
    eos: Res<E>,
    mut summary: ResMut<EosSummary>,
    mut particles: Query<
        (&Density, &Entropy, &mut Pressure, &mut Temperature),
        (With<Fluid>, Without<Ghost>),
    >,
    mut ghosts: Query<(&Density, &Entropy, &mut Pressure, &mut Temperature), With<Ghost>>,
) {
    let eos = &*eos;
    // Through stack blocks: one call of `pressures_and_temperatures` per BLOCK particles (its
    // exponentials in vector code; one dynamic call per block through the boxed `Eos`).
    const BLOCK: usize = 64;
    let blocks = |rho: &[Density], s: &[Entropy], p: &mut [Pressure], t: &mut [Temperature]| {
        let mut c = 0.0f64;
        let (mut rb, mut sb, mut pb, mut tb) =
            ([0.0; BLOCK], [0.0; BLOCK], [0.0; BLOCK], [0.0; BLOCK]);
        for (((rho, s), p), t) in rho
            .chunks(BLOCK)
            .zip(s.chunks(BLOCK))
            .zip(p.chunks_mut(BLOCK))
            .zip(t.chunks_mut(BLOCK))
        {
            let len = rho.len();
            for ((r, s), (rho, sk)) in rb.iter_mut().zip(sb.iter_mut()).zip(rho.iter().zip(s)) {
                (*r, *s) = (rho.0, sk.0);
            }
            c = c.max(eos.pressures_and_temperatures(
                &rb[..len],
                &sb[..len],
                &mut pb[..len],
                &mut tb[..len],
            ));
            for ((p, t), (&pk, &tk)) in p.iter_mut().zip(t.iter_mut()).zip(pb.iter().zip(&tb)) {
                (p.0, t.0) = (pk, tk);
            }
        }
        c
    };
    let one = |rho: &Density, s: &Entropy, p: &mut Pressure, t: &mut Temperature| {
        let st = eos.state(rho.0, s.0);
        p.0 = st.pressure;
        t.0 = st.temperature;
        st.sound_speed
    };
    // The maximum is the same in any order, so the parallel chunks give the serial result.
    let c_max = match particles.contiguous_iter_mut() {
        Ok(tables) => tables
            .map(|(rho, s, mut p, mut t)| {
                (
                    rho.par_chunks(CHUNK),
                    s.par_chunks(CHUNK),
                    p.par_chunks_mut(CHUNK),
                    t.par_chunks_mut(CHUNK),
                )
                    .into_par_iter()
                    .map(|(rho, s, p, t)| blocks(rho, s, p, t))
                    .reduce(|| 0.0, f64::max)
            })
            .fold(0.0, f64::max),
        Err(_) => {
            let mut c = 0.0f64;
            for (rho, s, mut p, mut t) in &mut particles {
                c = c.max(one(rho, s, &mut p, &mut t));
            }
            c
        }
    };
    for (rho, s, mut p, mut t) in &mut ghosts {
        one(rho, s, &mut p, &mut t);
    }
    summary.max_sound_speed = c_max;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dim::D2;
    use crate::systems::eos::{EquationOfState, IdealGas, WeaklyCompressible};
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
        world.run_system_once(equation_of_state::<Eos>).unwrap();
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

    #[test]
    fn the_liquid_static_and_boxed_give_its_state_bit_for_bit() {
        // 150 particles: two whole blocks of the system's staging and a partial one.
        let tait = WeaklyCompressible::tait(1000.0, 20.0, 7.0).with_background_pressure(50.0);
        for liquid in [WeaklyCompressible::linear(1000.0, 20.0), tait] {
            let mut world = LatticeWorld::<D2>::new([15, 10], 0.1, 1.3).build();
            world.insert_resource(Eos::new(liquid));
            world.insert_resource(liquid);
            for (k, (mut rho, mut s)) in world
                .query::<(&mut Density, &mut Entropy)>()
                .iter_mut(&mut world)
                .enumerate()
            {
                rho.0 = 1000.0 * (0.98 + 3e-4 * k as f64);
                s.0 = 0.7 * k as f64 - 40.0;
            }
            let read = |world: &mut World| -> (Vec<(u64, u64)>, f64) {
                let pt = world
                    .query::<(&Pressure, &Temperature)>()
                    .iter(world)
                    .map(|(p, t)| (p.0.to_bits(), t.0.to_bits()))
                    .collect();
                (pt, world.resource::<EosSummary>().max_sound_speed)
            };
            let want: Vec<(u64, u64)> = world
                .query::<(&Density, &Entropy)>()
                .iter(&world)
                .map(|(rho, s)| liquid.state(rho.0, s.0))
                .map(|st| (st.pressure.to_bits(), st.temperature.to_bits()))
                .collect();
            world
                .run_system_once(equation_of_state::<WeaklyCompressible>)
                .unwrap();
            let fast = read(&mut world);
            world.run_system_once(equation_of_state::<Eos>).unwrap();
            assert_eq!(fast, read(&mut world));
            assert_eq!(fast.0, want);
            let c = match liquid.mechanical {
                crate::systems::eos::Mechanical::Linear => 20.0,
                // c^2 = c0^2 (rho/rho0)^(gamma-1), largest at the largest density.
                crate::systems::eos::Mechanical::Tait { .. } => {
                    liquid
                        .state(1000.0 * (0.98 + 3e-4 * 149.0), 0.0)
                        .sound_speed
                }
            };
            assert_eq!(fast.1, c);
        }
    }
}
