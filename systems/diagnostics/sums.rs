//! The whole-system sums of one step: compensated, in lanes, over fixed chunks (independent of the thread count and the vector unit).

use crate::components::{Density, Entropy, Mass, Position, Velocity, ViscousHeating};
use crate::dim::{Dim, Vector};
use crate::distributed::Ranks;
use crate::simd::Lanes;
use crate::systems::eos::{Eos, EquationOfState};
use glam::DVec3;

/// Neumaier's compensated sum.
#[derive(Copy, Clone, Debug, Default)]
pub(super) struct Neumaier {
    pub(super) sum: f64,
    pub(super) compensation: f64,
}

impl Neumaier {
    pub(super) fn add(&mut self, x: f64) {
        let t = self.sum + x;
        self.compensation += if self.sum.abs() >= x.abs() {
            (self.sum - t) + x
        } else {
            (x - t) + self.sum
        };
        self.sum = t;
    }
    pub(super) fn value(&self) -> f64 {
        self.sum + self.compensation
    }
    /// Adds another compensated sum (its sum, compensated, and its compensation).
    pub(super) fn merge(&mut self, other: Neumaier) {
        self.add(other.sum);
        self.compensation += other.compensation;
    }
}

/// The sums of one chunk of particles.
#[derive(Copy, Clone, Debug)]
pub(super) struct Partial {
    pub(super) kinetic: f64,
    pub(super) internal: Neumaier,
    pub(super) potential: Neumaier,
    pub(super) magnitude: f64,
    pub(super) momentum: DVec3,
    pub(super) angular_momentum: DVec3,
    pub(super) dissipation: f64,
    pub(super) u2_max: f64,
    pub(super) min_density: f64,
    pub(super) max_density: f64,
    pub(super) particles: u64,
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
    pub(super) fn merge(&mut self, o: &Partial) {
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
    pub(super) fn reduce(&mut self, ranks: &Ranks) -> crate::error::SphResult<()> {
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
pub(super) const CHUNK: usize = 4096;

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
    pub(super) fn add(&mut self, b: &Block, three_d: bool, g: Option<DVec3>) {
        #[cfg(target_arch = "x86_64")]
        if crate::simd::avx2() {
            // SAFETY: the CPU supports AVX2 (`avx2()` detected it).
            return unsafe { add_avx2(self, b, three_d, g) };
        }
        add_portable(self, b, three_d, g)
    }

    /// The chunk's sums: the lanes merged in lane order.
    pub(super) fn partial(&self) -> Partial {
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
pub(super) fn chunk_sums<'a, D: Dim>(
    particles: impl Iterator<Item = bevy_ecs::query::QueryItem<'a, 'a, super::DiagnosticsData<D>>>,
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
