//! Speed of the full model: particle-steps/s, pair interactions/s, each system's share of a
//! step, peak memory per particle, 1 against 2 threads.
//!
//! ```text
//! cargo run --release --features studies --example bench                 # 2D N = 1e4, 1e5; 3D 32^3
//! cargo run --release --features studies --example bench -- --large      # adds 2D 1e6, 3D 64^3, 100^3
//! cargo run --release --features studies --example bench -- --roofline   # flops and bytes against this core's peaks
//! cargo run --release --features studies --example bench -- --neighbours # the neighbour build alone
//! cargo run --release --features studies --example bench -- --layout     # the density pass: gathers, scatter, arithmetic
//! ```
//! Each configuration also runs the same step over plain arrays (`ecsph::plain`, no ECS,
//! same pair loops, bit-identical results) on the same particles: `ecs_over_plain` is the
//! ratio of the time per step.
//! Scene: periodic box, Wendland C2, h/dx = 1.3 (2D, ~20 neighbours) or 1.2 (3D), linear
//! EOS, MCG, pairwise-split entropy heating, diagnostics; random velocities of 0.1 c0 on a
//! perturbed lattice. The per-system shares come from running each system of the step alone
//! on the same World (registered once, so that their scratch persists as in a step), so they
//! add up to about the step.

use bevy_ecs::prelude::*;
use bevy_ecs::system::SystemId;
mod common;

use clap::Parser;
use ecsph::dim::{D2, D3, Dim};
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
    /// Run one configuration `DIM,N,THREADS` in this process, `N` particles per side (`N^DIM`
    /// in all); the driver starts one process per configuration so that each peak-memory
    /// reading is its own.
    #[arg(long)]
    one: Option<String>,
    /// The roofline: this core's measured peak multiply-add rate and memory bandwidth, the
    /// full model's flops and bytes per particle-step counted from the code, and the fractions
    /// of both limits that 2D 1e5 and 3D 32^3 reach on 1 thread; then both probes on two
    /// threads at once (the machine's own two-thread ceiling) against the scenes' speed-up.
    #[arg(long)]
    roofline: bool,
    /// The neighbour build alone (`NeighbourList::rebuild`, best of 40 on 1 thread), 2D 1e5
    /// at h/dx 1.3 and 3D 32^3 at 1.2: ns per particle and candidates tested per particle;
    /// then each pair loop (density, pressure, MCG) alone on that list, ns per particle.
    /// Then the half-list build of the `--one --half-pairs --skin 0.1` scenes (2D 316^2, 3D
    /// 64^3, radius `1.1 R`) on 1 and 2 threads, alternated, best of 30 each: the build's own
    /// two-thread speed-up.
    #[arg(long)]
    neighbours: bool,
    /// The equation of state's slice forms alone (the scenes' linear liquid, 99856 particles
    /// within 1% of rho0, best of 50 on 1 thread, ns per particle): `energies` in blocks of
    /// 128 (what the diagnostics call), `pressures_and_temperatures` in blocks of 64 (the EOS
    /// system), and `math::exp_in_place` / `math::ln_in_place` over the whole slice.
    #[arg(long)]
    eos: bool,
    /// Where the density pass's time per pair goes (2D 316^2 at h/dx 1.3, 3D 32^3 and 64^3 at
    /// 1.2, on 1 and 2 threads): the pass as it is against the same sums over `j`'s data packed in list order
    /// and over the squared distances alone, with and without the half list's scatter.
    #[arg(long)]
    layout: bool,
    /// h/dx of `--one` (default 1.3 in 2D, ~20 neighbours; 1.2 in 3D, ~59): another value
    /// matches a peer's neighbour count (`examples/peers/peers.py`).
    #[arg(long)]
    h_over_dx: Option<f64>,
    /// Run the pressure force and the dissipation as two pair passes (`SeparatePairLoops`)
    /// instead of the default fused pass.
    #[arg(long)]
    separate: bool,
    /// `--one` with each pair stored once (`HalfPairLoops`): half neighbour lists and the
    /// half-list density and force passes.
    #[arg(long)]
    half_pairs: bool,
    /// `--one` with a Verlet skin (`NeighbourSkin`, a fraction of the kernel support): the
    /// list is built with radius `R (1 + skin)` and kept while the particles move less than
    /// half the skin; `builds_per_step=` says how often it was rebuilt.
    #[arg(long)]
    skin: Option<f64>,
    /// Each pair once, `DIM,N,THREADS`: the plain-array step on the full list and on a half
    /// list (`PlainStep::with_half_list`), alternated three times in this process; best step
    /// of each and their ratio, and how far the two runs' states drift apart (round-off).
    #[arg(long)]
    half: Option<String>,
}

/// Floating-point operations (add, sub, mul, div, sqrt: one each) per ordered pair of each pair
/// loop, counted from the code for dimension `n`; per candidate of the neighbour scan; and
/// per particle outside the pair loops (EOS, kick-drift-kick, time step, diagnostics).
struct Counts {
    candidate: f64,
    density: f64,
    pressure: f64,
    dissipation: f64,
    particle: f64,
    /// Bytes each step's systems stream per particle (components and scratch read or
    /// written once each), neighbour list excluded; `4` bytes per stored neighbour are added
    /// once for the write and once per pair loop that reads it.
    bytes: f64,
}

fn counts(n: usize) -> Counts {
    let n = n as f64;
    Counts {
        // r_i - r_j (n), its square (2n - 1).
        candidate: 3.0 * n - 1.0,
        // separation n, |r| 2n (sqrt included), W: q, q/2, 1 - q/2, t^2, t^4, 2q, 2q + 1,
        // product, alpha (9), the sum 1.
        density: 3.0 * n + 10.0,
        // Fused into the dissipation pass (the default), which computes the separation, |r|
        // and F: p_i V_i^2 + p_j V_j^2 (1), times F (1), r_ij times it (n), the sum (n). (The
        // separate pass adds separation n, |r| 2n and F 7.)
        pressure: 2.0 * n + 2.0,
        // separation n, r^2 2n - 1, u_ij n, u.r 2n - 1, coefficient and / r^2 (2), r_ij times
        // it (n), sqrt 1, F 7, V_j 1, Q_ij n, the sums n + 2n (heat: u.Q, 2n - 1, and 1).
        dissipation: 11.0 * n + 9.0,
        // EOS (about 10), kick-drift-kick (6n + 6), time step (2n + 4), diagnostics (3n + 6).
        particle: 11.0 * n + 26.0,
        // 29 vectors (8n bytes each) and 364 bytes of scalars and indices, summed over the
        // systems of the step (see BENCHMARKS.md, "Roofline"; the fused pass reads the dense
        // index and reads and writes the force once, where the separate passes do it twice).
        bytes: 29.0 * 8.0 * n + 364.0,
    }
}

/// This core's multiply-add rate (flop/s): 32 independent `x = x * m + a` chains (no FMA
/// contraction, as in ecsph's loops), built for the baseline target (two f64 lanes on x86-64)
/// and, where the CPU has AVX2, once more for four lanes (what ecsph's pair loops run on
/// there). Best of 5 each: `(two lanes, four lanes)`; four lanes is `None` without AVX2.
fn probe_flops() -> (f64, Option<f64>) {
    const ITERS: u64 = 20_000_000;
    #[inline(always)]
    fn chains() -> f64 {
        let mut best = f64::INFINITY;
        let mut acc = [1.0f64; 32];
        for _ in 0..5 {
            let (m, a) = (
                std::hint::black_box(0.999_999_9),
                std::hint::black_box(1e-9),
            );
            let start = Instant::now();
            for _ in 0..ITERS {
                for x in acc.iter_mut() {
                    *x = *x * m + a;
                }
            }
            std::hint::black_box(&acc);
            best = best.min(start.elapsed().as_secs_f64());
        }
        (ITERS * 32 * 2) as f64 / best
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn wide() -> f64 {
        chains()
    }
    #[cfg(target_arch = "x86_64")]
    let four = std::arch::is_x86_feature_detected!("avx2").then(|| {
        // SAFETY: AVX2 checked.
        unsafe { wide() }
    });
    #[cfg(not(target_arch = "x86_64"))]
    let four = None;
    (chains(), four)
}

/// This core's memory bandwidth (bytes/s): STREAM triad `a = b + s c` over three arrays of
/// 2^24 f64 (128 MiB each, far beyond the caches), 24 bytes per element as STREAM counts
/// them. Best of 5.
fn probe_bandwidth() -> f64 {
    let n = 1 << 24;
    let (mut a, b, c) = (vec![0.0f64; n], vec![1.0f64; n], vec![2.0f64; n]);
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let s = std::hint::black_box(3.0);
        let start = Instant::now();
        for ((x, y), z) in a.iter_mut().zip(&b).zip(&c) {
            *x = y + s * z;
        }
        std::hint::black_box(&a);
        best = best.min(start.elapsed().as_secs_f64());
    }
    (24 * n) as f64 / best
}

/// What this machine gives a second thread: the multiply-add probe (two lanes, 32 chains per
/// thread) and the triad (the three arrays split in `threads` parts) run on `threads` threads at
/// once, timed from a common start to the last thread's finish. Best of 5 each:
/// `(flop/s, bytes/s)`. Their ratio to one thread bounds the speed-up of any code, ecsph's
/// included, that is compute-bound or bandwidth-bound on this machine.
fn probe_threads(threads: usize) -> (f64, f64) {
    use std::hint::black_box;
    use std::sync::Barrier;
    use std::thread;
    const ITERS: u64 = 20_000_000;
    let mut best_flops = f64::INFINITY;
    for _ in 0..5 {
        let barrier = Barrier::new(threads + 1);
        let start = thread::scope(|scope| {
            for _ in 0..threads {
                let barrier = &barrier;
                scope.spawn(move || {
                    let mut acc = [1.0f64; 32];
                    let (m, a) = (black_box(0.999_999_9), black_box(1e-9));
                    barrier.wait();
                    for _ in 0..ITERS {
                        for x in acc.iter_mut() {
                            *x = *x * m + a;
                        }
                    }
                    black_box(&acc);
                });
            }
            barrier.wait();
            Instant::now()
        });
        best_flops = best_flops.min(start.elapsed().as_secs_f64());
    }
    let n = 1 << 24;
    let (mut a, b, c) = (vec![0.0f64; n], vec![1.0f64; n], vec![2.0f64; n]);
    let chunk = n.div_ceil(threads);
    let mut best_triad = f64::INFINITY;
    for _ in 0..5 {
        let barrier = Barrier::new(threads + 1);
        let start = thread::scope(|scope| {
            for ((x, y), z) in a
                .chunks_mut(chunk)
                .zip(b.chunks(chunk))
                .zip(c.chunks(chunk))
            {
                let barrier = &barrier;
                scope.spawn(move || {
                    let s = black_box(3.0);
                    barrier.wait();
                    for ((x, y), z) in x.iter_mut().zip(y).zip(z) {
                        *x = y + s * z;
                    }
                    black_box(&x);
                });
            }
            barrier.wait();
            Instant::now()
        });
        best_triad = best_triad.min(start.elapsed().as_secs_f64());
    }
    (
        (threads as u64 * ITERS * 32 * 2) as f64 / best_flops,
        (24 * n) as f64 / best_triad,
    )
}

/// Particle-steps/s, neighbours and candidates per particle of the bench scene on `threads`
/// threads.
fn rate_of<D: Dim>(
    n: usize,
    h_over_dx: f64,
    steps: u64,
    threads: usize,
) -> SphResult<(f64, f64, f64)> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("pool");
    pool.install(|| {
        let mut sim = scene::<D>(n, h_over_dx, false, false, None)?;
        let count = sim.particle_count() as f64;
        let mut best = f64::INFINITY;
        for _ in 0..3 {
            let start = Instant::now();
            sim.run_steps(steps)?;
            best = best.min(start.elapsed().as_secs_f64() / steps as f64);
        }
        let list = sim.world().resource::<NeighbourList<D>>();
        Ok((
            count / best,
            list.pair_count() as f64 / count,
            list.candidates as f64 / count,
        ))
    })
}

/// The half-list build of the `--one --half-pairs --skin 0.1` scene, `n` particles per side,
/// on 1 and 2 threads (alternated, best of 30 each), and the two lists compared.
fn build_on_threads<D: Dim>(n: usize, h_over_dx: f64) -> Result<(), Box<dyn std::error::Error>> {
    let (pts, _) = particles::<D>(n);
    let ids: Vec<u64> = (0..pts.len() as u64).collect();
    let domain = Domain::<D>::periodic(D::Vector::ZERO, D::Vector::splat(1.0));
    let radius = 1.1 * 2.0 * h_over_dx / n as f64;
    let pools = [1, 2].map(|t| rayon::ThreadPoolBuilder::new().num_threads(t).build());
    let [Ok(one), Ok(two)] = pools else {
        return Err("cannot start the thread pools".into());
    };
    let mut lists = [NeighbourList::<D>::default(), NeighbourList::<D>::default()];
    let mut best = [f64::INFINITY; 2];
    for _ in 0..30 {
        for (k, pool) in [&one, &two].into_iter().enumerate() {
            let list = &mut lists[k];
            let took = pool.install(|| {
                let start = Instant::now();
                list.rebuild_half(&pts, &ids, &domain, radius);
                start.elapsed().as_secs_f64()
            });
            best[k] = best[k].min(took);
        }
    }
    let same = lists[0].offsets == lists[1].offsets
        && lists[0].dense == lists[1].dense
        && (0..lists[0].len()).all(|i| lists[0].of(i) == lists[1].of(i));
    if !same {
        return Err("the half lists built on 1 and 2 threads differ".into());
    }
    let count = pts.len() as f64;
    let [ns_1, ns_2] = best.map(|b| b * 1e9 / count);
    println!(
        "{}: half list build ({} particles, radius 1.1 R) {ns_1:.1} ns per particle on 1 thread, {ns_2:.1} on 2: {:.2}x",
        D::NAME,
        pts.len(),
        ns_1 / ns_2
    );
    println!(
        "RESULT case=neighbour_build_threads dim={} n={} half_build_ns_1_thread={ns_1:.1} half_build_ns_2_threads={ns_2:.1} speedup_2_threads={:.3}",
        D::N,
        pts.len(),
        ns_1 / ns_2
    );
    Ok(())
}

fn neighbour_build<D: Dim>(n: usize, h_over_dx: f64) {
    let (pts, _) = particles::<D>(n);
    let ids: Vec<u64> = (0..pts.len() as u64).collect();
    let domain = Domain::<D>::periodic(D::Vector::ZERO, D::Vector::splat(1.0));
    let radius = 2.0 * h_over_dx / n as f64;
    let mut list = NeighbourList::<D>::default();
    let mut best = f64::INFINITY;
    for _ in 0..40 {
        let start = Instant::now();
        list.rebuild(&pts, &ids, &domain, radius);
        best = best.min(start.elapsed().as_secs_f64());
    }
    let count = pts.len() as f64;
    // The three pair loops of the full model on the same list, each best of 40.
    use ecsph::kernel::WendlandC2;
    use ecsph::systems::density::kernel_sums;
    use ecsph::systems::dissipation::{WallPairs, dissipation_sums};
    use ecsph::systems::pressure::pressure_sums;
    let h = h_over_dx / n as f64;
    let best_of = |f: &mut dyn FnMut()| {
        (0..40)
            .map(|_| {
                let start = Instant::now();
                f();
                start.elapsed().as_secs_f64()
            })
            .fold(f64::INFINITY, f64::min)
            * 1e9
            / count
    };
    // Each pass on the machine's widest lanes, then on the portable ones (same results).
    let mut timed = Vec::new();
    for portable in [false, true] {
        ecsph::simd::set_portable(portable);
        let mut sums = Vec::new();
        let density = best_of(&mut || kernel_sums::<D, WendlandC2>(&list, h, &mut sums));
        let pv2: Vec<f64> = sums.iter().map(|s| 1e3 / (s * s)).collect();
        let mut force = Vec::new();
        let pressure = best_of(&mut || pressure_sums::<D, WendlandC2>(&list, h, &pv2, &mut force));
        let (_, vel) = particles::<D>(n);
        let vel: Vec<(D::Vector, f64)> = (0..list.len())
            .map(|d| (vel[list.ids[d] as usize], 1.0 / sums[d]))
            .collect();
        let mut out = Vec::new();
        let model = MonaghanClearyGingold::new(MU);
        let dissipation = best_of(&mut || {
            dissipation_sums::<D, WendlandC2, MonaghanClearyGingold>(
                &list,
                h,
                model,
                &vel,
                WallPairs::None,
                &[],
                &mut out,
            )
        });
        // Pressure and dissipation fused into one pass (the default).
        let mut both = Vec::new();
        let fused = best_of(&mut || {
            ecsph::systems::dissipation::fused::pressure_dissipation_sums::<
                D,
                WendlandC2,
                MonaghanClearyGingold,
                _,
            >(
                &list,
                h,
                model,
                &ecsph::systems::dissipation::Unweighted,
                &pv2,
                &vel,
                WallPairs::None,
                &[],
                &mut both,
            )
        });
        // The fourth-moment correction (the Colagrossi2017 scheme's default): its own pass and
        // the dissipation pass with the weighted pairs.
        use ecsph::systems::dissipation::fourth_moment::fourth_moment_coefficients;
        let volume: Vec<f64> = sums.iter().map(|s| 1.0 / s).collect();
        let mut correction = FourthMomentCorrection::<D>::default();
        let correct = best_of(&mut || {
            fourth_moment_coefficients::<D, WendlandC2>(
                &list,
                h,
                &volume,
                true,
                &mut correction.coefficients,
            );
        });
        let weighted = if D::N == 2 {
            weighted_pass::<D, 5>(&list, h, &correction, &vel, &mut out, &best_of)
        } else {
            weighted_pass::<D, 15>(&list, h, &correction, &vel, &mut out, &best_of)
        };
        timed.push((density, pressure, dissipation, correct, weighted, fused));
    }
    ecsph::simd::set_portable(false);
    let (density, pressure, dissipation, correct, weighted, fused) = timed[0];
    let (density_p, pressure_p, dissipation_p, _, weighted_p, fused_p) = timed[1];
    // Each pair once: the half list's build and its density and fused passes (widest lanes).
    let mut half = NeighbourList::<D>::default();
    let half_build = best_of(&mut || half.rebuild_half(&pts, &ids, &domain, radius));
    let (half_density, half_fused) = {
        use ecsph::systems::density::half_kernel_sums;
        use ecsph::systems::dissipation::fused::half_pressure_dissipation_sums;
        let mut sums = Vec::new();
        let density = best_of(&mut || half_kernel_sums::<D, WendlandC2>(&half, h, &mut sums));
        let pv2: Vec<f64> = sums.iter().map(|s| 1e3 / (s * s)).collect();
        let (_, vel) = particles::<D>(n);
        let vel: Vec<(D::Vector, f64)> = (0..half.len())
            .map(|d| (vel[half.ids[d] as usize], 1.0 / sums[d]))
            .collect();
        let model = MonaghanClearyGingold::new(MU);
        let mut both = Vec::new();
        let fused = best_of(&mut || {
            half_pressure_dissipation_sums::<D, WendlandC2, MonaghanClearyGingold>(
                &half, h, model, &pv2, &vel, &mut both,
            )
        });
        (density, fused)
    };
    println!(
        "{}: half list build {half_build:.1} ns ({:.1} candidates), density {half_density:.1} ns, pressure + dissipation {half_fused:.1} ns per particle ({} chunks); full list build {:.1} ns, density {density:.1} ns, pressure + dissipation {fused:.1} ns",
        D::NAME,
        half.candidates as f64 / count,
        half.scatter_chunks(),
        best * 1e9 / count,
    );
    println!(
        "RESULT case=neighbour_build dim={} n={} neighbours={:.1} candidates={:.1} ns_per_particle={:.1} density_ns={density:.1} pressure_ns={pressure:.1} dissipation_ns={dissipation:.1} pressure_dissipation_ns={fused:.1} fourth_moment_ns={correct:.1} weighted_dissipation_ns={weighted:.1} simd={} portable_density_ns={density_p:.1} portable_pressure_ns={pressure_p:.1} portable_dissipation_ns={dissipation_p:.1} portable_pressure_dissipation_ns={fused_p:.1} portable_weighted_dissipation_ns={weighted_p:.1} half_build_ns={half_build:.1} half_candidates={:.1} half_density_ns={half_density:.1} half_pressure_dissipation_ns={half_fused:.1}",
        D::N,
        pts.len(),
        list.pair_count() as f64 / count,
        list.candidates as f64 / count,
        best * 1e9 / count,
        if ecsph::simd::avx2() {
            "avx2"
        } else {
            "portable"
        },
        half.candidates as f64 / count,
    );
}

/// The MCG pair pass weighted by `correction`'s rows of `NQ`, timed by `best_of` (ns per particle).
fn weighted_pass<D: Dim, const NQ: usize>(
    list: &NeighbourList<D>,
    h: f64,
    correction: &FourthMomentCorrection<D>,
    vel: &[(D::Vector, f64)],
    out: &mut Vec<(D::Vector, f64)>,
    best_of: &dyn Fn(&mut dyn FnMut()) -> f64,
) -> f64 {
    use ecsph::kernel::WendlandC2;
    use ecsph::systems::dissipation::{WallPairs, weighted_dissipation_sums};
    let rows = correction.rows::<NQ>();
    let model = MonaghanClearyGingold::new(MU);
    best_of(&mut || {
        weighted_dissipation_sums::<D, WendlandC2, MonaghanClearyGingold, _>(
            list,
            h,
            model,
            &rows,
            vel,
            WallPairs::None,
            &[],
            out,
        )
    })
}

/// Where the density pass's time per pair goes, the smallest pair pass of the step
/// (`--layout`, on `threads` threads, the machine's widest lanes, best of 40, ns per particle). On the
/// full list: the pass as it is (`j`'s position loaded through the list's index, a gather),
/// the same sums over `j`'s positions copied beforehand into one array in list order
/// (contiguous loads: what a layout with `j`'s data packed per pair would give), and over the
/// squared distances copied the same way (the square root, the kernel and the sum alone). On
/// the half list the same three, each with and without the scatter of the pair's term to `j`.
/// Also the copy itself (a gather of every stored pair's position), which a packed layout
/// would pay once per step, since the positions change every step.
fn pair_layout<D: Dim>(n: usize, h_over_dx: f64, threads: usize) {
    use ecsph::kernel::WendlandC2;
    use ecsph::simd::{Lanes, ParticleLoop, ScatterLoop};
    use ecsph::systems::density::{half_kernel_sums, kernel_sums};
    let (pts, _) = particles::<D>(n);
    let ids: Vec<u64> = (0..pts.len() as u64).collect();
    let domain = Domain::<D>::periodic(D::Vector::ZERO, D::Vector::splat(1.0));
    let radius = 2.0 * h_over_dx / n as f64;
    let h = h_over_dx / n as f64;
    let count = pts.len() as f64;
    let best_of = |f: &mut dyn FnMut()| {
        (0..40)
            .map(|_| {
                let start = Instant::now();
                f();
                start.elapsed().as_secs_f64()
            })
            .fold(f64::INFINITY, f64::min)
            * 1e9
            / count
    };
    let kern = KernelEval::<D, WendlandC2>::new(h);

    /// `j`'s position as `i` sees it (minimum image applied) and `r_ij^2`, per stored pair in
    /// list order; `gathered`: `positions[j]` per stored pair (the copy a packed layout makes).
    fn pack<D: Dim>(list: &NeighbourList<D>, pj: &mut Vec<D::Vector>, r2: &mut Vec<f64>) {
        pj.clear();
        r2.clear();
        for i in 0..list.len() {
            let pi = list.positions[i];
            for &j in list.of(i) {
                let rij = list.separation(i, j as usize);
                pj.push(pi - rij);
                r2.push(rij.length_squared());
            }
        }
    }
    fn gather<D: Dim>(list: &NeighbourList<D>, out: &mut Vec<D::Vector>) {
        out.clear();
        for i in 0..list.len() {
            out.extend(list.of(i).iter().map(|&j| list.positions[j as usize]));
        }
    }

    /// Sums over packed positions (`R2 = false`) or packed squared distances (`R2 = true`).
    struct Packed<'a, D: Dim, const R2: bool> {
        list: &'a NeighbourList<D>,
        pj: &'a [D::Vector],
        r2: &'a [f64],
        kern: KernelEval<D, WendlandC2>,
    }
    impl<D: Dim, const R2: bool> Clone for Packed<'_, D, R2> {
        fn clone(&self) -> Self {
            *self
        }
    }
    impl<D: Dim, const R2: bool> Copy for Packed<'_, D, R2> {}
    impl<D: Dim, const R2: bool> Packed<'_, D, R2> {
        /// `f(j, r_ij^2)` four pairs at a time over `i`'s stored pairs, read contiguously
        /// (padded as `NeighbourList::for_each_neighbour_x4` pads).
        #[inline(always)]
        fn lanes<L: Lanes>(&self, i: usize, mut f: impl FnMut([usize; 4], L)) {
            let s = self.list.offsets[i] as usize;
            let pi = self.list.positions[i];
            let r2_of = |p: usize| {
                if R2 {
                    self.r2[p]
                } else {
                    (pi - self.pj[p]).length_squared()
                }
            };
            for (c, js) in self.list.of(i).chunks(4).enumerate() {
                let p = s + 4 * c;
                let mut j = [i; 4];
                let mut r2 = [self.kern.radius_sq(); 4];
                if let [a, b, c, d] = *js {
                    j = [a as usize, b as usize, c as usize, d as usize];
                    r2 = [r2_of(p), r2_of(p + 1), r2_of(p + 2), r2_of(p + 3)];
                } else {
                    for (k, &n) in js.iter().enumerate() {
                        j[k] = n as usize;
                        r2[k] = r2_of(p + k);
                    }
                }
                f(j, L::from_array(r2));
            }
        }
    }
    impl<D: Dim, const R2: bool> ParticleLoop for Packed<'_, D, R2> {
        type Out = f64;
        #[inline(always)]
        fn particle<L: Lanes>(&self, i: usize) -> f64 {
            let mut sum = L::splat(0.0);
            self.lanes::<L>(i, |_, r2| sum = sum + self.kern.w4(r2.sqrt()));
            self.kern.w0() + sum.sum()
        }
    }
    /// The half list's pass over packed data, `scatter`: with the term added to `j` too.
    struct HalfPacked<'a, D: Dim, const R2: bool> {
        packed: Packed<'a, D, R2>,
        scatter: bool,
    }
    impl<D: Dim, const R2: bool> ScatterLoop for HalfPacked<'_, D, R2> {
        type Out = f64;
        #[inline(always)]
        fn particle<L: Lanes>(&self, i: usize, out: &mut ecsph::neighbours::Scatter<'_, f64>) {
            let kern = self.packed.kern;
            let mut sum = L::splat(0.0);
            self.packed.lanes::<L>(i, |j, r2| {
                let w = kern.w4(r2.sqrt());
                sum = sum + w;
                if self.scatter {
                    let w = w.to_array();
                    for k in 0..4 {
                        if j[k] != i {
                            out.update(j[k], |o| *o += w[k]);
                        }
                    }
                }
            });
            out.update(i, |o| *o += kern.w0() + sum.sum());
        }
    }
    /// The half list's pass as it is, without the scatter to `j`.
    struct HalfGather<'a, D: Dim> {
        list: &'a NeighbourList<D>,
        kern: KernelEval<D, WendlandC2>,
    }
    impl<D: Dim> ScatterLoop for HalfGather<'_, D> {
        type Out = f64;
        #[inline(always)]
        fn particle<L: Lanes>(&self, i: usize, out: &mut ecsph::neighbours::Scatter<'_, f64>) {
            let kern = self.kern;
            let mut sum = L::splat(0.0);
            self.list
                .for_each_neighbour_x4(i, kern.radius_sq(), &mut sum, |sum, _, _, r2: L| {
                    *sum = *sum + kern.w4(r2.sqrt());
                });
            out.update(i, |o| *o += kern.w0() + sum.sum());
        }
    }

    /// Four pairs' inputs to the fused pass, lane by lane as its vector registers take them:
    /// `r_ij` and `u_ij` by axis, `r_ij^2`, `p_j V_j^2`, `V_j`.
    #[derive(Clone, Copy, Default)]
    struct PairQuad {
        r: [[f64; 4]; 3],
        u: [[f64; 4]; 3],
        r2: [f64; 4],
        pv2: [f64; 4],
        v: [f64; 4],
    }
    /// Quads of pairs kept: 1024 x 4 pairs x 72 B = 288 KiB, in this core's L2 cache.
    const QUADS: usize = 1024;
    /// The fused pass's arithmetic alone (full list): every term of
    /// `pressure_dissipation_sums` (the kernel gradient, II.19's pressure term, MCG's `Q_ij`,
    /// the heating, the sums) over `i`'s pair count in groups of four as there, each group's
    /// inputs loaded straight into lanes from [`PairQuad`]s cycled through the cache, so that
    /// nothing is gathered or transposed.
    struct FusedArithmetic<'a, D: Dim> {
        list: &'a NeighbourList<D>,
        kern: KernelEval<D, WendlandC2>,
        model: MonaghanClearyGingold,
        quads: &'a [PairQuad],
        pv2: &'a [f64],
        volume: &'a [f64],
    }
    impl<D: Dim> ParticleLoop for FusedArithmetic<'_, D> {
        type Out = (D::Vector, (D::Vector, f64));
        #[inline(always)]
        fn particle<L: Lanes>(&self, i: usize) -> Self::Out {
            let (s, e) = (
                self.list.offsets[i] as usize,
                self.list.offsets[i + 1] as usize,
            );
            let (kern, zero) = (self.kern, L::splat(0.0));
            let (pi, vi) = (L::splat(self.pv2[i]), self.volume[i]);
            let (mut acc_p, mut acc_q, mut heat) = ([zero; 3], [zero; 3], zero);
            for (g, _) in (s..e).step_by(4).enumerate() {
                let quad = &self.quads[(i + g) % QUADS];
                let r = [
                    L::load(&quad.r[0]),
                    L::load(&quad.r[1]),
                    L::load(&quad.r[2]),
                ];
                let u = [
                    L::load(&quad.u[0]),
                    L::load(&quad.u[1]),
                    L::load(&quad.u[2]),
                ];
                let r2 = L::load(&quad.r2);
                let f = kern.f4(r2.sqrt());
                let sp = (L::load(&quad.pv2) + pi) * f;
                let q = self.model.pair4::<D::Vector, L>(u, r, r2);
                let sq = f * L::load(&quad.v);
                let mut h = zero;
                for k in 0..D::N {
                    acc_p[k] = acc_p[k] + r[k] * sp;
                    let qk = q[k] * sq;
                    acc_q[k] = acc_q[k] + qk;
                    h = h + u[k] * qk;
                }
                heat = heat - h;
            }
            let (mut p, mut q) = (D::Vector::ZERO, D::Vector::ZERO);
            for k in 0..D::N {
                p.set(k, acc_p[k].sum());
                q.set(k, acc_q[k].sum());
            }
            (p, (q * vi, 0.5 * heat.sum() * vi))
        }
    }

    let mut sums = Vec::new();
    let (mut pj, mut r2, mut copy) = (Vec::new(), Vec::new(), Vec::new());
    let mut full = NeighbourList::<D>::default();
    full.rebuild(&pts, &ids, &domain, radius);
    let mut half = NeighbourList::<D>::default();
    half.rebuild_half(&pts, &ids, &domain, radius);
    let mut rows = Vec::new();
    for (name, list) in [("full", &full), ("half", &half)] {
        let pairs = list.pair_count() as f64 / count;
        pack(list, &mut pj, &mut r2);
        let copy_ns = best_of(&mut || gather(list, &mut copy));
        // The fused pass and its arithmetic alone (full list only).
        let (mut fused, mut fused_arithmetic) = (f64::NAN, f64::NAN);
        let positions = Packed::<D, false> {
            list,
            pj: &pj,
            r2: &[],
            kern,
        };
        let distances = Packed::<D, true> {
            list,
            pj: &[],
            r2: &r2,
            kern,
        };
        let (as_is, no_scatter, positions, positions_no_scatter, distances, distances_no_scatter) =
            if list.is_half() {
                let as_is = best_of(&mut || half_kernel_sums::<D, WendlandC2>(list, h, &mut sums));
                let g = HalfGather { list, kern };
                let no_scatter = best_of(&mut || list.par_scatter_lanes(&mut sums, &g));
                let mut half_pass = |packed, scatter| {
                    let p = HalfPacked { packed, scatter };
                    best_of(&mut || list.par_scatter_lanes(&mut sums, &p))
                };
                let (a, b) = (half_pass(positions, true), half_pass(positions, false));
                let mut half_pass = |packed, scatter| {
                    let p = HalfPacked { packed, scatter };
                    best_of(&mut || list.par_scatter_lanes(&mut sums, &p))
                };
                let (c, d) = (half_pass(distances, true), half_pass(distances, false));
                (as_is, no_scatter, a, b, c, d)
            } else {
                let as_is = best_of(&mut || kernel_sums::<D, WendlandC2>(list, h, &mut sums));
                let a = best_of(&mut || list.par_compute_lanes(&mut sums, &positions));
                let c = best_of(&mut || list.par_compute_lanes(&mut sums, &distances));
                // The fused pass as it is and its arithmetic alone, on this list.
                let (_, vel) = particles::<D>(n);
                let volume: Vec<f64> = sums.iter().map(|s| 1.0 / s).collect();
                let pv2: Vec<f64> = sums.iter().map(|s| 1e3 / (s * s)).collect();
                let vel: Vec<(D::Vector, f64)> = (0..list.len())
                    .map(|d| (vel[list.ids[d] as usize], volume[d]))
                    .collect();
                let model = MonaghanClearyGingold::new(MU);
                let mut both = Vec::new();
                fused = best_of(&mut || {
                    ecsph::systems::dissipation::fused::pressure_dissipation_sums::<
                        D,
                        WendlandC2,
                        MonaghanClearyGingold,
                        _,
                    >(
                        list,
                        h,
                        model,
                        &ecsph::systems::dissipation::Unweighted,
                        &pv2,
                        &vel,
                        ecsph::systems::dissipation::WallPairs::None,
                        &[],
                        &mut both,
                    )
                });
                // The list's first pairs, four by four (the tail of each particle's
                // neighbours padded with `r^2 = R^2`, where the kernel is zero, as there).
                let mut quads = Vec::with_capacity(QUADS);
                'fill: for i in 0..list.len() {
                    let js = list.of(i);
                    for group in js.chunks(4) {
                        let mut quad = PairQuad {
                            r2: [kern.radius_sq(); 4],
                            ..PairQuad::default()
                        };
                        for (k, &j) in group.iter().enumerate() {
                            let j = j as usize;
                            let (rij, uij) = (list.separation(i, j), vel[i].0 - vel[j].0);
                            quad.r2[k] = rij.length_squared();
                            quad.pv2[k] = pv2[j];
                            quad.v[k] = volume[j];
                            for a in 0..D::N {
                                quad.r[a][k] = rij.get(a);
                                quad.u[a][k] = uij.get(a);
                            }
                        }
                        quads.push(quad);
                        if quads.len() == QUADS {
                            break 'fill;
                        }
                    }
                }
                assert_eq!(
                    quads.len(),
                    QUADS,
                    "a list of at least {QUADS} groups of pairs"
                );
                let arithmetic = FusedArithmetic {
                    list,
                    kern,
                    model,
                    quads: &quads,
                    pv2: &pv2,
                    volume: &volume,
                };
                fused_arithmetic = best_of(&mut || list.par_compute_lanes(&mut both, &arithmetic));
                (as_is, as_is, a, a, c, c)
            };
        let per_pair = |t: f64| t / pairs;
        // Particles at least `R` from every periodic face (no minimum image for their pairs).
        let interior = list.interior.iter().filter(|&&b| b).count() as f64 / count;
        println!(
            "{}D {} {name} list {threads} thread(s), {pairs:.1} stored pairs per particle, density pass ns per pair: as it is {:.2} (no scatter {:.2}); j's positions packed {:.2} (no scatter {:.2}); r^2 packed {:.2} (no scatter {:.2}); the packing copy {:.2}",
            D::N,
            pts.len(),
            per_pair(as_is),
            per_pair(no_scatter),
            per_pair(positions),
            per_pair(positions_no_scatter),
            per_pair(distances),
            per_pair(distances_no_scatter),
            per_pair(copy_ns),
        );
        // The fused pass and its arithmetic alone are measured on the full list.
        if !list.is_half() {
            println!(
                "{}D {} full list {threads} thread(s): the fused pressure + dissipation pass {:.2} ns per pair, its arithmetic alone {:.2}",
                D::N,
                pts.len(),
                per_pair(fused),
                per_pair(fused_arithmetic),
            );
        }
        rows.push(format!(
            "RESULT case=pair_layout dim={} n={} threads={threads} list={name} interior={interior:.3} pairs={pairs:.2} as_is_ns={as_is:.1} no_scatter_ns={no_scatter:.1} packed_positions_ns={positions:.1} packed_positions_no_scatter_ns={positions_no_scatter:.1} packed_r2_ns={distances:.1} packed_r2_no_scatter_ns={distances_no_scatter:.1} copy_ns={copy_ns:.1} fused_ns={fused:.1} fused_arithmetic_ns={fused_arithmetic:.1} simd={}",
            D::N,
            pts.len(),
            if ecsph::simd::avx2() { "avx2" } else { "portable" },
        ));
    }
    for r in rows {
        println!("{r}");
    }
}

fn roofline(steps: u64) -> SphResult<()> {
    let (two_lanes, four_lanes) = probe_flops();
    // The peak of the lanes the pair loops run on.
    let flops = four_lanes.unwrap_or(two_lanes);
    let bandwidth = probe_bandwidth();
    println!(
        "probes (1 core): {:.2} Gflop/s multiply-add on two lanes, {} on four (AVX2), {:.2} GB/s triad, balance {:.2} flop/byte",
        two_lanes / 1e9,
        four_lanes.map_or("n/a".into(), |f| format!("{:.2} Gflop/s", f / 1e9)),
        bandwidth / 1e9,
        flops / bandwidth
    );
    // The machine's own two-thread ceiling, measured the same way for both thread counts.
    let (flops_1, triad_1) = probe_threads(1);
    let (flops_2, triad_2) = probe_threads(2);
    println!(
        "two threads at once: multiply-add {:.2} Gflop/s ({:.2}x one thread), triad {:.2} GB/s ({:.2}x one thread)",
        flops_2 / 1e9,
        flops_2 / flops_1,
        triad_2 / 1e9,
        triad_2 / triad_1
    );
    println!(
        "RESULT case=machine_threads flops_1={flops_1:.3e} flops_2={flops_2:.3e} flops_speedup={:.3} triad_1={triad_1:.3e} triad_2={triad_2:.3e} triad_speedup={:.3}",
        flops_2 / flops_1,
        triad_2 / triad_1
    );
    for (dim, n, h_over_dx) in [(2usize, 316usize, 1.3), (3, 32, 1.2)] {
        let rate_with = |threads| {
            if dim == 2 {
                rate_of::<D2>(n, h_over_dx, steps, threads)
            } else {
                rate_of::<D3>(n, h_over_dx, steps.min(10), threads)
            }
        };
        let (rate, nb, cand) = rate_with(1)?;
        let (rate_2, _, _) = rate_with(2)?;
        let c = counts(dim);
        let per_step_flops =
            cand * c.candidate + nb * (c.density + c.pressure + c.dissipation) + c.particle;
        // The list: written once, read by the density pass and the fused force pass.
        let per_step_bytes = c.bytes + 4.0 * nb * 3.0;
        let (achieved_flops, achieved_bytes) = (rate * per_step_flops, rate * per_step_bytes);
        println!(
            "{dim}D: {rate:.3e} particle-steps/s, {nb:.1} neighbours, {cand:.1} candidates; {per_step_flops:.0} flop and {per_step_bytes:.0} B per particle-step (intensity {:.2} flop/B): {:.2} Gflop/s = {:.1}% of the flop peak, {:.2} GB/s = {:.1}% of the bandwidth",
            per_step_flops / per_step_bytes,
            achieved_flops / 1e9,
            100.0 * achieved_flops / flops,
            achieved_bytes / 1e9,
            100.0 * achieved_bytes / bandwidth
        );
        println!(
            "{dim}D on two threads: {rate_2:.3e} particle-steps/s, {:.2}x one thread (the probes: {:.2}x compute, {:.2}x bandwidth)",
            rate_2 / rate,
            flops_2 / flops_1,
            triad_2 / triad_1
        );
        println!(
            "RESULT case=roofline dim={dim} n={} neighbours={nb:.1} candidates={cand:.1} particle_steps_per_s={rate:.3e} flop_per_particle_step={per_step_flops:.0} bytes_per_particle_step={per_step_bytes:.0} peak_flops={flops:.3e} peak_flops_two_lanes={two_lanes:.3e} peak_bytes_per_s={bandwidth:.3e} flop_fraction={:.3} bandwidth_fraction={:.3} particle_steps_per_s_2_threads={rate_2:.3e} speedup_2_threads={:.3} cpu={}",
            n.pow(dim as u32),
            achieved_flops / flops,
            achieved_bytes / bandwidth,
            rate_2 / rate,
            cpu()
        );
    }
    Ok(())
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

fn scene<D: Dim>(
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
fn plain_per_step<D: Dim>(n: usize, h_over_dx: f64, steps: u64, dt: f64) -> f64 {
    let mut plain = plain_scene::<D>(n, h_over_dx);
    plain.step(dt); // the first evaluation, as the ECS scene's initialize
    let start = Instant::now();
    for _ in 0..steps {
        plain.step(dt);
    }
    start.elapsed().as_secs_f64() / steps as f64
}

/// The bench scene over plain arrays.
fn plain_scene<D: Dim>(n: usize, h_over_dx: f64) -> ecsph::plain::PlainStep<D> {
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
fn half_list<D: Dim>(n: usize, h_over_dx: f64, steps: u64, threads: usize) {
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

/// This machine's processor as one token for `RESULT` lines, `VENDOR-family-F-model-M` from
/// `/proc/cpuinfo` (Linux; `unknown` elsewhere): the same code runs at different speeds on
/// different processor generations, so figures are compared only within one `cpu=`.
fn cpu() -> String {
    let Ok(info) = std::fs::read_to_string("/proc/cpuinfo") else {
        return "unknown".into();
    };
    let field = |name: &str| {
        info.lines()
            .find(|l| l.split(':').next().is_some_and(|k| k.trim() == name))
            .and_then(|l| l.split(':').nth(1))
            .map_or("?".to_string(), |v| v.trim().to_string())
    };
    format!(
        "{}-family-{}-model-{}",
        field("vendor_id"),
        field("cpu family"),
        field("model")
    )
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
    common::proc_status_bytes(field)
}

/// The gathers the fused pass (`pressure_and_dissipation`) makes before its pair loop, on
/// one thread as there: `p V^2` and `(u, V)` of every fluid particle written at its dense
/// index (`ecsph::systems::gather`), the walls' (none here) left out.
fn fused_gathers<D: Dim>(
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
fn table_bytes(world: &World) -> (f64, usize) {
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
fn time_system<M>(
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
fn time_in_sequence(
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

fn measure<D: Dim>(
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

/// `DIM,N,THREADS` of `--one` / `--half`, checked.
fn configuration(flag: &str, value: &str) -> Result<[usize; 3], Box<dyn std::error::Error>> {
    let v: Vec<usize> = value
        .split(',')
        .map(|x| x.parse())
        .collect::<Result<_, _>>()?;
    let [dim, n, threads] = v[..] else {
        return Err(format!("{flag} DIM,N,THREADS").into());
    };
    if !(dim == 2 || dim == 3) || n < 4 || threads == 0 {
        return Err(format!(
            "{flag} {value}: DIM is 2 or 3, N (particles per side) at least 4, THREADS at least 1"
        )
        .into());
    }
    // About 0.7 kB per particle at peak: refuse what would not fit in memory instead of
    // aborting on the allocation.
    const MAX_PARTICLES: f64 = 2.0e7;
    let particles = (n as f64).powi(dim as i32);
    if particles > MAX_PARTICLES {
        return Err(format!(
            "{flag} {value}: N is particles per side, {n}^{dim} = {particles:.2e} particles \
             is above this benchmark's {MAX_PARTICLES:.0e}"
        )
        .into());
    }
    Ok([dim, n, threads])
}

/// `bench --eos`: the slice forms of the equation of state alone.
fn eos_slices() {
    let n = 99_856;
    let eos = WeaklyCompressible::linear(1000.0, 20.0);
    let mut rng = SplitMix64::new(3);
    let rho: Vec<f64> = (0..n)
        .map(|_| 1000.0 * (0.99 + 0.02 * rng.uniform()))
        .collect();
    let s: Vec<f64> = (0..n).map(|_| 1e-3 * (2.0 * rng.uniform() - 1.0)).collect();
    let ratio: Vec<f64> = rho.iter().map(|r| r / 1000.0).collect();
    let best = |f: &mut dyn FnMut()| {
        let mut best = f64::INFINITY;
        for _ in 0..50 {
            let t = Instant::now();
            f();
            best = best.min(t.elapsed().as_secs_f64());
        }
        best * 1e9 / n as f64
    };
    let (mut e, mut p, mut t, mut x) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let energies = best(&mut || {
        for ((r, s), e) in rho.chunks(128).zip(s.chunks(128)).zip(e.chunks_mut(128)) {
            eos.energies(r, s, e);
        }
    });
    let mut c = 0.0;
    let states = best(&mut || {
        let blocks = rho.chunks(64).zip(s.chunks(64));
        for ((r, s), (p, t)) in blocks.zip(p.chunks_mut(64).zip(t.chunks_mut(64))) {
            c = eos.pressures_and_temperatures(r, s, p, t);
        }
    });
    let copy = best(&mut || x.copy_from_slice(&s));
    let exp = best(&mut || {
        x.copy_from_slice(&s);
        ecsph::math::exp_in_place(&mut x);
    }) - copy;
    let ln = best(&mut || {
        x.copy_from_slice(&ratio);
        ecsph::math::ln_in_place(&mut x);
    }) - copy;
    // Read the outputs, so that none of the passes is optimised away.
    let check = e.iter().chain(&p).chain(&t).chain(&x).sum::<f64>() + c;
    assert!(check.is_finite());
    println!(
        "eos slices, {n} particles, 1 thread: energies {energies:.2} ns, pressures_and_temperatures {states:.2} ns, exp {exp:.2} ns, ln {ln:.2} ns per particle"
    );
    println!(
        "RESULT case=eos n={n} energies_ns={energies:.2} pressures_and_temperatures_ns={states:.2} exp_ns={exp:.2} ln_ns={ln:.2}"
    );
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    if args.roofline {
        roofline(args.steps)?;
        return Ok(());
    }
    if args.neighbours {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
        pool.install(|| {
            neighbour_build::<D2>(316, 1.3);
            neighbour_build::<D3>(32, 1.2);
        });
        build_on_threads::<D2>(316, 1.3)?;
        build_on_threads::<D3>(64, 1.2)?;
        return Ok(());
    }
    if args.eos {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
        pool.install(eos_slices);
        return Ok(());
    }
    if args.layout {
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()?;
            pool.install(|| {
                pair_layout::<D2>(316, 1.3, threads);
                pair_layout::<D3>(32, 1.2, threads);
                pair_layout::<D3>(64, 1.2, threads);
            });
        }
        return Ok(());
    }
    if let Some(half) = &args.half {
        let [dim, n, threads] = configuration("--half", half)?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()?;
        pool.install(|| {
            if dim == 2 {
                half_list::<D2>(n, args.h_over_dx.unwrap_or(1.3), args.steps, threads)
            } else {
                half_list::<D3>(
                    n,
                    args.h_over_dx.unwrap_or(1.2),
                    args.steps.min(10),
                    threads,
                )
            }
        });
        return Ok(());
    }
    if let Some(one) = &args.one {
        let [dim, n, threads] = configuration("--one", one)?;
        if dim == 2 {
            measure::<D2>(
                n,
                args.h_over_dx.unwrap_or(1.3),
                args.steps,
                threads,
                args.separate,
                args.half_pairs,
                args.skin,
            )?;
        } else {
            measure::<D3>(
                n,
                args.h_over_dx.unwrap_or(1.2),
                args.steps.min(10),
                threads,
                args.separate,
                args.half_pairs,
                args.skin,
            )?;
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
