//! A fourth-moment correction of any dissipation model: pair weights that make the discrete
//! viscous operator's lattice quadrature exact, so that the shear viscosity is the one set.
//!
//! **Why.** For a smooth velocity field, `u_ij = r_ij . grad u - (1/2) (r_ij . grad)^2 u + ...`,
//! so the MCG force density (II.43) reads, to leading order,
//! `2 (n+2) mu M_abcd d_c d_d u_b / 2` with the fourth moment of the particle arrangement
//! `M_abcd = sum_j V_j F(r_ij) r_ij^2 e_a e_b e_c e_d` (`e = r_ij / |r_ij|`, dimensionless
//! after the kernel's normalisation). The continuum gives `M = (S_abcd) / (n+2)`, with the
//! isotropic tensor `S_abcd = d_ab d_cd + d_ac d_bd + d_ad d_bc`, and the Navier-Stokes term
//! with `lambda = mu` (II.39-II.42). A square or cubic lattice has an isotropic second
//! moment but not an isotropic fourth one (cubic symmetry allows a term in `sum_k e_k^4`), so
//! a shear wave along a lattice axis decays with `mu_eff / mu` = 0.80 at h/dx = 1.3 (Wendland
//! C2, 2D), and no refinement at fixed `h/dx` removes it.
//!
//! **The correction.** Each particle gets a weight over directions, quartic in `e`,
//! `w_i(e) = 1 + sum_I d_iI p_I(e)` over the monomials `p_I = e_x^a e_y^b e_z^c`,
//! `a + b + c = 4` (5 in 2D, 15 in 3D), with the coefficients `d_i` chosen so that the
//! weighted fourth moment is the continuum's, scaled by the particle's kernel completeness:
//!
//! `sum_j V_j F r^2 w_i(e_ij) p_I(e_ij) = alpha_i S_I`, `alpha_i = Gamma_i / (n+2)`,
//! `Gamma_i = sum_j V_j W_ij` (self included; 1 in the bulk of any uniform lattice, about 1/2
//! at a free surface, where the plain model's one-sided sum is the right viscous stress and
//! is kept),
//!
//! `S_I = (a-1)!! (b-1)!! (c-1)!!` for even exponents and 0 otherwise: a linear system
//! `G d = alpha S - m` with the Gram matrix `G_IJ = sum_j V_j F r^2 p_I p_J` (symmetric,
//! positive definite when the neighbours span the quartics) and the measured moments
//! `m_I = sum_j V_j F r^2 p_I`. Since `e . e = 1`, the second moment `M_abcc` is corrected
//! with it. The pair `(i, j)` uses the mean weight `w_ij = 1 + (d_i + d_j) . p(e_ij) / 2`
//! (a wall neighbour lends the fluid particle's `d_i`), clamped to `[0, 2]`: `w_ij = w_ji`
//! keeps `Q_ij = -Q_ji`, a scalar weight keeps MCG's forces central, and `w_ij >= 0` keeps
//! every pair's dissipation `>= 0`; the heating uses the same weighted pairs, so
//! `sum_i heating_i = Phi_D` still holds exactly. The continuum limit is unchanged (`d -> 0`
//! as the arrangement becomes isotropic), so is every viscosity the model stands for
//! (`kappa = mu (1 + 2/n)` for MCG, the paper's claim), while the lattice quadrature error of
//! the fourth moment is removed. Where the Gram matrix is singular (too few neighbours to span
//! the quartics, a pivot below `1e-10` of its trace) the particle keeps `d_i = 0`.
//!
//! This is the idea of the tensor-corrected second-derivative operators (Fatehi & Manzari
//! 2011, Comput. Math. Appl. 61, 482: the rank-4 moment inverted per particle), applied as a
//! scalar weight per pair so that the model's pair structure, and with it the conservation of
//! linear and angular momentum and the sign of the dissipation, is kept.
//!
//! Cost: one more pair pass per step, with a 5 x 5 (2D) or 15 x 15 (3D) Cholesky solve per
//! particle, and the weight in the dissipation pass.

use super::{DissipationModel, DissipationPlugin};
use crate::components::{DenseIndex, Volume};
use crate::dim::{Dim, Vector};
use crate::error::SphResult;
use crate::kernel::{Kernel, KernelEval, SmoothingKernel};
use crate::neighbours::NeighbourList;
use crate::output::{ParticleColumns, RunMetadata};
use crate::plugin::{Family, PairLists, Scene, SphPlugin};
use crate::schedule::RunStatus;
use crate::schedule::SphSystems;
use crate::simulation::Simulation;
use crate::systems::decomposition::Halo;
use crate::systems::gather;
use crate::systems::walls::{WallBoundary, WallSlip};
use crate::with_kernel;
use bevy_ecs::prelude::*;
use rayon::prelude::*;

/// Largest number of quartic monomials (3D).
pub const MAX_QUARTICS: usize = 15;

/// Number of quartic monomials in dimension `n`: 5 (2D) or 15 (3D).
pub const fn quartic_count(n: usize) -> usize {
    if n == 2 { 5 } else { MAX_QUARTICS }
}

/// The exponents `(a, b, c)` of the quartic monomials `x^a y^b z^c`, in the order of
/// [`quartics`]: the first 5 (with `c = 0`) are the 2D ones.
pub const QUARTIC_EXPONENTS: [[u8; 3]; MAX_QUARTICS] = [
    [4, 0, 0],
    [3, 1, 0],
    [2, 2, 0],
    [1, 3, 0],
    [0, 4, 0],
    [3, 0, 1],
    [2, 1, 1],
    [1, 2, 1],
    [0, 3, 1],
    [2, 0, 2],
    [1, 1, 2],
    [0, 2, 2],
    [1, 0, 3],
    [0, 1, 3],
    [0, 0, 4],
];

/// The quartic monomials of `r` (m^4), in the order of [`QUARTIC_EXPONENTS`] (the first
/// [`quartic_count`] entries are set, the rest zero).
#[inline(always)]
pub fn quartics<V: Vector>(r: V) -> [f64; MAX_QUARTICS] {
    let (x, y) = (r.get(0), r.get(1));
    let (x2, y2) = (x * x, y * y);
    let mut p = [0.0; MAX_QUARTICS];
    p[0] = x2 * x2;
    p[1] = x2 * x * y;
    p[2] = x2 * y2;
    p[3] = x * y2 * y;
    p[4] = y2 * y2;
    if V::DIM == 3 {
        let z = r.get(2);
        let z2 = z * z;
        p[5] = x2 * x * z;
        p[6] = x2 * y * z;
        p[7] = x * y2 * z;
        p[8] = y2 * y * z;
        p[9] = x2 * z2;
        p[10] = x * y * z2;
        p[11] = y2 * z2;
        p[12] = x * z2 * z;
        p[13] = y * z2 * z;
        p[14] = z2 * z2;
    }
    p
}

/// The components `S_I` of the isotropic tensor `d_ab d_cd + d_ac d_bd + d_ad d_bc` for the
/// monomials of [`QUARTIC_EXPONENTS`]: `(a-1)!! (b-1)!! (c-1)!!` if all exponents are even.
pub fn isotropic_components() -> [f64; MAX_QUARTICS] {
    let mut s = [0.0; MAX_QUARTICS];
    for (si, e) in s.iter_mut().zip(QUARTIC_EXPONENTS) {
        if e.iter().all(|&k| k % 2 == 0) {
            *si = e.iter().map(|&k| if k == 4 { 3.0 } else { 1.0 }).product();
        }
    }
    s
}

/// The per-particle coefficients `d_i` of the quartic weights, in dense (cell) order: the
/// resource the correction system writes and the dissipation system reads when present.
#[derive(Resource, Clone, Debug, Default)]
pub struct FourthMomentCorrection<D: Dim> {
    /// `d_i` (dimensionless: the weights multiply `p(e)` of unit vectors), [`quartic_count`]
    /// values per dense index, row after row.
    pub coefficients: Vec<f64>,
    /// Particles of the last evaluation whose Gram matrix was singular (`d_i = 0`).
    pub singular: usize,
    _dim: std::marker::PhantomData<D>,
}

impl<D: Dim> FourthMomentCorrection<D> {
    /// Number of particles (rows).
    pub fn len(&self) -> usize {
        self.coefficients.len() / quartic_count(D::N)
    }

    /// Whether there are no rows.
    pub fn is_empty(&self) -> bool {
        self.coefficients.is_empty()
    }

    /// The coefficients `d_i` of dense index `i`.
    #[inline(always)]
    pub fn row(&self, i: usize) -> &[f64] {
        let nq = quartic_count(D::N);
        &self.coefficients[i * nq..(i + 1) * nq]
    }

    /// The weight `w_ij = clamp(1 + (d_i + d_j) . p(e_ij) / 2, 0, 2)` of the pair at
    /// separation `r_ij` (m), `r2 = |r_ij|^2`; `j = None` for a wall neighbour (`d_j = d_i`).
    pub fn weight(&self, i: usize, j: Option<usize>, rij: D::Vector, r2: f64) -> f64 {
        if D::N == 2 {
            self.rows::<5>().weight(i, j, rij, r2)
        } else {
            self.rows::<MAX_QUARTICS>().weight(i, j, rij, r2)
        }
    }

    /// The rows as arrays of `NQ` (which must be [`quartic_count`]): the form the pair loops
    /// read.
    pub fn rows<const NQ: usize>(&self) -> CorrectionRows<'_, NQ> {
        assert_eq!(
            NQ,
            quartic_count(D::N),
            "rows of {} quartics",
            quartic_count(D::N)
        );
        CorrectionRows(self.coefficients.as_chunks::<NQ>().0)
    }
}

/// The coefficients `d_i` as rows of `NQ` values (see [`FourthMomentCorrection::rows`]).
#[derive(Copy, Clone, Debug)]
pub struct CorrectionRows<'a, const NQ: usize>(pub &'a [[f64; NQ]]);

impl<const NQ: usize> CorrectionRows<'_, NQ> {
    /// [`FourthMomentCorrection::weight`].
    #[inline(always)]
    pub fn weight<V: Vector>(&self, i: usize, j: Option<usize>, rij: V, r2: f64) -> f64 {
        let q = quartics(rij);
        let di = &self.0[i];
        let mut s = 0.0;
        match j {
            Some(j) => {
                let dj = &self.0[j];
                for k in 0..NQ {
                    s += (di[k] + dj[k]) * q[k];
                }
                s *= 0.5;
            }
            None => {
                for k in 0..NQ {
                    s += di[k] * q[k];
                }
            }
        }
        (1.0 + s / (r2 * r2)).clamp(0.0, 2.0)
    }
}

/// Solves `G d = b` for the symmetric `NQ x NQ` matrix `G` by Cholesky; `None` when a pivot
/// falls below `1e-10` of the trace (the neighbours do not span the quartics).
#[allow(clippy::needless_range_loop)] // the textbook index form of the factorisation
fn cholesky_solve<const NQ: usize>(g: &mut [[f64; NQ]; NQ], b: &mut [f64; NQ]) -> Option<()> {
    let nq = NQ;
    let trace: f64 = (0..nq).map(|k| g[k][k]).sum();
    if !(trace > 0.0 && trace.is_finite()) {
        return None;
    }
    let tol = 1e-10 * trace;
    for k in 0..nq {
        let mut pivot = g[k][k];
        for l in 0..k {
            pivot -= g[k][l] * g[k][l];
        }
        if !(pivot > tol) {
            return None;
        }
        let pivot = pivot.sqrt();
        g[k][k] = pivot;
        for r in k + 1..nq {
            let mut v = g[r][k];
            for l in 0..k {
                v -= g[r][l] * g[k][l];
            }
            g[r][k] = v / pivot;
        }
    }
    // L y = b, then L^T d = y.
    for k in 0..nq {
        let mut v = b[k];
        for l in 0..k {
            v -= g[k][l] * b[l];
        }
        b[k] = v / g[k][k];
    }
    for k in (0..nq).rev() {
        let mut v = b[k];
        for l in k + 1..nq {
            v -= g[l][k] * b[l];
        }
        b[k] = v / g[k][k];
    }
    Some(())
}

/// The degree-8 monomials `p_I p_J` the Gram matrix needs, each once: `(I, J)` of a
/// representative pair per distinct exponent, and for every `(I, J)` the index of its
/// product; the first 9 entries serve 2D. The Gram matrix is
/// accumulated as these 9 (2D) or 45 (3D) moments rather than its 15 or 120 entries.
struct Octics {
    rep: [[usize; 2]; 45],
    index: [[usize; MAX_QUARTICS]; MAX_QUARTICS],
}

const OCTICS: Octics = {
    let mut o = Octics {
        rep: [[0; 2]; 45],
        index: [[0; MAX_QUARTICS]; MAX_QUARTICS],
    };
    let mut exps = [[0u8; 3]; 45];
    let mut count = 0;
    // 2D products first (both quartics with z exponent 0, i.e. I, J < 5), so that the first
    // 9 entries are the 2D ones.
    let mut pass = 0;
    while pass < 2 {
        let mut i = 0;
        while i < MAX_QUARTICS {
            let mut j = 0;
            while j <= i {
                let two_d = i < 5 && j < 5;
                if (pass == 0) == two_d {
                    let (ei, ej) = (QUARTIC_EXPONENTS[i], QUARTIC_EXPONENTS[j]);
                    let e = [ei[0] + ej[0], ei[1] + ej[1], ei[2] + ej[2]];
                    let mut k = 0;
                    while k < count {
                        if exps[k][0] == e[0] && exps[k][1] == e[1] && exps[k][2] == e[2] {
                            break;
                        }
                        k += 1;
                    }
                    if k == count {
                        exps[k] = e;
                        o.rep[k] = [i, j];
                        count += 1;
                    }
                    o.index[i][j] = k;
                    o.index[j][i] = k;
                }
                j += 1;
            }
            i += 1;
        }
        pass += 1;
    }
    assert!(count == 45);
    o
};

/// The coefficients `d_i` of every particle in cell order, [`quartic_count`] per particle
/// (zero where the Gram matrix is singular), from the neighbour list, the volumes `volume[j]`
/// (m^n) in dense order, and whether wall neighbours count (they do unless the walls are
/// free-slip, where the dissipation skips them). Returns the number of singular fluid
/// particles.
pub fn fourth_moment_coefficients<D: Dim, K: Kernel>(
    list: &NeighbourList<D>,
    h: f64,
    volume: &[f64],
    walls_count: bool,
    out: &mut Vec<f64>,
) -> usize {
    if D::N == 2 {
        coefficients::<D, K, 5, 9>(list, h, volume, walls_count, out)
    } else {
        coefficients::<D, K, MAX_QUARTICS, 45>(list, h, volume, walls_count, out)
    }
}

/// The representative pairs of [`OCTICS`] as a constant of its own, so that the pair loop
/// over them unrolls with constant indices.
const OCTIC_PAIRS: [[usize; 2]; 45] = OCTICS.rep;

fn coefficients<D: Dim, K: Kernel, const NQ: usize, const N8: usize>(
    list: &NeighbourList<D>,
    h: f64,
    volume: &[f64],
    walls_count: bool,
    out: &mut Vec<f64>,
) -> usize {
    let kern = KernelEval::<D, K>::new(h);
    let s = isotropic_components();
    let norm = 1.0 / (D::N as f64 + 2.0);
    let w0 = kern.w0();
    // Each row depends on its particle alone (as in `NeighbourList::par_compute`), written in
    // place: the same values for any number of threads, no allocation per step.
    out.clear();
    out.resize(list.len() * NQ, 0.0);
    let row = |i: usize| -> Option<[f64; NQ]> {
        // A ghost's row is its owner's (the halo refresh that follows).
        if list.is_wall(i) || list.is_ghost(i) {
            return Some([0.0; NQ]);
        }
        // (Gamma_i, the degree-8 moments, m) summed in list order, two neighbours at a time
        // for the kernel.
        type Acc<const NQ: usize, const N8: usize> = (f64, [f64; N8], [f64; NQ]);
        #[inline(always)]
        #[allow(clippy::needless_range_loop)] // constant bounds and indices: fully unrolled
        fn add<V: Vector, const NQ: usize, const N8: usize>(
            acc: &mut Acc<NQ, N8>,
            rij: V,
            r2: f64,
            vj: f64,
            w: f64,
            f: f64,
        ) {
            acc.0 += vj * w;
            // omega p(e) with omega = V F r^2 and p(e) = p(r) / r^4.
            let omega = vj * f * r2;
            let inv = 1.0 / (r2 * r2);
            let q = quartics(rij);
            let p: [f64; NQ] = std::array::from_fn(|a| q[a] * inv);
            let wp: [f64; NQ] = std::array::from_fn(|a| omega * p[a]);
            for a in 0..NQ {
                acc.2[a] += wp[a];
            }
            for k in 0..N8 {
                let [a, b] = OCTIC_PAIRS[k];
                acc.1[k] += wp[a] * p[b];
            }
        }
        let mut acc: Acc<NQ, N8> = (volume[i] * w0, [0.0; N8], [0.0; NQ]);
        list.for_each_neighbour_pair(
            i,
            &mut acc,
            |acc, j, rij, r2| {
                let r = [r2[0].sqrt(), r2[1].sqrt()];
                let (w, f) = (kern.w2(r), kern.f2(r));
                for l in 0..2 {
                    if walls_count || !list.is_wall(j[l]) {
                        add(acc, rij[l], r2[l], volume[j[l]], w[l], f[l]);
                    }
                }
            },
            |acc, j, rij, r2| {
                if walls_count || !list.is_wall(j) {
                    let r = r2.sqrt();
                    add(acc, rij, r2, volume[j], kern.w(r), kern.f(r));
                }
            },
        );
        let (gamma, m8, mut m) = acc;
        let mut g = [[0.0; NQ]; NQ];
        for (a, row) in g.iter_mut().enumerate() {
            for (b, v) in row.iter_mut().enumerate() {
                *v = m8[OCTICS.index[a][b]];
            }
        }
        for a in 0..NQ {
            m[a] = gamma * norm * s[a] - m[a];
        }
        cholesky_solve(&mut g, &mut m).map(|()| m)
    };
    out.par_chunks_mut(NQ)
        .enumerate()
        .with_min_len(256)
        .map(|(i, out)| match row(i) {
            Some(d) => {
                out.copy_from_slice(&d);
                0
            }
            None => 1,
        })
        .sum()
}

/// Computes [`FourthMomentCorrection`] from the current neighbour list and volumes (after
/// the density, before the dissipation).
pub fn fourth_moment_correction<D: Dim>(
    list: Res<NeighbourList<D>>,
    kernel: Res<SmoothingKernel>,
    boundary: Option<Res<WallBoundary>>,
    particles: Query<(&DenseIndex, &Volume)>,
    mut correction: ResMut<FourthMomentCorrection<D>>,
    halo: Option<Res<Halo>>,
    mut status: ResMut<RunStatus>,
    mut volume: Local<Vec<f64>>,
) {
    gather(
        &mut volume,
        list.len(),
        particles.iter().map(|(d, v)| (d.0, v.0)),
    );
    let walls_count = boundary.is_none_or(|b| b.slip != WallSlip::FreeSlip);
    let correction = &mut *correction;
    correction.singular = with_kernel!(kernel.kind, K => fourth_moment_coefficients::<D, K>(
        &list, kernel.h, &volume, walls_count, &mut correction.coefficients));
    // The dissipation reads the neighbours' rows: the ghosts' come from their owners.
    if let Some(halo) = halo.filter(|_| status.error.is_none())
        && let Err(e) = halo.refresh_rows(&mut correction.coefficients, quartic_count(D::N))
    {
        status.fail(e);
    }
}

/// Dissipation model `M` with the fourth-moment correction: `M`'s plugin, the
/// [`FourthMomentCorrection`] resource and [`fourth_moment_correction`] in the Dissipation
/// set before `M`'s pair system, which then weights every pair by `w_ij`. Replaces any other
/// dissipation plugin (same family).
///
/// ```
/// use ecsph::prelude::*;
/// use ecsph::systems::dissipation::FourthMomentCorrected;
/// let builder = SimulationBuilder::<D2>::new()
///     .add_plugin(FourthMomentCorrected(MonaghanClearyGingold::new(1e-2)));
/// assert!(builder.plugin_names().contains(&"mcg"));
/// ```
#[derive(Copy, Clone, Debug)]
pub struct FourthMomentCorrected<M>(pub M);

impl<D: Dim, M: DissipationModel> SphPlugin<D> for FourthMomentCorrected<M> {
    fn name(&self) -> &'static str {
        self.0.name()
    }
    fn pair_lists(&self, _scene: &Scene<'_, D>) -> PairLists {
        PairLists::FULL
            .because("the fourth-moment correction's weighted pairs have a full-list pass only")
    }
    fn family(&self) -> Option<Family> {
        Some(Family::of::<crate::systems::dissipation::DissipationFamily>())
    }
    fn validate(&self, scene: &Scene<'_, D>) -> SphResult<()> {
        SphPlugin::<D>::validate(&DissipationPlugin(self.0), scene)
    }
    fn describe(&self, m: &mut RunMetadata) {
        SphPlugin::<D>::describe(&DissipationPlugin(self.0), m);
        m.set("dissipation_correction", "fourth-moment");
    }
    fn columns(&self, columns: &mut ParticleColumns) {
        SphPlugin::<D>::columns(&DissipationPlugin(self.0), columns);
    }
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        sim.world_mut()
            .insert_resource(FourthMomentCorrection::<D>::default());
        sim.add_system(SphSystems::Dissipation, fourth_moment_correction::<D>);
        SphPlugin::<D>::build(&DissipationPlugin(self.0), sim)
    }
    fn finish(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        SphPlugin::<D>::finish(&DissipationPlugin(self.0), sim)
    }
}
