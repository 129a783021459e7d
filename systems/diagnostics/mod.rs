//! Whole-system diagnostics each step: energies (II.7), momenta, dissipation rate (A.2),
//! extremes. Sums run over fixed chunks of particles in query order (in parallel); inside a
//! chunk, particle `k` goes to lane `k % 4` of four independent sums (one vector register,
//! the same on every vector unit), the lanes are added in lane order and the chunks in chunk
//! order, so the sums do not depend on the thread count or the machine.

mod log;
mod work;
pub use log::{Diagnostics, DiagnosticsLog};
pub use work::ExternalWork;

use crate::clock::Clock;
use crate::components::{Density, Entropy, Fluid, Ghost, Mass, Position, Velocity, ViscousHeating};
use crate::dim::{Dim, Vector};
use crate::distributed::{Ranks, ranks_of};
use crate::simd::Lanes;
use crate::systems::body_force::BodyForce;
use crate::systems::eos::{Eos, EquationOfState};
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

/// Particles per block: the energies are evaluated a block at a time (one call of
/// [`EquationOfState::energies`] into the boxed EOS), and the sums read the block's stack
/// arrays (11 KiB) four particles at a time.
const BLOCK: usize = 128;

/// Independent running sums per quantity: particle `k` of a chunk goes to lane `k % LANES`,
/// so consecutive particles do not wait on each other's additions (a compensated sum is a
/// chain of four dependent operations) and the four lanes are one vector register.
const LANES: usize = 4;

const _: () = assert!(CHUNK.is_multiple_of(BLOCK) && BLOCK.is_multiple_of(LANES));

/// One block of particles as structure of arrays (3D components; `z = 0` in 2D), padded
/// to a whole number of lanes with particles that add nothing (zero mass, velocity, heating).
struct Block {
    len: usize,
    /// The EOS's reference energy (J/kg), what the padding holds.
    e_ref: f64,
    m: [f64; BLOCK],
    r: [[f64; BLOCK]; 3],
    u: [[f64; BLOCK]; 3],
    rho: [f64; BLOCK],
    s: [f64; BLOCK],
    e: [f64; BLOCK],
    heat: [f64; BLOCK],
}

impl Block {
    fn new() -> Self {
        Self {
            len: 0,
            e_ref: 0.0,
            m: [0.0; BLOCK],
            r: [[0.0; BLOCK]; 3],
            u: [[0.0; BLOCK]; 3],
            rho: [0.0; BLOCK],
            s: [0.0; BLOCK],
            e: [0.0; BLOCK],
            heat: [0.0; BLOCK],
        }
    }

    /// Appends one particle (`len < BLOCK`).
    #[inline(always)]
    fn push<D: Dim>(
        &mut self,
        m: &Mass,
        r: &Position<D>,
        u: &Velocity<D>,
        rho: &Density,
        s: &Entropy,
        heat: &ViscousHeating,
    ) {
        let k = self.len;
        let (r, u) = (r.0.to_3d(), u.0.to_3d());
        (self.m[k], self.rho[k], self.s[k], self.heat[k]) = (m.0, rho.0, s.0, heat.0);
        (self.r[0][k], self.r[1][k], self.r[2][k]) = (r.x, r.y, r.z);
        (self.u[0][k], self.u[1][k], self.u[2][k]) = (u.x, u.y, u.z);
        self.len += 1;
    }

    /// The energies of the block's particles, then the padding: zero mass, velocity and
    /// heating, the reference energy and the first particle's density (neutral for the
    /// extremes).
    fn finish(&mut self, eos: &Eos, e_ref: f64) {
        let n = self.len;
        self.e_ref = e_ref;
        eos.energies(&self.rho[..n], &self.s[..n], &mut self.e[..n]);
        for k in n..n.next_multiple_of(LANES) {
            (self.m[k], self.heat[k], self.e[k], self.rho[k]) = (0.0, 0.0, e_ref, self.rho[0]);
            for c in 0..3 {
                (self.r[c][k], self.u[c][k]) = (0.0, 0.0);
            }
        }
    }
}

/// The sums of one chunk, lane by lane.
#[derive(Copy, Clone, Debug)]
struct LaneSums {
    kinetic: [f64; LANES],
    internal: [f64; LANES],
    internal_c: [f64; LANES],
    potential: [f64; LANES],
    potential_c: [f64; LANES],
    magnitude: [f64; LANES],
    momentum: [[f64; LANES]; 3],
    angular_momentum: [[f64; LANES]; 3],
    dissipation: [f64; LANES],
    u2_max: [f64; LANES],
    min_density: [f64; LANES],
    max_density: [f64; LANES],
    particles: u64,
}

impl Default for LaneSums {
    fn default() -> Self {
        let z = [0.0; LANES];
        Self {
            kinetic: z,
            internal: z,
            internal_c: z,
            potential: z,
            potential_c: z,
            magnitude: z,
            momentum: [z; 3],
            angular_momentum: [z; 3],
            dissipation: z,
            u2_max: z,
            min_density: [f64::INFINITY; LANES],
            max_density: [f64::NEG_INFINITY; LANES],
            particles: 0,
        }
    }
}

impl LaneSums {
    /// Adds a finished block (`3D`: whether the z components count; gravity `g`, m/s²).
    fn add(&mut self, b: &Block, three_d: bool, g: Option<DVec3>) {
        #[cfg(target_arch = "x86_64")]
        if crate::simd::avx2() {
            // SAFETY: the CPU supports AVX2 (`avx2()` detected it).
            return unsafe { add_avx2(self, b, three_d, g) };
        }
        add_portable(self, b, three_d, g)
    }

    /// The chunk's sums: the lanes merged in lane order.
    fn partial(&self) -> Partial {
        let mut total = Partial::default();
        for l in 0..LANES {
            total.merge(&Partial {
                kinetic: self.kinetic[l],
                internal: Neumaier {
                    sum: self.internal[l],
                    compensation: self.internal_c[l],
                },
                potential: Neumaier {
                    sum: self.potential[l],
                    compensation: self.potential_c[l],
                },
                magnitude: self.magnitude[l],
                momentum: DVec3::from_array(self.momentum.map(|c| c[l])),
                angular_momentum: DVec3::from_array(self.angular_momentum.map(|c| c[l])),
                dissipation: self.dissipation[l],
                u2_max: self.u2_max[l],
                min_density: self.min_density[l],
                max_density: self.max_density[l],
                particles: 0,
            });
        }
        total.particles = self.particles;
        total
    }
}

#[inline(never)]
fn add_portable(s: &mut LaneSums, b: &Block, three_d: bool, g: Option<DVec3>) {
    add_lanes::<crate::simd::Portable>(s, b, three_d, g)
}

/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn add_avx2(s: &mut LaneSums, b: &Block, three_d: bool, g: Option<DVec3>) {
    add_lanes::<crate::simd::x86::Avx>(s, b, three_d, g)
}

/// Neumaier's compensated addition of `x` to `(sum, c)`, lane by lane
/// ([`Neumaier::add`] without its branch).
#[inline(always)]
fn neumaier<L: Lanes>(sum: &mut L, c: &mut L, x: L) {
    let zero = L::splat(0.0);
    let abs = |v: L| v.lt_select(zero, zero - v, v);
    let t = *sum + x;
    *c = *c + abs(*sum).lt_select(abs(x), (x - t) + *sum, (*sum - t) + x);
    *sum = t;
}

/// The block's terms added to the lanes: per particle the same operations as one particle's
/// `0.5 m |u|²`, `m (e - e_ref)`, `|m e|`, `-m g·r`, `m u`, `m r × u`, heating and extremes.
#[inline(always)]
fn add_lanes<L: Lanes>(s: &mut LaneSums, b: &Block, three_d: bool, g: Option<DVec3>) {
    let ld = |a: &[f64; LANES]| L::from_array(*a);
    let (mut kin, mut int, mut int_c) = (ld(&s.kinetic), ld(&s.internal), ld(&s.internal_c));
    let (mut pot, mut pot_c, mut mag) = (ld(&s.potential), ld(&s.potential_c), ld(&s.magnitude));
    let mut mom = s.momentum.map(|c| ld(&c));
    let mut ang = s.angular_momentum.map(|c| ld(&c));
    let (mut diss, mut u2_max) = (ld(&s.dissipation), ld(&s.u2_max));
    let (mut rho_min, mut rho_max) = (ld(&s.min_density), ld(&s.max_density));
    let e_ref = L::splat(b.e_ref);
    let (zero, half) = (L::splat(0.0), L::splat(0.5));
    let gl = g.map(|g| g.to_array().map(L::splat));
    for k in (0..b.len.next_multiple_of(LANES)).step_by(LANES) {
        let at = |a: &[f64; BLOCK]| L::load(&a[k..k + LANES]);
        let (m, e, rho) = (at(&b.m), at(&b.e), at(&b.rho));
        let r = [at(&b.r[0]), at(&b.r[1]), at(&b.r[2])];
        let u = [at(&b.u[0]), at(&b.u[1]), at(&b.u[2])];
        let mut u2 = u[0] * u[0] + u[1] * u[1];
        if three_d {
            u2 = u2 + u[2] * u[2];
        }
        kin = kin + half * m * u2;
        neumaier(&mut int, &mut int_c, m * (e - e_ref));
        let me = m * e;
        mag = mag + me.lt_select(zero, zero - me, me);
        if let Some(g) = gl {
            let mut gr = g[0] * r[0] + g[1] * r[1];
            if three_d {
                gr = gr + g[2] * r[2];
            }
            neumaier(&mut pot, &mut pot_c, (zero - m) * gr);
        }
        mom[0] = mom[0] + u[0] * m;
        mom[1] = mom[1] + u[1] * m;
        if three_d {
            mom[2] = mom[2] + u[2] * m;
            ang[0] = ang[0] + (r[1] * u[2] - u[1] * r[2]) * m;
            ang[1] = ang[1] + (r[2] * u[0] - u[2] * r[0]) * m;
        }
        ang[2] = ang[2] + (r[0] * u[1] - u[0] * r[1]) * m;
        diss = diss + at(&b.heat);
        u2_max = u2_max.lt_select(u2, u2, u2_max);
        rho_min = rho.lt_select(rho_min, rho, rho_min);
        rho_max = rho_max.lt_select(rho, rho, rho_max);
    }
    let st = |l: L| l.to_array();
    (s.kinetic, s.internal, s.internal_c) = (st(kin), st(int), st(int_c));
    (s.potential, s.potential_c, s.magnitude) = (st(pot), st(pot_c), st(mag));
    s.momentum = mom.map(st);
    s.angular_momentum = ang.map(st);
    (s.dissipation, s.u2_max) = (st(diss), st(u2_max));
    (s.min_density, s.max_density) = (st(rho_min), st(rho_max));
    s.particles += b.len as u64;
}
/// The sums of one chunk's particles (at most [`CHUNK`]), [`BLOCK`] at a time; gravity `g`
/// (m/s², none: no potential energy).
fn chunk_sums<'a, D: Dim>(
    particles: impl Iterator<
        Item = (
            &'a Mass,
            &'a Position<D>,
            &'a Velocity<D>,
            &'a Density,
            &'a Entropy,
            &'a ViscousHeating,
        ),
    >,
    eos: &Eos,
    e_ref: f64,
    g: Option<DVec3>,
) -> Partial {
    let three_d = D::N == 3;
    let (mut sums, mut block) = (LaneSums::default(), Block::new());
    for (m, r, u, rho, s, heat) in particles {
        if block.len == BLOCK {
            block.finish(eos, e_ref);
            sums.add(&block, three_d, g);
            block.len = 0;
        }
        block.push(m, r, u, rho, s, heat);
    }
    if block.len > 0 {
        block.finish(eos, e_ref);
        sums.add(&block, three_d, g);
    }
    sums.partial()
}

/// Computes [`Diagnostics`] and appends them to the [`DiagnosticsLog`].
pub fn diagnostics<D: Dim>(
    clock: Res<Clock>,
    eos: Res<Eos>,
    body: Option<Res<BodyForce<D>>>,
    penetration: Option<Res<crate::systems::walls::penetration::WallPenetrationCount>>,
    wall_work: Option<Res<crate::systems::walls::work::WallWork>>,
    external: Option<Res<ExternalWork>>,
    mut diag: ResMut<Diagnostics>,
    mut log: ResMut<DiagnosticsLog>,
    ranks: Option<Res<Ranks>>,
    mut status: ResMut<crate::schedule::RunStatus>,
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
    let g = body.map(|b| b.0.to_3d());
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
                        let particles = m.iter().zip(r).zip(u).zip(rho).zip(s).zip(heat);
                        let particles = particles
                            .map(|(((((m, r), u), rho), s), heat)| (m, r, u, rho, s, heat));
                        chunk_sums(particles, eos, e_ref, g)
                    })
                    .collect();
                for p in &chunks {
                    total.merge(p);
                }
            }
        }
        Err(_) => {
            // Not contiguous (a user's sparse component in the query): the same chunks, in
            // the same order.
            let mut particles = particles.iter().peekable();
            while particles.peek().is_some() {
                total.merge(&chunk_sums(particles.by_ref().take(CHUNK), eos, e_ref, g));
            }
        }
    }
    // The plugins' work terms: each rank's share, summed over the ranks (in rank order).
    let mut work = external.map_or_else(Vec::new, |w| w.values().to_vec());
    if let Some(ranks) = ranks_of(ranks.as_deref()) {
        if let Err(e) = total.reduce(ranks) {
            status.fail(e);
            return;
        }
        if !work.is_empty()
            && let Err(e) = ranks.sum(&mut work)
        {
            status.fail(e);
            return;
        }
    }
    d.work = work;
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

    /// Random per-particle data over a perturbed lattice, with gravity: masses 0.5-1.5 kg,
    /// velocities in [-1, 1)^n m/s, densities 990-1010 kg/m^n, entropies in [-1, 1) J/(kg K),
    /// heating in [-1, 1) W.
    fn scrambled<D: Dim>(counts: impl Into<crate::testing::Counts>, seed: u64) -> World {
        let mut world = LatticeWorld::<D>::new(counts, 0.01, 1.3)
            .perturbed(0.3, seed)
            .build();
        let mut rng = crate::testing::SplitMix64::new(seed);
        world.insert_resource(BodyForce::<D>(rng.vector::<D::Vector>() * 10.0));
        for (mut m, mut u, mut rho, mut s, mut q) in world
            .query::<(
                &mut Mass,
                &mut Velocity<D>,
                &mut Density,
                &mut Entropy,
                &mut ViscousHeating,
            )>()
            .iter_mut(&mut world)
        {
            m.0 = 0.5 + rng.uniform();
            u.0 = rng.vector();
            rho.0 = 990.0 + 20.0 * rng.uniform();
            s.0 = 2.0 * rng.uniform() - 1.0;
            q.0 = 2.0 * rng.uniform() - 1.0;
        }
        world
    }

    /// Each reported sum against one plain sum over the particles in query order: both
    /// are sums of the same terms (computed by the same operations) in different orders,
    /// so each differs from the exact sum by at most `gamma_{n-1} sum |term|` (Higham 2002,
    /// eq. 4.4, which holds for any order of the additions, lanes and chunks included), and
    /// from each other by twice that. Counts, extremes and the largest speed are exact.
    fn matches_plain_sums<D: Dim>(counts: impl Into<crate::testing::Counts>, seed: u64) {
        let mut world = scrambled::<D>(counts, seed);
        world.run_system_once(diagnostics::<D>).unwrap();
        let d = world.resource::<Diagnostics>().clone();
        let g = world.resource::<BodyForce<D>>().0;
        let mut query = world.query_filtered::<(
            &Mass,
            &Position<D>,
            &Velocity<D>,
            &Density,
            &Entropy,
            &ViscousHeating,
        ), (With<Fluid>, Without<Ghost>)>();
        let eos = world.resource::<Eos>();
        let e_ref = eos.reference_energy();
        // (sum, sum of |term|) per quantity.
        let mut sums = [[0.0f64; 2]; 11];
        let (mut u2_max, mut rho_min, mut rho_max, mut n) = (0.0f64, f64::MAX, f64::MIN, 0u64);
        for (m, r, u, rho, s, q) in query.iter(&world) {
            let (m, r, u) = (m.0, r.0, u.0);
            let e = eos.energy(rho.0, s.0);
            let mom = u.to_3d() * m;
            let ang = r.cross3(u) * m;
            let terms = [
                0.5 * m * u.length_squared(),
                m * (e - e_ref),
                -m * g.dot(r),
                (m * e).abs(),
                mom.x,
                mom.y,
                mom.z,
                ang.x,
                ang.y,
                ang.z,
                q.0,
            ];
            for (s, t) in sums.iter_mut().zip(terms) {
                (s[0], s[1]) = (s[0] + t, s[1] + t.abs());
            }
            u2_max = u2_max.max(u.length_squared());
            (rho_min, rho_max) = (rho_min.min(rho.0), rho_max.max(rho.0));
            n += 1;
        }
        let got = [
            d.kinetic,
            d.internal,
            d.potential,
            d.energy_magnitude,
            d.momentum.x,
            d.momentum.y,
            d.momentum.z,
            d.angular_momentum.x,
            d.angular_momentum.y,
            d.angular_momentum.z,
            d.dissipation,
        ];
        let u = f64::EPSILON / 2.0;
        let gamma = (n as f64 * u) / (1.0 - n as f64 * u);
        for (k, (got, [sum, abs])) in got.into_iter().zip(sums).enumerate() {
            assert!(
                (got - sum).abs() <= 2.0 * gamma * abs,
                "quantity {k}: {got} against {sum} (n = {n}, sum |term| = {abs})"
            );
        }
        assert_eq!(d.particles, n);
        assert_eq!(d.max_speed, u2_max.sqrt());
        assert_eq!((d.min_density, d.max_density), (rho_min, rho_max));
        // The 2D diagnostics have no out-of-plane momentum, nor in-plane angular momentum.
        if D::N == 2 {
            assert_eq!(d.momentum.z, 0.0);
            assert_eq!((d.angular_momentum.x, d.angular_momentum.y), (0.0, 0.0));
        }
    }

    /// One particle, a few (one lane group, partly filled), a block and a bit, and more
    /// than a chunk with a partial last block (4355 = 4096 + 2 x 128 + 3), in 2D and 3D.
    #[test]
    fn sums_match_plain_sums_to_round_off() {
        for (k, counts) in [[1, 1], [3, 1], [11, 12], [67, 65]].into_iter().enumerate() {
            matches_plain_sums::<D2>(counts, 7 + k as u64);
        }
        matches_plain_sums::<crate::dim::D3>([17, 16, 15], 3);
        matches_plain_sums::<crate::dim::D3>([3, 2, 1], 4);
    }

    /// The same bits on 1 and 3 threads, on the AVX2 and the portable lanes.
    #[test]
    fn sums_do_not_depend_on_threads_or_vector_unit() {
        let run = |threads, portable| {
            crate::testing::on_threads(threads, portable, || {
                let mut world = scrambled::<D2>([67, 130], 5);
                world.run_system_once(diagnostics::<D2>).unwrap();
                format!("{:?}", world.resource::<Diagnostics>())
            })
        };
        let one = run(1, false);
        assert_eq!(one, run(3, false));
        assert_eq!(one, run(1, true));
    }
}
