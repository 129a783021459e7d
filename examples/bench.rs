//! Speed of the full model: particle-steps/s, pair interactions/s, each system's share of a
//! step, peak memory per particle, 1 against 2 threads.
//!
//! ```text
//! cargo run --release --features studies --example bench                 # 2D N = 1e4, 1e5; 3D 32^3
//! cargo run --release --features studies --example bench -- --large      # adds 2D 1e6, 3D 64^3, 100^3
//! ```
//! Each configuration also runs the same step over plain arrays (`ecsph::plain`, no ECS,
//! same pair loops, bit-identical results) on the same particles: `ecs_over_plain` is the
//! ratio of the time per step.
//! Scene: periodic box, Wendland C2, h/dx = 1.3 (2D, ~20 neighbours) or 1.2 (3D), linear
//! EOS, MCG, pairwise-split entropy heating, diagnostics; random velocities of 0.1 c0 on a
//! perturbed lattice. The per-system shares come from running each system of the step alone
//! on the same World (`run_system_once`), so they add up to about the step.

use bevy_ecs::prelude::*;
use bevy_ecs::system::RunSystemOnce;
use clap::Parser;
use ecsph::dim::Dim;
use ecsph::prelude::*;
use ecsph::testing::{SplitMix64, lattice, perturb};
use std::time::Instant;

#[derive(Parser, Debug)]
struct Args {
    /// Also the large sizes (2D 1e6, 3D 64^3).
    #[arg(long)]
    large: bool,
    /// Steps per measurement.
    #[arg(long, default_value_t = 20)]
    steps: u64,
    /// Run one configuration `DIM,N,THREADS` in this process (the driver starts one process
    /// per configuration so that each peak-memory reading is its own).
    #[arg(long)]
    one: Option<String>,
}

/// The particles of the scene: positions and velocities.
fn particles<D: Dim>(n: usize) -> (Vec<D::Vector>, Vec<D::Vector>) {
    let dx = 1.0 / n as f64;
    let mut pts = lattice::<D>([n; 3], dx);
    perturb(&mut pts, 0.05 * dx, 1);
    let mut rng = SplitMix64::new(2);
    let vel: Vec<D::Vector> = pts.iter().map(|_| rng.vector::<D::Vector>()).collect();
    (pts, vel)
}

const MU: f64 = 1e-3;

fn scene<D: Dim>(n: usize, h_over_dx: f64) -> SphResult<Simulation<D>> {
    let dx = 1.0 / n as f64;
    let mut sim = Simulation::<D>::builder()
        .domain(Domain::periodic(D::Vector::ZERO, D::Vector::splat(1.0)))
        .kernel(KernelKind::WendlandC2, h_over_dx * dx)
        .eos(WeaklyCompressible::linear(1.0, 10.0))
        .dissipation(MonaghanClearyGingold::new(MU))
        .entropy(EntropyForm::PairwiseSplit)
        .build()?;
    let (pts, vel) = particles::<D>(n);
    sim.spawn_fluid(&pts, dx, |_| D::Vector::ZERO);
    let world = sim.world_mut();
    for (id, mut u) in world
        .query::<(&ParticleId, &mut Velocity<D>)>()
        .iter_mut(world)
    {
        u.0 = vel[id.0 as usize];
    }
    sim.initialize()?;
    Ok(sim)
}

/// Seconds per step of the plain-array version of the same scene, at the ECS run's dt.
fn plain_per_step<D: Dim>(n: usize, h_over_dx: f64, steps: u64, dt: f64) -> f64 {
    let dx = 1.0 / n as f64;
    let (pts, vel) = particles::<D>(n);
    let mass = vec![ecsph::dim::pow_n::<D>(dx); pts.len()];
    let mut plain = ecsph::plain::PlainStep::<D>::new(
        pts,
        vel,
        mass,
        Domain::periodic(D::Vector::ZERO, D::Vector::splat(1.0)),
        SmoothingKernel::new(KernelKind::WendlandC2, h_over_dx * dx),
        Eos::new(WeaklyCompressible::linear(1.0, 10.0)),
        MU,
    );
    plain.step(dt); // the first evaluation, as the ECS scene's initialize
    let start = Instant::now();
    for _ in 0..steps {
        plain.step(dt);
    }
    start.elapsed().as_secs_f64() / steps as f64
}

/// Peak resident memory of the process (bytes), from /proc.
fn peak_rss() -> Option<u64> {
    rss_field("VmHWM:")
}

/// Current resident memory of the process (bytes).
fn current_rss() -> Option<u64> {
    rss_field("VmRSS:")
}

fn rss_field(field: &str) -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with(field))?;
    line.split_whitespace()
        .nth(1)?
        .parse::<u64>()
        .ok()
        .map(|kb| kb * 1024)
}

fn time_system<M>(world: &mut World, system: impl IntoSystem<(), (), M> + Copy, reps: u32) -> f64 {
    let start = Instant::now();
    for _ in 0..reps {
        world.run_system_once(system).expect("system runs");
    }
    start.elapsed().as_secs_f64() / reps as f64
}

fn measure<D: Dim>(n: usize, h_over_dx: f64, steps: u64, threads: usize) -> SphResult<()> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("pool");
    pool.install(|| {
        // The process holds nothing else: its peak is this scene's (less the binary's own).
        let rss_before = peak_rss().unwrap_or(0);
        let now_before = current_rss().unwrap_or(0);
        let mut sim = scene::<D>(n, h_over_dx)?;
        let count = sim.particle_count();
        let pairs = sim.world().resource::<NeighbourList<D>>().pair_count();
        let start = Instant::now();
        sim.run_steps(steps)?;
        let per_step = start.elapsed().as_secs_f64() / steps as f64;
        // Peak over set-up and stepping (set-up's temporaries included).
        let rss = peak_rss().unwrap_or(0).saturating_sub(rss_before);
        // What the running scene holds, set-up temporaries gone.
        let steady = current_rss().unwrap_or(0).saturating_sub(now_before);
        let rate = count as f64 / per_step;
        let dt = sim.clock().dt;
        // Each system alone on the same World.
        let world = sim.world_mut();
        let reps = 5;
        let parts = [
            ("kick_drift", time_system(world, kick_drift::<D>, reps)),
            ("neighbours", time_system(world, find_neighbours::<D>, reps)),
            ("density", time_system(world, summation_density::<D>, reps)),
            // The scene's own, statically dispatched EOS system.
            ("eos", time_system(world, equation_of_state::<WeaklyCompressible>, reps)),
            ("pressure", time_system(world, pressure_force::<D>, reps)),
            ("dissipation", time_system(world, dissipation::<D, MonaghanClearyGingold>, reps)),
            ("entropy", time_system(world, entropy_rate::<D>, reps)),
            ("kick", time_system(world, kick::<D>, reps)),
            ("timestep", time_system(world, time_step::<D>, reps)),
            ("diagnostics", time_system(world, diagnostics::<D>, reps)),
        ];
        let total: f64 = parts.iter().map(|p| p.1).sum();
        // The same EOS pass through the boxed, dynamically dispatched equation of state.
        let eos_dyn_over_static =
            time_system(world, equation_of_state::<Eos>, reps) / parts[3].1;
        drop(sim);
        let plain = plain_per_step::<D>(n, h_over_dx, steps, dt);
        let ratio = per_step / plain;
        let shares: Vec<String> = parts.iter().map(|(name, t)| format!("{name}={:.1}%", 100.0 * t / total)).collect();
        println!(
            "{} N={count:>8} threads={threads} neighbours={:.1}: {:.3e} particle-steps/s, {:.3e} pairs/s, {:.0} B/particle peak ({:.0} steady), ECS/plain {ratio:.3} (plain {:.3e} particle-steps/s); {}",
            D::NAME,
            pairs as f64 / count as f64,
            rate,
            pairs as f64 / per_step,
            rss as f64 / count as f64,
            steady as f64 / count as f64,
            count as f64 / plain,
            shares.join(" ")
        );
        println!(
            "RESULT case=bench dim={} n={count} threads={threads} neighbours={:.1} particle_steps_per_s={rate:.3e} pairs_per_s={:.3e} bytes_per_particle={:.0} steady_bytes_per_particle={:.0} ecs_over_plain={ratio:.3} plain_particle_steps_per_s={:.3e} eos_dyn_over_static={eos_dyn_over_static:.3} {}",
            D::N,
            pairs as f64 / count as f64,
            pairs as f64 / per_step,
            rss as f64 / count as f64,
            steady as f64 / count as f64,
            count as f64 / plain,
            parts.iter().map(|(name, t)| format!("share_{name}={:.3}", t / total)).collect::<Vec<_>>().join(" ")
        );
        Ok(())
    })
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    if let Some(one) = &args.one {
        let v: Vec<usize> = one
            .split(',')
            .map(|x| x.parse())
            .collect::<Result<_, _>>()?;
        let [dim, n, threads] = v[..] else {
            return Err("--one DIM,N,THREADS".into());
        };
        if dim == 2 {
            measure::<D2>(n, 1.3, args.steps, threads)?;
        } else {
            measure::<D3>(n, 1.2, args.steps.min(10), threads)?;
        }
        return Ok(());
    }
    let mut configs = vec![(2, 100), (2, 316), (3, 32)];
    if args.large {
        configs.extend([(2, 1000), (3, 64), (3, 100)]);
    }
    let exe = std::env::current_exe()?;
    for (dim, n) in configs {
        for threads in [1, 2] {
            let status = std::process::Command::new(&exe)
                .args([
                    "--one",
                    &format!("{dim},{n},{threads}"),
                    "--steps",
                    &args.steps.to_string(),
                ])
                .status()?;
            if !status.success() {
                return Err(format!("configuration {dim}D n={n} threads={threads} failed").into());
            }
        }
    }
    Ok(())
}
