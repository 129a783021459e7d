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
#[path = "../common/mod.rs"]
mod common;
mod layout;
mod neighbours;
mod probes;
mod step;

use layout::*;
use neighbours::*;
use probes::*;
use step::*;

use clap::Parser;
use ecsph::dim::{D2, D3, Dim};
use ecsph::prelude::*;
use ecsph::testing::{SplitMix64, lattice, perturb};
use std::time::Instant;

/// The best of 40 runs of `f`, in ns per particle of `count` particles.
fn best_of_40(count: f64, f: &mut dyn FnMut()) -> f64 {
    (0..40)
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
        * 1e9
        / count
}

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
