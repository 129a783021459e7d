//! Scenes shared by the cross-system tests.
#![allow(dead_code)]

use ecsph::prelude::*;
use ecsph::testing::{SplitMix64, lattice, perturb};

/// A periodic 2D box `[0, 1)^2` of `n x n` particles at `h/dx`, perturbed by 10% of `dx`,
/// with random velocities of amplitude `u` (m/s) on top of `base(r)`.
pub fn periodic_box(
    n: usize,
    h_over_dx: f64,
    model: Option<PaperDissipation>,
    mu: f64,
    entropy: Option<EntropyForm>,
    eos: WeaklyCompressible,
    stepping: TimeStepping,
) -> Simulation<D2> {
    let dx = 1.0 / n as f64;
    let mut b = Simulation::<D2>::builder()
        .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
        .kernel(KernelKind::WendlandC2, h_over_dx * dx)
        .eos(eos)
        .time_stepping(stepping);
    if let Some(m) = model {
        b = b.paper_dissipation(m, mu);
    }
    if let Some(f) = entropy {
        b = b.entropy(f);
    }
    let mut sim = b.build().unwrap();
    let mut pts = lattice::<D2>([n, n, 1], dx);
    perturb(&mut pts, 0.1 * dx, 17);
    sim.spawn_fluid(&pts, dx, |_| DVec2::ZERO);
    sim
}

/// Sets every fluid velocity to `f(r) + noise * random`.
pub fn set_velocities<D: Dim>(
    sim: &mut Simulation<D>,
    noise: f64,
    seed: u64,
    f: impl Fn(D::Vector) -> D::Vector,
) {
    let mut rng = SplitMix64::new(seed);
    let world = sim.world_mut();
    for (r, mut u) in world
        .query::<(&Position<D>, &mut Velocity<D>)>()
        .iter_mut(world)
    {
        u.0 = f(r.0) + rng.vector::<D::Vector>() * noise;
    }
}

/// All fluid states as `(id, r, u, s)`, sorted by id.
pub fn state<D: Dim>(sim: &mut Simulation<D>) -> Vec<(u64, D::Vector, D::Vector, f64)> {
    let world = sim.world_mut();
    let mut v: Vec<_> = world
        .query::<(&ParticleId, &Position<D>, &Velocity<D>, &Entropy)>()
        .iter(world)
        .map(|(id, r, u, s)| (id.0, r.0, u.0, s.0))
        .collect();
    v.sort_by_key(|x| x.0);
    v
}

/// The dissipation models the conservation tests sweep.
pub fn all_models(mu: f64) -> Vec<PaperDissipation> {
    vec![
        PaperDissipation::MonaghanClearyGingold,
        PaperDissipation::Morris,
        PaperDissipation::Newtonian { lambda: 0.0 },
        PaperDissipation::Newtonian { lambda: 2.0 * mu },
    ]
}

/// An empty directory of this process under the system's temporary directory, for one test
/// (named `ecsph-<name>-<pid>`; whatever a failed earlier run left there is removed).
pub fn scratch_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("ecsph-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Two lone fluid particles of 1e-3 kg: particle 0 at rest at (0.5, 0.5) m, particle 1 at
/// `r` (m) moving with `u` (m/s).
pub fn spawn_two_particles(sim: &mut Simulation<D2>, r: DVec2, u: DVec2) {
    let still = DVec2::new(0.5, 0.5);
    sim.spawn(FluidParticle::new(0, still, DVec2::ZERO, 1e-3, 0.0));
    sim.spawn(FluidParticle::new(1, r, u, 1e-3, 0.0));
}
