//! Entropy equation (II.12): `m_i T_i ds_i/dt = h_i` (no heat flux, `q_i = 0`), with the
//! heating `h_i` (W) chosen by [`EntropyForm`]:
//! - [`EntropyForm::PairwiseSplit`] (default): `h_i` = [`ViscousHeating`], half of each pair's
//!   dissipation; for MCG `(n+2) mu sum_j F (u_ij . e_ij)^2 V_i V_j`;
//! - [`EntropyForm::Paper`]: `h_i = -u_i . Q_i^V`.
//!
//! Both sum to `Phi_D`, so `sum_i m_i T_i ds_i/dt = -sum_i u_i . Q_i^V` (II.11) and total
//! energy is conserved; the split is also invariant under a Galilean boost and, for MCG and
//! Morris, never negative.

use crate::components::{
    EntropyRate, Fluid, Mass, Temperature, Velocity, ViscousForce, ViscousHeating,
};
use crate::dim::{Dim, Vector};
use crate::error::{SphError, SphResult};
use crate::output::RunMetadata;
use crate::plugin::{Family, SphPlugin};
use crate::schedule::RunStatus;
use crate::schedule::SphSystems;
use crate::simulation::Simulation;
use crate::systems::dissipation::keep_viscous_force;
use crate::systems::walls::work::WallWork;
use bevy_ecs::prelude::*;

/// The entropy equation in the given form: the form as a resource and [`entropy_rate`] in
/// the Entropy set.
impl<D: Dim> SphPlugin<D> for EntropyForm {
    fn name(&self) -> &'static str {
        "entropy_rate"
    }
    fn family(&self) -> Option<Family> {
        Some(Family::of::<EntropyFamily>())
    }
    fn describe(&self, m: &mut RunMetadata) {
        m.set("entropy", EntropyForm::name(*self));
    }
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        if *self == EntropyForm::Paper {
            // `h_i = -u_i . Q_i^V` reads the dissipative force, which only this form needs.
            keep_viscous_force::<D>(sim.world_mut())?;
        }
        sim.world_mut().insert_resource(*self);
        sim.add_system(SphSystems::Entropy, entropy_rate::<D>);
        Ok(())
    }
}

/// II.12: writes [`EntropyRate`] `ds/dt = h_i / (m_i T_i)` (J/(kg K s)). The paper's form
/// reads [`ViscousForce`] (its plugin makes every fluid particle keep one); a fluid particle
/// without it under that form fails the step with [`SphError::InvalidParameter`].
#[allow(clippy::type_complexity)]
pub fn entropy_rate<D: Dim>(
    form: Res<EntropyForm>,
    mut particles: ParamSet<(
        Query<(&Mass, &Temperature, &ViscousHeating, &mut EntropyRate), With<Fluid>>,
        Query<
            (
                &Mass,
                &Temperature,
                &Velocity<D>,
                &ViscousForce<D>,
                &mut EntropyRate,
            ),
            With<Fluid>,
        >,
    )>,
    without_q: Query<(), (With<Fluid>, Without<ViscousForce<D>>)>,
    work: Option<ResMut<WallWork>>,
    mut status: ResMut<RunStatus>,
) {
    let form = *form;
    match form {
        EntropyForm::PairwiseSplit => {
            let one = |m: &Mass, t: &Temperature, heat: &ViscousHeating, sdot: &mut EntropyRate| {
                sdot.0 = heat.0 / (m.0 * t.0);
            };
            let mut particles = particles.p0();
            crate::for_each_particle!(particles, |m, t, heat, mut sdot| one(m, t, heat, sdot));
        }
        EntropyForm::Paper => {
            if !without_q.is_empty() {
                status.fail(SphError::InvalidParameter {
                    name: "ViscousForce",
                    value: without_q.iter().count() as f64,
                    reason: "the paper's entropy form reads each fluid particle's ViscousForce, and this many have none: add the EntropyForm::Paper plugin (or RecordViscousForce) before spawning",
                });
                return;
            }
            if let Some(mut work) = work {
                // The paper's heating -u_i . Q_i^V returns each wall pair's kinetic change as
                // heat: the walls' friction does no net work on the fluid's energy in this form.
                work.friction_power = 0.0;
            }
            let one = |m: &Mass,
                       t: &Temperature,
                       u: &Velocity<D>,
                       q: &ViscousForce<D>,
                       sdot: &mut EntropyRate| {
                sdot.0 = -u.0.dot(q.0) / (m.0 * t.0);
            };
            let mut particles = particles.p1();
            crate::for_each_particle!(particles, |m, t, u, q, mut sdot| one(m, t, u, q, sdot));
        }
    }
}

/// How viscous heating enters the entropy equation (II.12).
#[derive(Resource, Copy, Clone, Debug, Default, PartialEq, Eq)]
pub enum EntropyForm {
    /// `m_i T_i ds_i/dt = sum_j` half of each pair's dissipation `-u_ij . Q_ij`
    /// (`(n+2) mu sum_j F (u_ij.e_ij)^2 V_i V_j` for MCG). The default: it is invariant under a
    /// Galilean boost and never negative for MCG and Morris, so every particle's entropy obeys
    /// the second law in every frame; the total is the same as the paper's form.
    #[default]
    PairwiseSplit,
    /// The paper's II.12, `m_i T_i ds_i/dt = -u_i . Q_i^V`: same total, but frame-dependent per
    /// particle and may be negative.
    Paper,
}

impl EntropyForm {
    /// Lower-case name for metadata.
    pub fn name(self) -> &'static str {
        match self {
            EntropyForm::PairwiseSplit => "pairwise_split",
            EntropyForm::Paper => "paper",
        }
    }
}

/// The entropy-equation family (a scene holds at most one plugin of it): the marker of
/// [`Family::of`](crate::plugin::Family::of).
pub enum EntropyFamily {}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dim::D2;
    use crate::neighbours::find_neighbours;
    use crate::systems::density::summation_density;
    use crate::systems::dissipation::PaperDissipation;
    use crate::systems::eos::Eos;
    use crate::systems::eos::equation_of_state;
    use crate::testing::{LatticeWorld, SplitMix64};
    use bevy_ecs::system::RunSystemOnce;
    use glam::DVec2;

    /// `(m T ds/dt)` per particle in query order, for `form`, with the velocities boosted by
    /// `boost`.
    fn heating(mu: f64, form: EntropyForm, boost: DVec2) -> Vec<f64> {
        let mut world = LatticeWorld::<D2>::new([12, 12], 0.1, 1.5)
            .perturbed(0.3, 21)
            .build();
        let mut rng = SplitMix64::new(22);
        for mut u in world.query::<&mut Velocity<D2>>().iter_mut(&mut world) {
            u.0 = rng.vector::<DVec2>() + boost;
        }
        world.insert_resource(form);
        world.run_system_once(find_neighbours::<D2>).unwrap();
        world.run_system_once(summation_density::<D2>).unwrap();
        world.run_system_once(equation_of_state::<Eos>).unwrap();
        PaperDissipation::MonaghanClearyGingold
            .run_once::<D2>(&mut world, mu)
            .unwrap();
        world.run_system_once(entropy_rate::<D2>).unwrap();
        world
            .query::<(&Mass, &Temperature, &EntropyRate)>()
            .iter(&world)
            .map(|(m, t, s)| m.0 * t.0 * s.0)
            .collect()
    }

    #[test]
    fn both_forms_give_the_same_total() {
        let split: f64 = heating(1e-2, EntropyForm::PairwiseSplit, DVec2::ZERO)
            .iter()
            .sum();
        let paper: f64 = heating(1e-2, EntropyForm::Paper, DVec2::ZERO).iter().sum();
        assert!(split > 0.0);
        assert!((split - paper).abs() < 1e-12 * split, "{split} vs {paper}");
    }

    #[test]
    fn split_is_boost_invariant_and_non_negative_paper_form_is_not() {
        let boost = DVec2::new(5.0, -3.0);
        let a = heating(1e-2, EntropyForm::PairwiseSplit, DVec2::ZERO);
        let b = heating(1e-2, EntropyForm::PairwiseSplit, boost);
        let scale = a.iter().cloned().fold(0.0, f64::max);
        for (x, y) in a.iter().zip(&b) {
            assert!(*x >= 0.0);
            // u_ij is unchanged by the boost; only round-off of u_i - u_j differs.
            assert!((x - y).abs() < 1e-12 * scale, "{x} vs {y}");
        }
        let p0 = heating(1e-2, EntropyForm::Paper, DVec2::ZERO);
        let p1 = heating(1e-2, EntropyForm::Paper, boost);
        let changed = p0
            .iter()
            .zip(&p1)
            .filter(|(x, y)| (*x - *y).abs() > 1e-6 * scale)
            .count();
        assert!(
            changed > p0.len() / 2,
            "the paper's form should depend on the frame"
        );
        assert!(
            p1.iter().any(|&x| x < 0.0),
            "boosted paper form should cool some particles"
        );
        let (t0, t1): (f64, f64) = (p0.iter().sum(), p1.iter().sum());
        assert!((t0 - t1).abs() < 1e-10 * t0, "totals {t0} vs {t1}");
    }

    #[test]
    fn no_viscosity_no_entropy_change() {
        for form in [EntropyForm::PairwiseSplit, EntropyForm::Paper] {
            assert!(
                heating(0.0, form, DVec2::new(1.0, 2.0))
                    .iter()
                    .all(|&h| h == 0.0)
            );
        }
    }
}
