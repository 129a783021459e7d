//! The measured step: the scene, the plain-array reference, each system alone, the half lists, the memory of the tables.

use super::*;

/// The particles of the scene: positions and velocities.
pub(crate) fn particles<D: Dim>(n: usize) -> (Vec<D::Vector>, Vec<D::Vector>) {
    let dx = 1.0 / n as f64;
    let mut pts = lattice::<D>([n; 3], dx);
    perturb(&mut pts, 0.05 * dx, 1);
    let mut rng = SplitMix64::new(2);
    let vel: Vec<D::Vector> = pts.iter().map(|_| rng.vector::<D::Vector>()).collect();
    (pts, vel)
}

pub(crate) const MU: f64 = 1e-3;

pub(crate) fn scene<D: Dim>(
    n: usize,
    h_over_dx: f64,
    separate: bool,
    half: bool,
    skin: Option<f64>,
) -> SphResult<Simulation<D>> {
    let dx = 1.0 / n as f64;
    let mut builder = Simulation::<D>::builder();
    if let Some(skin) = skin {
        builder = builder.add_plugin(NeighbourSkin { skin });
    }
    if separate {
        builder = builder.add_plugin(SeparatePairLoops);
    }
    if half {
        builder = builder.add_plugin(HalfPairLoops);
    }
    let mut sim = builder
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
    // The scene's input arrays are the caller's, not the simulation's: freed before the
    // first evaluation so that the peak memory is the simulation's own.
    drop((pts, vel));
    sim.initialize()?;
    Ok(sim)
}

/// Seconds per step of the plain-array version of the same scene, at the ECS run's dt.
pub(crate) fn plain_per_step<D: Dim>(n: usize, h_over_dx: f64, steps: u64, dt: f64) -> f64 {
    let mut plain = plain_scene::<D>(n, h_over_dx);
    plain.step(dt); // the first evaluation, as the ECS scene's initialize
    let start = Instant::now();
    for _ in 0..steps {
        plain.step(dt);
    }
    start.elapsed().as_secs_f64() / steps as f64
}

/// The bench scene over plain arrays.
pub(crate) fn plain_scene<D: Dim>(n: usize, h_over_dx: f64) -> ecsph::plain::PlainStep<D> {
    let dx = 1.0 / n as f64;
    let (pts, vel) = particles::<D>(n);
    let mass = vec![ecsph::dim::pow_n::<D>(dx); pts.len()];
    ecsph::plain::PlainStep::<D>::new(
        pts,
        vel,
        mass,
        Domain::periodic(D::Vector::ZERO, D::Vector::splat(1.0)),
        SmoothingKernel::new(KernelKind::WendlandC2, h_over_dx * dx),
        Eos::new(WeaklyCompressible::linear(1.0, 10.0)),
        MU,
    )
}

/// `--half`: the plain step on full and on half lists, alternated, at the time step of the
/// scene's first step (fixed, so both runs take the same steps).
pub(crate) fn half_list<D: Dim>(n: usize, h_over_dx: f64, steps: u64, threads: usize) {
    let dt = {
        let mut sim = scene::<D>(n, h_over_dx, false, false, None).expect("scene");
        sim.run_steps(1).expect("step");
        sim.clock().dt
    };
    let mut best = [f64::INFINITY; 2];
    let mut runs: [Vec<ecsph::plain::PlainStep<D>>; 2] = [Vec::new(), Vec::new()];
    for _ in 0..3 {
        for (k, half) in [false, true].into_iter().enumerate() {
            let mut plain = plain_scene::<D>(n, h_over_dx).with_half_list(half);
            plain.step(dt);
            for _ in 0..steps {
                let t = Instant::now();
                plain.step(dt);
                best[k] = best[k].min(t.elapsed().as_secs_f64());
            }
            runs[k] = vec![plain];
        }
    }
    let (full, half) = (&runs[0][0], &runs[1][0]);
    let count = full.len() as f64;
    // The two runs in id order: how far the summation order moved them after `steps + 1`.
    let by_id = |p: &ecsph::plain::PlainStep<D>| {
        let mut v: Vec<(u64, D::Vector, D::Vector)> = (0..p.len())
            .map(|i| (p.id[i], p.state.position[i], p.state.velocity[i]))
            .collect();
        v.sort_by_key(|x| x.0);
        v
    };
    let (a, b) = (by_id(full), by_id(half));
    let umax = a.iter().map(|x| x.2.length()).fold(0.0, f64::max);
    let du = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x.2 - y.2).length())
        .fold(0.0, f64::max)
        / umax;
    let dk = (full.kinetic - half.kinetic).abs() / full.kinetic;
    println!(
        "{} N={count:.0} threads={threads}: full list {:.3e}, half list {:.3e} particle-steps/s (best step of {steps}, three alternations): half/full {:.3}; after {} steps max |du|/|u|max {du:.1e}, kinetic energy {dk:.1e} apart; pairs stored {} / {}",
        D::NAME,
        count / best[0],
        count / best[1],
        best[0] / best[1],
        steps + 1,
        half.pair_count(),
        full.pair_count(),
    );
    println!(
        "RESULT case=half_list dim={} n={count:.0} threads={threads} full_particle_steps_per_s={:.3e} half_particle_steps_per_s={:.3e} half_over_full={:.3} velocity_difference={du:.2e} kinetic_difference={dk:.2e}",
        D::N,
        count / best[0],
        count / best[1],
        best[0] / best[1],
    );
}

/// The gathers the fused pass (`pressure_and_dissipation`) makes before its pair loop, on
/// one thread as there: `p V^2` and `(u, V)` of every fluid particle written at its dense
/// index (`ecsph::systems::gather`), the walls' (none here) left out.
pub(crate) fn fused_gathers<D: Dim>(
    list: Res<NeighbourList<D>>,
    particles: ecsph::systems::dissipation::fused::FusedQuery<D>,
    mut pv2: Local<Vec<f64>>,
    mut vel: Local<Vec<(D::Vector, f64)>>,
) {
    use ecsph::systems::gather;
    gather(
        &mut pv2,
        list.len(),
        particles
            .iter()
            .map(|(d, _, v, p, ..)| (d.0, p.0 * v.0 * v.0)),
    );
    gather(
        &mut vel,
        list.len(),
        particles.iter().map(|(d, u, v, ..)| (d.0, (u.0, v.0))),
    );
}

/// What bevy's tables hold per fluid particle: each table component's size plus the two
/// change ticks bevy_ecs 0.20 keeps per component and entity (added and changed, 4 B each),
/// averaged over the fluid particles; the tables' entity column and bevy's entity metadata
/// are not counted. `(bytes per particle, components of the largest fluid archetype)`.
pub(crate) fn table_bytes(world: &World) -> (f64, usize) {
    use bevy_ecs::change_detection::Tick;
    let Some(fluid) = world.components().component_id::<Fluid>() else {
        return (0.0, 0);
    };
    let (mut bytes, mut particles, mut most) = (0usize, 0usize, 0usize);
    for a in world.archetypes().iter() {
        if a.is_empty() || !a.contains(fluid) {
            continue;
        }
        let per: usize = a
            .table_components()
            .map(|id| {
                world
                    .components()
                    .get_info(id)
                    .map_or(0, |c| c.layout().size())
                    + 2 * std::mem::size_of::<Tick>()
            })
            .sum();
        bytes += per * a.len() as usize;
        particles += a.len() as usize;
        most = most.max(a.table_components().count());
    }
    (bytes as f64 / particles.max(1) as f64, most)
}

/// Seconds per run of `system` on `world`, as it runs inside a step: registered once, so that
/// its `Local` scratch persists (a `run_system_once` per repetition would time the scratch's
/// allocation too), and run once before the timing.
pub(crate) fn time_system<M>(
    world: &mut World,
    system: impl IntoSystem<(), (), M> + 'static,
    reps: u32,
) -> f64 {
    let id = world.register_system(system);
    world.run_system(id).expect("system runs");
    let start = Instant::now();
    for _ in 0..reps {
        world.run_system(id).expect("system runs");
    }
    let t = start.elapsed().as_secs_f64() / reps as f64;
    world.unregister_system(id).expect("registered above");
    t
}

/// Seconds per run of each of `systems` when they run once each per pass, in the given order
/// (a step's), `reps` passes after one untimed pass: each finds the caches as the systems
/// before it left them (against [`time_system`]'s runs of one system in a row).
pub(crate) fn time_in_sequence(
    world: &mut World,
    systems: &[(&'static str, SystemId)],
    reps: u32,
) -> Vec<(&'static str, f64)> {
    for &(_, id) in systems {
        world.run_system(id).expect("system runs");
    }
    let mut seconds = vec![0.0; systems.len()];
    for _ in 0..reps {
        for (t, &(_, id)) in seconds.iter_mut().zip(systems) {
            let start = Instant::now();
            world.run_system(id).expect("system runs");
            *t += start.elapsed().as_secs_f64();
        }
    }
    systems
        .iter()
        .zip(seconds)
        .map(|(&(name, _), t)| (name, t / reps as f64))
        .collect()
}

pub(crate) fn measure<D: Dim>(
    n: usize,
    h_over_dx: f64,
    steps: u64,
    threads: usize,
    separate: bool,
    half: bool,
    skin: Option<f64>,
) -> SphResult<()> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("pool");
    pool.install(|| {
        // The process holds nothing else: its peak is this scene's (less the binary's own).
        let rss_before = peak_rss().unwrap_or(0);
        let now_before = current_rss().unwrap_or(0);
        let mut sim = scene::<D>(n, h_over_dx, separate, half, skin)?;
        let count = sim.particle_count();
        let pairs = sim.world().resource::<NeighbourList<D>>().pair_count();
        let builds_before = sim.world().resource::<NeighbourList<D>>().builds;
        // Each step timed on its own: the mean is the figure; the fastest step is the one
        // least disturbed on a shared machine (`best_particle_steps_per_s`).
        let mut best = f64::INFINITY;
        let start = Instant::now();
        for _ in 0..steps {
            let t = Instant::now();
            sim.run_steps(1)?;
            best = best.min(t.elapsed().as_secs_f64());
        }
        let per_step = start.elapsed().as_secs_f64() / steps as f64;
        let builds_per_step = (sim.world().resource::<NeighbourList<D>>().builds - builds_before)
            as f64
            / steps as f64;
        // Peak over set-up and stepping (set-up's temporaries included).
        let rss = peak_rss().unwrap_or(0).saturating_sub(rss_before);
        // What the running scene holds, set-up temporaries gone.
        let steady = current_rss().unwrap_or(0).saturating_sub(now_before);
        let rate = count as f64 / per_step;
        let (table, components) = table_bytes(sim.world());
        // Of the tables' bytes, bevy's two change ticks per component and particle.
        let ticks = components * 2 * std::mem::size_of::<bevy_ecs::change_detection::Tick>();
        let list_bytes = sim.world().resource::<NeighbourList<D>>().memory().total() as f64
            / count as f64;
        let dt = sim.clock().dt;
        // Each system alone on the same World.
        let world = sim.world_mut();
        let reps = 5;
        // The fused pass (the default) is reported as `pressure_dissipation`, the separate
        // passes as `pressure` and `dissipation`.
        let forces = if separate {
            vec![
                ("pressure", time_system(world, pressure_force::<D>, reps)),
                ("dissipation", time_system(world, dissipation::<D, MonaghanClearyGingold>, reps)),
            ]
        } else {
            vec![(
                "pressure_dissipation",
                time_system(world, pressure_and_dissipation::<D, MonaghanClearyGingold>, reps),
            )]
        };
        let mut parts = vec![
            ("kick_drift", time_system(world, kick_drift::<D>, reps)),
            ("neighbours", time_system(world, find_neighbours::<D>, reps)),
            ("density", time_system(world, summation_density::<D>, reps)),
            // The scene's own, statically dispatched EOS system.
            ("eos", time_system(world, equation_of_state::<WeaklyCompressible>, reps)),
        ];
        parts.extend(forces);
        parts.extend([
            ("entropy", time_system(world, entropy_rate::<D>, reps)),
            ("kick", time_system(world, kick::<D>, reps)),
            ("timestep", time_system(world, time_step::<D>, reps)),
            ("diagnostics", time_system(world, diagnostics::<D>, reps)),
        ]);
        let total: f64 = parts.iter().map(|p| p.1).sum();
        // The same systems once each per pass in the step's order: each then finds the caches
        // as the systems before it left them, not warm from its own previous run.
        let mut order = vec![
            ("kick_drift", world.register_system(kick_drift::<D>)),
            ("neighbours", world.register_system(find_neighbours::<D>)),
            ("density", world.register_system(summation_density::<D>)),
            ("eos", world.register_system(equation_of_state::<WeaklyCompressible>)),
        ];
        if separate {
            order.push(("pressure", world.register_system(pressure_force::<D>)));
            order.push((
                "dissipation",
                world.register_system(dissipation::<D, MonaghanClearyGingold>),
            ));
        } else {
            order.push((
                "pressure_dissipation",
                world.register_system(pressure_and_dissipation::<D, MonaghanClearyGingold>),
            ));
        }
        order.extend([
            ("entropy", world.register_system(entropy_rate::<D>)),
            ("kick", world.register_system(kick::<D>)),
            ("timestep", world.register_system(time_step::<D>)),
            ("diagnostics", world.register_system(diagnostics::<D>)),
        ]);
        let in_sequence = time_in_sequence(world, &order, reps);
        for (_, id) in order {
            world.unregister_system(id).expect("registered above");
        }
        // The fused pass's serial part: its gathers of `p V^2` and `(u, V)` into cell order.
        let gathers = time_system(world, fused_gathers::<D>, reps);
        // The same EOS pass through the boxed, dynamically dispatched equation of state.
        let eos_dyn_over_static =
            time_system(world, equation_of_state::<Eos>, reps) / parts[3].1; // parts[3]: eos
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
            "RESULT case=bench dim={} n={count} threads={threads} pair_loops={} skin={} builds_per_step={builds_per_step:.3} neighbours={:.1} particle_steps_per_s={rate:.3e} best_particle_steps_per_s={:.3e} pairs_per_s={:.3e} bytes_per_particle={:.0} steady_bytes_per_particle={:.0} table_bytes_per_particle={table:.0} table_tick_bytes_per_particle={ticks} table_components={components} list_bytes_per_particle={list_bytes:.0} ecs_over_plain={ratio:.3} plain_particle_steps_per_s={:.3e} eos_dyn_over_static={eos_dyn_over_static:.3} ns_fused_gathers={:.1} {} {} {} cpu={}",
            D::N,
            if half { "half" } else if separate { "separate" } else { "fused" },
            skin.unwrap_or(0.0),
            pairs as f64 / count as f64,
            count as f64 / best,
            pairs as f64 / per_step,
            rss as f64 / count as f64,
            steady as f64 / count as f64,
            count as f64 / plain,
            1e9 * gathers / count as f64,
            parts.iter().map(|(name, t)| format!("share_{name}={:.3}", t / total)).collect::<Vec<_>>().join(" "),
            parts.iter().map(|(name, t)| format!("ns_{name}={:.1}", 1e9 * t / count as f64)).collect::<Vec<_>>().join(" "),
            in_sequence.iter().map(|(name, t)| format!("seq_ns_{name}={:.1}", 1e9 * t / count as f64)).collect::<Vec<_>>().join(" "),
            cpu()
        );
        Ok(())
    })
}
