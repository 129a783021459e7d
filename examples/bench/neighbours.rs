//! The neighbour build alone: its rate per thread count and its parts.

use super::*;

/// Particle-steps/s, neighbours and candidates per particle of the bench scene on `threads`
/// threads.
pub(crate) fn rate_of<D: Dim>(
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
pub(crate) fn build_on_threads<D: Dim>(
    n: usize,
    h_over_dx: f64,
) -> Result<(), Box<dyn std::error::Error>> {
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

pub(crate) fn neighbour_build<D: Dim>(n: usize, h_over_dx: f64) {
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
    let best_of = |f: &mut dyn FnMut()| best_of_40(count, f);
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
