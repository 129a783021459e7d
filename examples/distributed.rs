//! A distributed run, either over MPI processes (build with `--features mpi,studies`, start
//! with `mpirun -n N`) or over `--thread-ranks N` ranks inside one process: the Taylor-Green
//! vortex (periodic, cut across the periodic faces), its 3D version, or the dam break (walls,
//! gravity, re-balancing as the column collapses), decomposed by recursive coordinate
//! bisection (or `--partition slabs`) with a halo exchange each step and the halo refreshes
//! between its stages.
//!
//! Prints, on rank 0, `RESULT case=distributed scene=.. ranks=.. threads=.. particles=..
//! steps=.. partition=.. particle_steps_per_s=.. exchange_share=.. bytes_per_rank_step=..
//! refresh_bytes_per_rank_step=.. refreshes_per_step=.. collectives_per_step=..
//! ghosts_per_rank=.. ghost_fraction_max=.. imbalance_max=.. rebalances=..
//! peak_rss_max_bytes=.. peak_rss_mean_bytes=.. cells_max=.. walls_max=.. wall_ghosts_max=..
//! restart_rows_read_max=.. restart_groups_read_max=.. restart_groups=..
//! peak_private_max_bytes=.. refresh_share=.. refresh_transfer_share=..` (the largest and mean peak resident memory
//! of the ranks' processes, and the largest less the pages shared with the node's other
//! processes: code, libraries, MPI's shared memory; the largest share of a rank's time in
//! the halo refreshes, as `exchange_share` is in the exchange, and of it the transfers alone,
//! replayed after the run with the ranks met before each: what an overlap could hide at most;
//! the most cells a rank's neighbour
//! search stores, the most walls and wall ghosts a rank holds, and after `--restart-from` the
//! most rows and row groups of the snapshot a rank read, of its row groups), and with
//! `--check` also runs the same scene on one rank (rank 0,
//! after the distributed run) and compares every particle's state and the clock bit for bit
//! (`bit_identical=true time_identical=true`, or exits with status 1). `--fail-on-rank R`
//! makes rank R fail in the third step (a user system that reports an error), to show every
//! rank stopping with it.
//! `--restart-from SNAPSHOT` continues a snapshot written by a run on any number of ranks;
//! with `--check` the one-rank reference runs uninterrupted from the start to the same step.
//!
//! ```text
//! cargo run --release --features studies --example distributed -- --thread-ranks 2 --check
//! cargo build --release --features mpi,studies --example distributed
//! mpirun -n 3 target/release/examples/distributed --scene dam-break --check
//! mpirun -n 2 target/release/examples/distributed --steps 30 --out out/tg
//! mpirun -n 3 target/release/examples/distributed --steps 20 --check \
//!     --restart-from out/tg/particles/step-000000000030.r0000.parquet
//! ```

mod common;

use clap::{Parser, ValueEnum};
use ecsph::distributed::Communicator;
use ecsph::prelude::*;
use ecsph::systems::decomposition::{Decomposition, DomainDecomposition, Partitioning};
use ecsph::validation::dam_break::DamBreak;
use ecsph::validation::taylor_green::TaylorGreen;
use ecsph::validation::taylor_green_3d::TaylorGreen3d;
use std::sync::Arc;
use std::time::Instant;

#[derive(Clone, Copy, Debug, PartialEq, ValueEnum)]
enum SceneKind {
    /// Taylor-Green vortex, Re 100, the default configuration (packed start, shifting, the
    /// entropy equation).
    TaylorGreen,
    /// The wall-impact dam break (Lobovsky et al. 2014 geometry), H = 0.6 m.
    DamBreak,
    /// The 3D Taylor-Green vortex, Re 1600 (`n` particles per side of the 2 pi box).
    TaylorGreen3d,
}

#[derive(Clone, Copy, Debug, PartialEq, ValueEnum)]
enum PartitionKind {
    /// Recursive coordinate bisection.
    Bisection,
    /// Slabs along one axis.
    Slabs,
}

#[derive(Parser, Debug, Clone)]
struct Args {
    /// The scene.
    #[arg(long, value_enum, default_value = "taylor-green")]
    scene: SceneKind,
    /// Resolution: particles per side (Taylor-Green) or per column height (dam break).
    #[arg(long, default_value_t = 64)]
    n: usize,
    /// Steps to run after the first force evaluation.
    #[arg(long, default_value_t = 50)]
    steps: u64,
    /// Packing iterations of the Taylor-Green start.
    #[arg(long, default_value_t = 100)]
    relax: usize,
    /// Ranks as threads of this process (without MPI); 0: the MPI job's ranks (feature `mpi`),
    /// or one rank.
    #[arg(long, default_value_t = 0)]
    thread_ranks: usize,
    /// rayon threads per rank (0: rayon's default).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// The least halo depth in kernel supports (the scene's systems may declare more).
    #[arg(long, default_value_t = 1.0)]
    halo_supports: f64,
    /// Hold as ghosts all the other ranks' particles within the halo width of the box around
    /// a rank's own, not only those within it of one of them (`DomainDecomposition::trim_halo`).
    #[arg(long)]
    halo_by_box: bool,
    /// How the ranks divide space.
    #[arg(long, value_enum, default_value = "bisection")]
    partition: PartitionKind,
    /// Slabs along this axis (with `--partition slabs`; default: the longest extent).
    #[arg(long)]
    axis: Option<usize>,
    /// Refuse the scene before spawning it when a rank would need more than this many bytes
    /// (the estimate of `DomainDecomposition::memory_budget`; the error names the ranks it
    /// needs).
    #[arg(long)]
    memory_budget: Option<u64>,
    /// Return every freed block above 128 KiB to the system (glibc's mmap threshold fixed):
    /// a rank's peak memory without the exchange messages' freed blocks kept in the heap, at
    /// the price of fresh pages for those messages every step (BENCHMARKS.md "Distributed
    /// runs": 3D 64^3 on 2 ranks about 20% slower).
    #[arg(long)]
    return_freed_memory: bool,
    /// Re-balance above this imbalance (max / mean - 1).
    #[arg(long, default_value_t = 0.1)]
    rebalance_above: f64,
    /// Also run one rank and compare the states bit for bit.
    #[arg(long)]
    check: bool,
    /// Make this rank fail in the third step.
    #[arg(long)]
    fail_on_rank: Option<usize>,
    /// Write the Parquet tables here (every rank its own files in one dataset), a snapshot
    /// every `--every` steps.
    #[arg(long)]
    out: Option<std::path::PathBuf>,
    /// Steps between snapshots with `--out`.
    #[arg(long, default_value_t = 10)]
    every: u64,
    /// Continue from this `particles/` snapshot (any rank's file of the step: every rank's
    /// files of it are read) instead of the scene's start; with `--check` the one-rank
    /// reference runs from the scene's start through the snapshot's step and on, uninterrupted.
    #[arg(long)]
    restart_from: Option<std::path::PathBuf>,
    /// Rows per Parquet row group of the output (a restart on several ranks divides the
    /// snapshot's row groups among them).
    #[arg(long, default_value_t = ecsph::output::ROW_GROUP_ROWS)]
    row_group_rows: usize,
}

/// The distributed run writes the output; the one-rank reference of `--check` does not.
fn output(args: &Args, decomposition: &Option<DomainDecomposition>) -> Option<OutputConfig> {
    decomposition.as_ref().and(args.out.as_ref()).map(|dir| {
        OutputConfig::new(dir)
            .every_steps(args.every)
            .on_existing(OnExisting::Overwrite)
            .row_group_rows(args.row_group_rows)
    })
}

fn add<D: Dim>(
    d: Option<DomainDecomposition>,
) -> impl FnOnce(SimulationBuilder<D>) -> SimulationBuilder<D> {
    move |b| match d {
        Some(d) => b.add_plugin(d),
        None => b,
    }
}

fn build_2d(args: &Args, d: Option<DomainDecomposition>) -> SphResult<Simulation<D2>> {
    let out = output(args, &d);
    match args.scene {
        SceneKind::DamBreak => DamBreak::wall_impact(0.6, args.n).build_with(out, add(d)),
        _ => TaylorGreen {
            nx: args.n,
            relax_iterations: args.relax,
            ..TaylorGreen::default()
        }
        .build_with(out, add(d)),
    }
}

fn build_3d(args: &Args, d: Option<DomainDecomposition>) -> SphResult<Simulation<D3>> {
    let out = output(args, &d);
    TaylorGreen3d {
        n: args.n,
        relax_iterations: args.relax,
        ..TaylorGreen3d::default()
    }
    .build_with(out, add(d))
}

/// Replaces the scene's particles, fluid and walls, by the snapshot's and continues from its
/// step.
fn restart<D: Dim>(sim: &mut Simulation<D>, snapshot: &std::path::Path) -> SphResult<()> {
    sim.despawn_fluid();
    sim.despawn_walls();
    sim.restart_from(snapshot)
}

/// One rank's run; rank 0 returns the RESULT line (and the check's verdict).
fn run_rank<D: Dim>(
    args: &Args,
    comm: Arc<dyn Communicator>,
    build: fn(&Args, Option<DomainDecomposition>) -> SphResult<Simulation<D>>,
) -> SphResult<Option<(String, bool)>> {
    let ranks = Ranks::from_arc(comm);
    let (me, size) = (ranks.rank(), ranks.size());
    let decomposition = DomainDecomposition::new(ranks.clone())
        .partitioning(match args.partition {
            PartitionKind::Bisection => Partitioning::Bisection,
            PartitionKind::Slabs => Partitioning::Slabs(args.axis),
        })
        .halo_supports(args.halo_supports)
        .trim_halo(!args.halo_by_box)
        .rebalance_above(args.rebalance_above);
    let decomposition = match args.memory_budget {
        Some(bytes) => decomposition.memory_budget(bytes),
        None => decomposition,
    };
    let mut sim = build(args, Some(decomposition))?;
    // What this rank read of the snapshot: rows read by region, row groups read, of all.
    let mut read = [0.0; 3];
    if let Some(snapshot) = &args.restart_from {
        restart(&mut sim, snapshot)?;
        if let Some(r) = sim.world().resource::<Decomposition>().restart {
            read = [r.rows_read as f64, r.groups_read as f64, r.groups as f64];
        }
    }
    let start_step = sim.clock().step;
    if args.fail_on_rank == Some(me) {
        sim.add_systems(
            SphSystems::BodyForces,
            move |clock: Res<Clock>, mut status: ResMut<RunStatus>| {
                if clock.step == 2 {
                    status.fail(SphError::System(format!("failure injected on rank {me}")));
                }
            },
        );
    }
    let particles = sim.diagnostics().particles;
    let (seconds_before, _) = exchange_stats(&sim);
    let calls_before = ranks.collectives();
    let t0 = Instant::now();
    let (mut bytes, mut refresh_bytes, mut ghosts, mut owned, mut imbalance) =
        (0usize, 0usize, 0usize, 0usize, 0.0f64);
    let (mut walls, mut wall_ghosts) = (0usize, 0usize);
    let mut refreshes = 0;
    let mut refresh_seconds = 0.0;
    let mut last_refresh_bytes = 0;
    for _ in 0..args.steps {
        sim.step()?;
        let d = sim.world().resource::<Decomposition>();
        bytes += d.bytes_sent;
        ghosts += d.ghosts;
        owned += d.owned;
        walls = walls.max(d.walls);
        wall_ghosts = wall_ghosts.max(d.wall_ghosts);
        imbalance = imbalance.max(d.imbalance);
        // The refreshes of the step just done (the exchange reports the step before it).
        let halo = sim
            .world()
            .resource::<ecsph::systems::decomposition::Halo>();
        let (b, n) = halo.refreshed();
        refresh_bytes += b;
        last_refresh_bytes = b;
        refreshes = n;
        refresh_seconds += halo.refresh_seconds();
    }
    let wall = t0.elapsed().as_secs_f64();
    let collectives = (ranks.collectives() - calls_before) as f64 / args.steps.max(1) as f64;
    let (seconds_after, rebalances) = exchange_stats(&sim);
    let sent_to = sim
        .world()
        .resource::<ecsph::systems::decomposition::Halo>()
        .sent_to();
    let transfer =
        replay_refresh_transfers(&ranks, &sent_to, last_refresh_bytes, refreshes, args.steps)?;
    // Per-rank figures reduced over the ranks: the largest share, the mean bytes and ghosts.
    let steps = args.steps.max(1) as f64;
    // Ranks that are threads of one process share its peak.
    let rss = common::proc_status_bytes("VmHWM:").unwrap_or(0) as f64;
    // Of it, the pages a rank shares with the other processes of its node (the code of the
    // binary and of the libraries, MPI's shared-memory segments) do not grow with its part:
    // the peak less those is its private memory.
    let shared = ["RssFile:", "RssShmem:"]
        .map(|f| common::proc_status_bytes(f).unwrap_or(0) as f64)
        .iter()
        .sum::<f64>();
    let fraction = ghosts as f64 / (owned as f64).max(1.0);
    // The cells this rank's neighbour search stores (the window around its part and halo).
    let cells = sim
        .world()
        .resource::<ecsph::neighbours::NeighbourList<D>>()
        .cells() as f64;
    let mut maxima = [
        (seconds_after - seconds_before) / wall.max(1e-12),
        wall,
        rss,
        fraction,
        cells,
        walls as f64,
        wall_ghosts as f64,
        read[0],
        read[1],
        read[2],
        rss - shared,
        refresh_seconds / wall.max(1e-12),
        transfer / wall.max(1e-12),
    ];
    ranks.max(&mut maxima)?;
    let mut sums = [
        bytes as f64 / steps,
        ghosts as f64 / steps,
        refresh_bytes as f64 / steps,
        rss,
    ];
    ranks.sum(&mut sums)?;
    sim.finish()?;
    // Every rank's state, on rank 0 only and only for the check.
    let mut send = vec![Vec::new(); size];
    if args.check {
        send[0] = ecsph::testing::state_bits::<D>(sim.world_mut())
            .iter()
            .flatten()
            .flat_map(|v| v.to_le_bytes())
            .collect();
    }
    let all = ranks.all_to_all(send)?;
    if me != 0 {
        return Ok(None);
    }
    let mut line = format!(
        "RESULT case=distributed scene={:?} ranks={size} threads={} particles={particles} steps={} \
         partition={:?} particle_steps_per_s={:.4e} exchange_share={:.4} \
         bytes_per_rank_step={:.0} refresh_bytes_per_rank_step={:.0} refreshes_per_step={refreshes} \
         collectives_per_step={collectives:.1} \
         ghosts_per_rank={:.0} ghost_fraction_max={:.4} imbalance_max={:.4} rebalances={rebalances} \
         peak_rss_max_bytes={:.0} peak_rss_mean_bytes={:.0} cells_max={:.0} walls_max={:.0} \
         wall_ghosts_max={:.0} restart_rows_read_max={:.0} restart_groups_read_max={:.0} \
         restart_groups={:.0} peak_private_max_bytes={:.0} refresh_share={:.4} \
         refresh_transfer_share={:.4}",
        args.scene,
        rayon::current_num_threads(),
        args.steps,
        args.partition,
        particles as f64 * args.steps as f64 / maxima[1],
        maxima[0],
        sums[0] / size as f64,
        sums[2] / size as f64,
        sums[1] / size as f64,
        maxima[3],
        imbalance,
        maxima[2],
        sums[3] / size as f64,
        maxima[4],
        maxima[5],
        maxima[6],
        maxima[7],
        maxima[8],
        maxima[9],
        maxima[10],
        maxima[11],
        maxima[12],
    );
    let mut identical = true;
    if args.check {
        let mut merged: Vec<Vec<u64>> = all
            .iter()
            .flat_map(|b| {
                b.chunks_exact(8 * ecsph::testing::state_bits_width::<D>())
                    .map(|c| {
                        c.chunks_exact(8)
                            .map(|w| u64::from_le_bytes(w.try_into().expect("8 bytes")))
                            .collect()
                    })
                    .collect::<Vec<Vec<u64>>>()
            })
            .collect();
        merged.sort_unstable();
        let mut one = build(args, None)?;
        one.run_steps(start_step + args.steps)?;
        let reference = ecsph::testing::state_bits::<D>(one.world_mut());
        let differing = reference
            .iter()
            .zip(&merged)
            .filter(|(a, b)| a != b)
            .count()
            + reference.len().abs_diff(merged.len());
        if let Some((a, b)) = reference.iter().zip(&merged).find(|(a, b)| a != b) {
            eprintln!(
                "first difference: one rank {a:?}, distributed {b:?} ({} vs {} rows)",
                reference.len(),
                merged.len()
            );
        }
        let same_time = one.clock().time.to_bits() == sim.clock().time.to_bits();
        // The check fails on a differing particle or a differing clock.
        identical = differing == 0 && same_time;
        line.push_str(&format!(
            " bit_identical={} differing={differing} time_identical={same_time}",
            differing == 0
        ));
    }
    Ok(Some((line, identical)))
}

fn dispatch(args: &Args, comm: Arc<dyn Communicator>) -> SphResult<Option<(String, bool)>> {
    match args.scene {
        SceneKind::TaylorGreen3d => run_rank::<D3>(args, comm, build_3d),
        _ => run_rank::<D2>(args, comm, build_2d),
    }
}

/// The transfers alone of the run's halo refreshes, replayed: each step's `refreshes`
/// all-to-alls carrying the last step's `bytes` (split over the destination ranks as this
/// rank's halo copies are, `sent_to`), each started once the ranks have met, so that none
/// waits inside it for a slower one. Returns this rank's seconds inside the all-to-alls: the
/// most that overlapping the refreshes with the interior's pair work could hide.
fn replay_refresh_transfers(
    ranks: &Ranks,
    sent_to: &[usize],
    bytes: usize,
    refreshes: usize,
    steps: u64,
) -> SphResult<f64> {
    let copies = sent_to.iter().sum::<usize>().max(1);
    let per = bytes / refreshes.max(1);
    // Whole values per destination, as a refresh sends them.
    let sizes: Vec<usize> = sent_to
        .iter()
        .map(|&n| (per * n / copies) / 8 * 8)
        .collect();
    let mut seconds = 0.0;
    for _ in 0..steps * refreshes as u64 {
        ranks.sum(&mut [0.0])?;
        let send = sizes.iter().map(|&n| vec![0u8; n]).collect();
        let t0 = Instant::now();
        let got = ranks.all_to_all(send)?;
        seconds += t0.elapsed().as_secs_f64();
        drop(got);
    }
    Ok(seconds)
}

fn exchange_stats<D: Dim>(sim: &Simulation<D>) -> (f64, u64) {
    let d = sim.world().resource::<Decomposition>();
    (d.seconds, d.rebalances)
}

fn report(rank: usize, result: SphResult<Option<(String, bool)>>) -> i32 {
    match result {
        Ok(Some((line, identical))) => {
            println!("{line}");
            if identical { 0 } else { 1 }
        }
        Ok(None) => 0,
        Err(e) => {
            eprintln!("rank {rank}: {e}");
            2
        }
    }
}

fn main() {
    let args = Args::parse();
    if args.return_freed_memory {
        common::return_freed_memory();
    }
    if args.threads > 0 {
        rayon::ThreadPoolBuilder::new()
            .num_threads(args.threads)
            .build_global()
            .expect("the rayon pool is set once");
    }
    let code = if args.thread_ranks > 0 {
        let codes = ThreadRanks::run(args.thread_ranks, |comm| {
            let rank = comm.rank();
            report(rank, dispatch(&args, Arc::new(comm)))
        });
        codes.into_iter().max().unwrap_or(0)
    } else {
        let comm = mpi_or_single();
        let rank = comm.rank();
        report(rank, dispatch(&args, comm))
    };
    std::process::exit(code);
}

#[cfg(feature = "mpi")]
fn mpi_or_single() -> Arc<dyn Communicator> {
    Arc::new(ecsph::distributed::mpi::MpiRanks::init().expect("MPI initialises once"))
}

#[cfg(not(feature = "mpi"))]
fn mpi_or_single() -> Arc<dyn Communicator> {
    Arc::new(ecsph::distributed::SingleRank)
}
