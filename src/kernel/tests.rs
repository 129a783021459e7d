//! Property tests run over every kernel, in 2D and 3D.

use super::*;
use crate::dim::{D2, D3};
use std::f64::consts::PI;

fn sphere_area(n: usize) -> f64 {
    if n == 2 { 2.0 * PI } else { 4.0 * PI }
}

/// Composite Simpson over `r` in `[0, R]` in pieces of width `h/2` (every kernel is smooth on
/// each piece), 2000 intervals each: error ~1e-14 for these polynomials and the Gaussian.
fn integrate(k: &SmoothingKernel, f: impl Fn(f64) -> f64) -> f64 {
    let pieces = (2.0 * k.kind.support()).round() as usize;
    let m = 2000;
    let mut total = 0.0;
    for p in 0..pieces {
        let (a, b) = (0.5 * k.h * p as f64, 0.5 * k.h * (p + 1) as f64);
        let step = (b - a) / m as f64;
        let mut s = f(a) + f(b);
        for k in 1..m {
            s += f(a + k as f64 * step) * if k % 2 == 1 { 4.0 } else { 2.0 };
        }
        total += s * step / 3.0;
    }
    total
}

fn for_all(mut check: impl FnMut(KernelKind, usize, SmoothingKernel)) {
    for kind in KernelKind::ALL {
        for n in [2, 3] {
            check(kind, n, SmoothingKernel::new(kind, 0.7));
        }
    }
}

fn w(k: &SmoothingKernel, n: usize, r: f64) -> f64 {
    if n == 2 { k.w::<D2>(r) } else { k.w::<D3>(r) }
}

fn f(k: &SmoothingKernel, n: usize, r: f64) -> f64 {
    if n == 2 { k.f::<D2>(r) } else { k.f::<D3>(r) }
}

/// II.15: `S_n int W r^(n-1) dr = 1` and `int F r^(n+1) dr = n / S_n` (sign corrected).
#[test]
fn normalisation() {
    for_all(|kind, n, k| {
        let m0 = sphere_area(n) * integrate(&k, |r| w(&k, n, r) * r.powi(n as i32 - 1));
        assert!(
            (m0 - 1.0).abs() < 1e-10,
            "{kind} {n}D: S_n int W r^(n-1) = {m0}"
        );
        let m2 = integrate(&k, |r| f(&k, n, r) * r.powi(n as i32 + 1));
        let expect = n as f64 / sphere_area(n);
        assert!(
            (m2 / expect - 1.0).abs() < 1e-10,
            "{kind} {n}D: int F r^(n+1) = {m2}, want {expect}"
        );
    });
}

/// `F >= 0`, `W >= 0`, both vanish at and beyond the support, and `F = -(1/r) dW/dr`.
#[test]
fn f_is_non_negative_and_the_derivative_of_w() {
    for_all(|kind, n, k| {
        let r_max = k.radius();
        assert_eq!(w(&k, n, r_max * (1.0 + 1e-12)), 0.0);
        assert_eq!(f(&k, n, r_max * (1.0 + 1e-12)), 0.0);
        // Continuity at the support: W just inside is tiny relative to W(0).
        assert!(
            w(&k, n, r_max * (1.0 - 1e-9)) < 1e-8 * w(&k, n, 0.0),
            "{kind}: W jumps at the support"
        );
        for i in 1..600 {
            let r = r_max * i as f64 / 600.0;
            let (wr, fr) = (w(&k, n, r), f(&k, n, r));
            assert!(
                wr >= 0.0 && fr >= 0.0,
                "{kind} {n}D: W = {wr}, F = {fr} at r = {r}"
            );
            let dr = 1e-6 * k.h;
            let fd = -(w(&k, n, r + dr) - w(&k, n, r - dr)) / (2.0 * dr) / r;
            let scale = f(&k, n, 0.0);
            assert!(
                (fd - fr).abs() < 1e-6 * scale,
                "{kind} {n}D: F = {fr} but -(1/r) dW/dr = {fd} at r = {r}"
            );
        }
    });
}

/// The lattice sums `S = sum_j W_ij V_j` and `M = sum_j r_ij (x) r_ij F_ij V_j` (II.49) over
/// a square/cubic lattice around a node, returning `(|S - 1|, max |M - I|)`.
fn lattice_errors(k: &SmoothingKernel, n: usize, dx: f64) -> (f64, f64) {
    let reach = (k.radius() / dx).ceil() as i64;
    let vol = dx.powi(n as i32);
    let mut s = 0.0;
    let mut m = [[0.0; 3]; 3];
    let zr = if n == 3 { reach } else { 0 };
    for a in -reach..=reach {
        for b in -reach..=reach {
            for c in -zr..=zr {
                let r = [a as f64 * dx, b as f64 * dx, c as f64 * dx];
                let len = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
                s += w(k, n, len) * vol;
                for p in 0..n {
                    for q in 0..n {
                        m[p][q] += r[p] * r[q] * f(k, n, len) * vol;
                    }
                }
            }
        }
    }
    let mut em: f64 = 0.0;
    for (p, row) in m.iter().enumerate().take(n) {
        for (q, &v) in row.iter().enumerate().take(n) {
            em = em.max((v - if p == q { 1.0 } else { 0.0 }).abs());
        }
    }
    ((s - 1.0).abs(), em)
}

/// On a lattice the sums are quadratures of II.15 and II.49: they approach 1 and I as
/// `h/dx` grows. At `h/dx = 2` all kernels are within 1%; doubling `h/dx` to 4 shrinks the
/// error (measured: 3x to 300x depending on the kernel's smoothness; the cubic spline's
/// second moment in 3D converges slowest), so the check is a factor 2. The truncated Gaussian
/// is the exception: the untruncated Gaussian's lattice sums converge like
/// `exp(-pi^2 (h/dx)^2)`, so what remains is the truncation's own kink of relative size
/// `e^-9 ~ 1.2e-4`; its sums must sit below that floor instead.
#[test]
fn lattice_sums_approach_unity_and_identity() {
    for_all(|kind, n, k| {
        let (s2, m2) = lattice_errors(&k, n, k.h / 2.0);
        let (s4, m4) = lattice_errors(&k, n, k.h / 4.0);
        eprintln!(
            "{kind} {n}D: S {s2:.2e} -> {s4:.2e} ({:.1}x), M {m2:.2e} -> {m4:.2e} ({:.1}x)",
            s2 / s4,
            m2 / m4
        );
        assert!(
            s2 < 1e-2 && m2 < 1e-2,
            "{kind} {n}D h/dx = 2: |S-1| = {s2:.2e}, |M-I| = {m2:.2e}"
        );
        let floor = if kind == KernelKind::Gaussian {
            1.234e-4
        } else {
            1e-9
        };
        assert!(
            s4 < 0.5 * s2 || s4 < floor,
            "{kind} {n}D: S error {s2:.2e} -> {s4:.2e}"
        );
        assert!(
            m4 < 0.5 * m2 || m4 < floor,
            "{kind} {n}D: M error {m2:.2e} -> {m4:.2e}"
        );
    });
}

#[test]
fn names_round_trip() {
    for kind in KernelKind::ALL {
        assert_eq!(KernelKind::from_name(kind.name()), Some(kind));
    }
    assert_eq!(KernelKind::from_name("nope"), None);
}

/// Distances `q` across the support (0 to 1.1 of it), at its edge and one ulp either side:
/// where the lane forms of the kernels are checked against the scalar ones.
fn lane_distances<K: Kernel>() -> Vec<f64> {
    let support = K::SUPPORT;
    let mut qs: Vec<f64> = (0..=1000)
        .map(|k| support * 1.1 * k as f64 / 1000.0)
        .collect();
    qs.extend([
        support,
        support * (1.0 - f64::EPSILON),
        support * (1.0 + f64::EPSILON),
    ]);
    qs
}

/// `w2` and `f2` (the two-lane forms the fourth-moment rows call) equal `w` and `f` bit for bit, lane by
/// lane, for every kernel, at distances across the support, at its edge, just beyond it and at
/// zero: the pair loops' results must not depend on whether a neighbour came in a pair.
#[test]
fn two_lane_forms_equal_the_scalar_ones_bit_for_bit() {
    fn check<K: Kernel>() {
        for pair in lane_distances::<K>().windows(2) {
            let (a, b) = (pair[0], pair[1]);
            let (w, f) = (K::w2([a, b]), K::f2([b, a]));
            for (got, want, q) in [
                (w[0], K::w(a), a),
                (w[1], K::w(b), b),
                (f[0], K::f(b), b),
                (f[1], K::f(a), a),
            ] {
                assert_eq!(got.to_bits(), want.to_bits(), "{:?} at q = {q}", K::KIND);
            }
        }
    }
    for kind in KernelKind::ALL {
        with_kernel!(kind, K => check::<K>());
    }
}

/// `w4` and `f4` (the four-lane forms of the pair loops, [`crate::simd`]) equal `w` and `f` bit
/// for bit, lane by lane, for every kernel, on the portable lanes and (where the CPU has it)
/// the AVX2 lanes, at the same distances as above: a pair's value must not depend on its lane,
/// nor on the machine.
#[test]
fn four_lane_forms_equal_the_scalar_ones_bit_for_bit() {
    use crate::simd::{Lanes, Portable};
    fn check<K: Kernel, L: Lanes>() {
        let mut qs = lane_distances::<K>();
        qs.extend([1.0, 1.0 - f64::EPSILON, 0.0]);
        for q in qs.windows(4) {
            let q = [q[0], q[3], q[1], q[2]];
            let (w, f) = (
                K::w4(L::from_array(q)).to_array(),
                K::f4(L::from_array(q)).to_array(),
            );
            for k in 0..4 {
                assert_eq!(
                    w[k].to_bits(),
                    K::w(q[k]).to_bits(),
                    "{:?} w at q = {}",
                    K::KIND,
                    q[k]
                );
                assert_eq!(
                    f[k].to_bits(),
                    K::f(q[k]).to_bits(),
                    "{:?} f at q = {}",
                    K::KIND,
                    q[k]
                );
            }
        }
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn check_avx<K: Kernel>() {
        check::<K, crate::simd::x86::Avx>();
    }
    for kind in KernelKind::ALL {
        with_kernel!(kind, K => check::<K, Portable>());
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 checked.
            with_kernel!(kind, K => unsafe { check_avx::<K>() });
        }
    }
}
