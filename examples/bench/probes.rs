//! This machine: its peak flops and bandwidth, thread scaling of a pure loop, the roofline of the step, resident memory, and the equation of state over slices.

use super::*;

/// Floating-point operations (add, sub, mul, div, sqrt: one each) per ordered pair of each pair
/// loop, counted from the code for dimension `n`; per candidate of the neighbour scan; and
/// per particle outside the pair loops (EOS, kick-drift-kick, time step, diagnostics).
pub(crate) struct Counts {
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

pub(crate) fn counts(n: usize) -> Counts {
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
pub(crate) fn probe_flops() -> (f64, Option<f64>) {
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
pub(crate) fn probe_bandwidth() -> f64 {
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
pub(crate) fn probe_threads(threads: usize) -> (f64, f64) {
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

pub(crate) fn roofline(steps: u64) -> SphResult<()> {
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

/// This machine's processor as one token for `RESULT` lines, `VENDOR-family-F-model-M` from
/// `/proc/cpuinfo` (Linux; `unknown` elsewhere): the same code runs at different speeds on
/// different processor generations, so figures are compared only within one `cpu=`.
pub(crate) fn cpu() -> String {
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
pub(crate) fn peak_rss() -> Option<u64> {
    rss_field("VmHWM:")
}

/// Current resident memory of the process (bytes).
pub(crate) fn current_rss() -> Option<u64> {
    rss_field("VmRSS:")
}

pub(crate) fn rss_field(field: &str) -> Option<u64> {
    common::proc_status_bytes(field)
}

/// `bench --eos`: the slice forms of the equation of state alone.
pub(crate) fn eos_slices() {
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
