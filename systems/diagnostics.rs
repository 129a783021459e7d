//! Whole-system diagnostics each step: energies (II.7), momenta, dissipation rate (A.7),
//! extremes. Sums run over fixed chunks of particles in query order (in parallel), and the
//! chunks' partial sums are added in chunk order, so they do not depend on the thread count.

use crate::components::{Density, Entropy, Fluid, Ghost, Mass, Position, Velocity, ViscousHeating};
use crate::dim::{Dim, Vector};
use crate::distributed::{Ranks, ranks_of};
use crate::eos::{Eos, EquationOfState};
use crate::resources::{BodyForce, Clock, Diagnostics, DiagnosticsLog};
use bevy_ecs::prelude::*;
use glam::DVec3;
use rayon::prelude::*;

/// Neumaier's compensated sum.
#[derive(Copy, Clone, Debug, Default)]
struct Neumaier {
    sum: f64,
    compensation: f64,
}

impl Neumaier {
    fn add(&mut self, x: f64) {
        let t = self.sum + x;
        self.compensation += if self.sum.abs() >= x.abs() {
            (self.sum - t) + x
        } else {
            (x - t) + self.sum
        };
        self.sum = t;
    }
    fn value(&self) -> f64 {
        self.sum + self.compensation
    }
    /// Adds another compensated sum (its sum, compensated, and its compensation).
    fn merge(&mut self, other: Neumaier) {
        self.add(other.sum);
        self.compensation += other.compensation;
    }
}

/// The sums of one chunk of particles.
#[derive(Copy, Clone, Debug)]
struct Partial {
    kinetic: f64,
    internal: Neumaier,
    potential: Neumaier,
    magnitude: f64,
    momentum: DVec3,
    angular_momentum: DVec3,
    dissipation: f64,
    u2_max: f64,
    min_density: f64,
    max_density: f64,
    particles: u64,
}

impl Default for Partial {
    fn default() -> Self {
        Self {
            kinetic: 0.0,
            internal: Neumaier::default(),
            potential: Neumaier::default(),
            magnitude: 0.0,
            momentum: DVec3::ZERO,
            angular_momentum: DVec3::ZERO,
            dissipation: 0.0,
            u2_max: 0.0,
            min_density: f64::INFINITY,
            max_density: f64::NEG_INFINITY,
            particles: 0,
        }
    }
}

impl Partial {
    fn merge(&mut self, o: &Partial) {
        self.kinetic += o.kinetic;
        self.internal.merge(o.internal);
        self.potential.merge(o.potential);
        self.magnitude += o.magnitude;
        self.momentum += o.momentum;
        self.angular_momentum += o.angular_momentum;
        self.dissipation += o.dissipation;
        self.u2_max = self.u2_max.max(o.u2_max);
        self.min_density = self.min_density.min(o.min_density);
        self.max_density = self.max_density.max(o.max_density);
        self.particles += o.particles;
    }
}

impl Partial {
    /// The sums of every rank, added in rank order (the same on every rank; equal to the
    /// one-rank sums to round-off), and the extremes (exact).
    fn reduce(&mut self, ranks: &Ranks) -> crate::error::SphResult<()> {
        let mut sums = [
            self.kinetic,
            self.internal.value(),
            self.potential.value(),
            self.magnitude,
            self.momentum.x,
            self.momentum.y,
            self.momentum.z,
            self.angular_momentum.x,
            self.angular_momentum.y,
            self.angular_momentum.z,
            self.dissipation,
            self.particles as f64,
        ];
        ranks.sum(&mut sums)?;
        let mut extremes = [self.u2_max, -self.min_density, self.max_density];
        ranks.max(&mut extremes)?;
        let [k, i, p, mag, mx, my, mz, lx, ly, lz, d, n] = sums;
        *self = Partial {
            kinetic: k,
            internal: Neumaier {
                sum: i,
                compensation: 0.0,
            },
            potential: Neumaier {
                sum: p,
                compensation: 0.0,
            },
            magnitude: mag,
            momentum: DVec3::new(mx, my, mz),
            angular_momentum: DVec3::new(lx, ly, lz),
            dissipation: d,
            u2_max: extremes[0],
            min_density: -extremes[1],
            max_density: extremes[2],
            particles: n as u64,
        };
        Ok(())
    }
}

/// Particles per chunk of the diagnostics' sums: fixed, so the sums do not depend on the
/// number of threads.
const CHUNK: usize = 4096;

/// Particles per call of [`EquationOfState::energies`] (three stack arrays of 2 KiB).
const ENERGY_BLOCK: usize = 256;

/// Computes [`Diagnostics`] and appends them to the [`DiagnosticsLog`].
pub fn diagnostics<D: Dim>(
    clock: Res<Clock>,
    eos: Res<Eos>,
    body: Option<Res<BodyForce<D>>>,
    penetration: Option<Res<crate::systems::walls::penetration::WallPenetrationCount>>,
    wall_work: Option<Res<crate::systems::walls::work::WallWork>>,
    mut diag: ResMut<Diagnostics>,
    mut log: ResMut<DiagnosticsLog>,
    ranks: Option<Res<Ranks>>,
    mut status: ResMut<crate::resources::RunStatus>,
    particles: Query<
        (
            &Mass,
            &Position<D>,
            &Velocity<D>,
            &Density,
            &Entropy,
            &ViscousHeating,
        ),
        (With<Fluid>, Without<Ghost>),
    >,
) {
    let g = body.map(|b| b.0);
    let mut d = Diagnostics {
        step: clock.step,
        time: clock.time,
        dt: clock.dt,
        dt_limit: clock.limit,
        ..Default::default()
    };
    // The internal energy includes a large constant (c_v T0 per kilogram of a liquid) next to
    // changes of the order of the kinetic energy: the reported value is relative to the EOS's
    // reference state, and compensated sums keep the total meaningful.
    let eos = &*eos;
    let e_ref = eos.reference_energy();
    // `e` is the particle's specific internal energy, `eos.energy(rho, s)`.
    let add = |p: &mut Partial,
               m: &Mass,
               r: &Position<D>,
               u: &Velocity<D>,
               rho: &Density,
               e: f64,
               heat: &ViscousHeating| {
        let (m, r, u) = (m.0, r.0, u.0);
        let u2 = u.length_squared();
        p.kinetic += 0.5 * m * u2;
        p.internal.add(m * (e - e_ref));
        p.magnitude += (m * e).abs();
        if let Some(g) = g {
            p.potential.add(-m * g.dot(r));
        }
        p.momentum += u.to_3d() * m;
        p.angular_momentum += r.cross3(u) * m;
        p.dissipation += heat.0;
        p.u2_max = p.u2_max.max(u2);
        p.min_density = p.min_density.min(rho.0);
        p.max_density = p.max_density.max(rho.0);
        p.particles += 1;
    };
    let mut total = Partial::default();
    match particles.contiguous_iter() {
        Ok(tables) => {
            for (m, r, u, rho, s, heat) in tables {
                let chunks: Vec<Partial> = (
                    m.par_chunks(CHUNK),
                    r.par_chunks(CHUNK),
                    u.par_chunks(CHUNK),
                    rho.par_chunks(CHUNK),
                    s.par_chunks(CHUNK),
                    heat.par_chunks(CHUNK),
                )
                    .into_par_iter()
                    .map(|(m, r, u, rho, s, heat)| {
                        let mut p = Partial::default();
                        // The energies ENERGY_BLOCK at a time: one call into the boxed
                        // EOS per block, not one per particle.
                        let mut block = [[0.0; ENERGY_BLOCK]; 3];
                        for start in (0..m.len()).step_by(ENERGY_BLOCK) {
                            let len = ENERGY_BLOCK.min(m.len() - start);
                            let [rb, sb, eb] = &mut block;
                            for k in 0..len {
                                (rb[k], sb[k]) = (rho[start + k].0, s[start + k].0);
                            }
                            eos.energies(&rb[..len], &sb[..len], &mut eb[..len]);
                            for (k, &e) in eb[..len].iter().enumerate() {
                                let i = start + k;
                                add(&mut p, &m[i], &r[i], &u[i], &rho[i], e, &heat[i]);
                            }
                        }
                        p
                    })
                    .collect();
                for p in &chunks {
                    total.merge(p);
                }
            }
        }
        Err(_) => {
            // Not contiguous (a user's sparse component in the query): the same chunks, in order.
            let mut p = Partial::default();
            for (k, (m, r, u, rho, s, heat)) in particles.iter().enumerate() {
                if k > 0 && k % CHUNK == 0 {
                    total.merge(&p);
                    p = Partial::default();
                }
                add(&mut p, m, r, u, rho, eos.energy(rho.0, s.0), heat);
            }
            total.merge(&p);
        }
    }
    if let Some(ranks) = ranks_of(ranks.as_deref())
        && let Err(e) = total.reduce(ranks)
    {
        status.fail(e);
        return;
    }
    let Partial {
        kinetic,
        internal,
        potential,
        magnitude,
        momentum,
        angular_momentum,
        dissipation,
        u2_max,
        min_density,
        max_density,
        particles,
    } = total;
    (d.kinetic, d.momentum, d.angular_momentum, d.dissipation) =
        (kinetic, momentum, angular_momentum, dissipation);
    (d.min_density, d.max_density, d.particles) = (min_density, max_density, particles);
    d.max_speed = u2_max.sqrt();
    d.internal = internal.value();
    d.potential = potential.value();
    let mut total = internal;
    total.add(d.kinetic);
    total.add(d.potential);
    d.total = total.value();
    if d.particles == 0 {
        d.min_density = 0.0;
        d.max_density = 0.0;
        d.angular_momentum = DVec3::ZERO;
    }
    d.energy_magnitude = magnitude;
    d.wall_work = wall_work.map_or(0.0, |w| w.work);
    if let Some(p) = penetration {
        (d.inside_walls, d.wall_corrections, d.wall_depth_max) = (p.inside, p.corrected, p.deepest);
    }
    log.push(d.clone());
    *diag = d;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dim::D2;
    use crate::testing::LatticeWorld;
    use bevy_ecs::system::RunSystemOnce;
    use glam::DVec2;

    #[test]
    fn sums_match_hand_computation() {
        let mut world = LatticeWorld::<D2>::new([2, 1], 1.0, 0.5).rho0(2.0).build();
        world.insert_resource(BodyForce::<D2>(DVec2::new(0.0, -10.0)));
        for (mut u, mut rho) in world
            .query::<(&mut Velocity<D2>, &mut Density)>()
            .iter_mut(&mut world)
        {
            u.0 = DVec2::new(0.0, 1.0);
            rho.0 = 1000.0;
        }
        world.run_system_once(diagnostics::<D2>).unwrap();
        let d = world.resource::<Diagnostics>().clone();
        // Two particles of mass 2 at (0.5, 0.5) and (1.5, 0.5), both with u = (0, 1).
        assert_eq!(d.particles, 2);
        assert_eq!(d.kinetic, 2.0);
        assert_eq!(d.potential, 2.0 * 2.0 * 10.0 * 0.5);
        assert_eq!(d.momentum, DVec3::new(0.0, 4.0, 0.0));
        assert_eq!(d.angular_momentum, DVec3::new(0.0, 0.0, 2.0 * (0.5 + 1.5)));
        // Linear liquid at rho0 = 1000, s = 0: e = c_v T0, the reference state, so the
        // reported internal energy is 0; its scale is 4 kg x c_v T0.
        assert_eq!(d.internal, 0.0);
        assert!((d.energy_magnitude - 4.0 * 4182.0 * 293.15).abs() < 1e-6);
        assert_eq!(d.total, d.kinetic + d.internal + d.potential);
        assert_eq!(world.resource::<DiagnosticsLog>().rows().len(), 1);
    }
}
