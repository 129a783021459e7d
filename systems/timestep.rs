//! Time-step control (DESIGN §2):
//! `dt = min(C_cfl h / (c_max + |u|max), C_nu rho_min h^2 / mu_L, C_f sqrt(h / |a|max), dt_max)`
//! with `mu_L = max(2 mu + lambda, mu)` (Pa s): a compression wave diffuses with the
//! longitudinal viscosity `2 mu + lambda` (`3 mu` for MCG), faster than a shear wave, so the
//! shear viscosity alone would under-estimate the limit by a factor 3 for MCG.
//! Also the run's check for non-finite velocities and forces.

use crate::components::{Density, Fluid, Force, Mass, ParticleId, Position, Velocity};
use crate::dim::{Dim, Vector};
use crate::error::SphError;
use crate::kernel::SmoothingKernel;
use crate::resources::{Clock, Dissipation, DtLimit, RunStatus, TimeStepping};
use crate::systems::eos::EosSummary;
use bevy_ecs::prelude::*;

/// The candidate steps (s) and the chosen one.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct StepLimits {
    /// Acoustic limit.
    pub acoustic: f64,
    /// Viscous limit (infinite when inviscid).
    pub viscous: f64,
    /// Force limit (infinite when no force acts).
    pub force: f64,
}

impl StepLimits {
    /// The smallest limit, `dt_max` and `fixed` applied, and which one it is.
    pub fn choose(&self, stepping: &TimeStepping) -> (f64, DtLimit) {
        if let Some(dt) = stepping.fixed {
            return (dt, DtLimit::Fixed);
        }
        let mut best = (self.acoustic, DtLimit::Acoustic);
        for cand in [
            (self.viscous, DtLimit::Viscous),
            (self.force, DtLimit::Force),
            (stepping.dt_max, DtLimit::Maximum),
        ] {
            if cand.0 < best.0 {
                best = cand;
            }
        }
        best
    }
}

/// Computes the next `dt` into the [`Clock`] and marks it ready; reports non-finite state.
#[allow(clippy::too_many_arguments)]
pub fn time_step<D: Dim>(
    mut clock: ResMut<Clock>,
    stepping: Res<TimeStepping>,
    kernel: Res<SmoothingKernel>,
    eos: Res<EosSummary>,
    dissipation: Option<Res<Dissipation>>,
    mut status: ResMut<RunStatus>,
    particles: Query<
        (
            &ParticleId,
            &Position<D>,
            &Velocity<D>,
            &Force<D>,
            &Mass,
            &Density,
        ),
        With<Fluid>,
    >,
) {
    let (mut u2_max, mut a2_max, mut rho_min) = (0.0f64, 0.0f64, f64::INFINITY);
    for (id, r, u, f, m, rho) in &particles {
        let (u2, a2) = (u.0.length_squared(), (f.0 / m.0).length_squared());
        if !(u2.is_finite() && a2.is_finite() && rho.0.is_finite()) {
            let quantity = if !u2.is_finite() {
                "velocity"
            } else if !a2.is_finite() {
                "force"
            } else {
                "density"
            };
            status.fail(SphError::NonFinite {
                step: clock.step,
                time: clock.time,
                id: id.0,
                position: (0..D::N).map(|k| r.0.get(k)).collect(),
                quantity,
                stage: "Timestep",
            });
            return;
        }
        u2_max = u2_max.max(u2);
        a2_max = a2_max.max(a2);
        rho_min = rho_min.min(rho.0);
    }
    let h = kernel.h;
    let mu_l = dissipation.map_or(0.0, |d| d.longitudinal().max(d.mu));
    let limits = StepLimits {
        acoustic: stepping.cfl * h / (eos.max_sound_speed + u2_max.sqrt()),
        viscous: if mu_l > 0.0 {
            stepping.viscous * rho_min * h * h / mu_l
        } else {
            f64::INFINITY
        },
        force: if a2_max > 0.0 {
            stepping.force * (h / a2_max.sqrt()).sqrt()
        } else {
            f64::INFINITY
        },
    };
    let (dt, limit) = limits.choose(&stepping);
    clock.dt = dt;
    clock.limit = limit;
    clock.ready = true;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dim::D2;
    use crate::resources::DissipationModel;
    use crate::testing::LatticeWorld;
    use bevy_ecs::system::RunSystemOnce;

    fn run(world: &mut World) -> (f64, DtLimit) {
        world.run_system_once(time_step::<D2>).unwrap();
        let c = world.resource::<Clock>();
        (c.dt, c.limit)
    }

    fn scene(mu: f64, model: DissipationModel) -> World {
        let mut world = LatticeWorld::<D2>::new([4, 4], 0.1, 2.0).build();
        world.insert_resource(EosSummary {
            max_sound_speed: 10.0,
        });
        world.insert_resource(Dissipation { model, mu });
        for mut rho in world.query::<&mut Density>().iter_mut(&mut world) {
            rho.0 = 1000.0;
        }
        world
    }

    #[test]
    fn acoustic_limit_at_rest() {
        let mut world = scene(1e-3, DissipationModel::MonaghanClearyGingold);
        let (dt, limit) = run(&mut world);
        assert_eq!(limit, DtLimit::Acoustic);
        assert!((dt - 0.25 * 0.2 / 10.0).abs() < 1e-15);
    }

    /// The viscous limit uses `mu_L = 2 mu + lambda`: `3 mu` for MCG, `mu` for Morris.
    #[test]
    fn viscous_limit_uses_longitudinal_viscosity() {
        let mu = 2000.0;
        let h2 = 0.2 * 0.2;
        let (dt, limit) = run(&mut scene(mu, DissipationModel::MonaghanClearyGingold));
        assert_eq!(limit, DtLimit::Viscous);
        assert!((dt - 0.125 * 1000.0 * h2 / (3.0 * mu)).abs() < 1e-15);
        let (dt, _) = run(&mut scene(mu, DissipationModel::Morris));
        assert!((dt - 0.125 * 1000.0 * h2 / mu).abs() < 1e-15);
        let (dt, _) = run(&mut scene(
            mu,
            DissipationModel::Newtonian { lambda: 2.0 * mu },
        ));
        assert!((dt - 0.125 * 1000.0 * h2 / (4.0 * mu)).abs() < 1e-15);
    }

    #[test]
    fn force_limit_and_non_finite_force() {
        let mut world = scene(0.0, DissipationModel::MonaghanClearyGingold);
        for (m, mut f) in world
            .query::<(&Mass, &mut Force<D2>)>()
            .iter_mut(&mut world)
        {
            f.0 = glam::DVec2::new(0.0, 1e6 * m.0);
        }
        let (dt, limit) = run(&mut world);
        assert_eq!(limit, DtLimit::Force);
        assert!((dt - 0.25 * (0.2f64 / 1e6).sqrt()).abs() < 1e-15);
        for mut f in world.query::<&mut Force<D2>>().iter_mut(&mut world).take(1) {
            f.0.x = f64::NAN;
        }
        run(&mut world);
        let err = world.resource::<RunStatus>().error.clone().unwrap();
        assert!(
            matches!(
                err,
                SphError::NonFinite {
                    quantity: "force",
                    ..
                }
            ),
            "{err}"
        );
    }
}
