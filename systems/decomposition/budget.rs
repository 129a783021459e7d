//! A per-rank memory budget, checked before a scene's particles are allocated: the estimate
//! of the largest rank's bytes against it, and the fewest ranks on which the scene fits.

use super::{DomainDecomposition, HaloDepth};
use crate::dim::Dim;
use crate::error::{SphError, SphResult};
use crate::kernel::SmoothingKernel;
use crate::simulation::Simulation;

/// The most memory a rank may hold, and the bytes per particle its estimate assumes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MemoryBudget {
    /// Bytes per rank.
    pub bytes_per_rank: u64,
    /// Peak bytes per particle held by a rank, owned or ghost (`None`: the measured default
    /// of the dimension, [`MemoryBudget::DEFAULT_BYTES_PER_PARTICLE`]).
    pub bytes_per_particle: Option<f64>,
}

impl MemoryBudget {
    /// Peak resident bytes per particle of the Taylor-Green scenes on one rank, 2D and 3D
    /// (the `distributed` example's `peak_rss_max_bytes` over its particles: 738 B at 1e6
    /// in 2D, 1031 B at 96^3 in 3D, rounded up): the estimate's default. The fixed part of
    /// a process (code, the MPI library, thread stacks: about 27 MB) is not in it.
    pub const DEFAULT_BYTES_PER_PARTICLE: [f64; 2] = [800.0, 1100.0];

    /// The budget's bytes per particle in dimension `n`.
    pub fn bytes_per_particle(&self, n: usize) -> f64 {
        self.bytes_per_particle
            .unwrap_or(Self::DEFAULT_BYTES_PER_PARTICLE[if n == 3 { 1 } else { 0 }])
    }
}

/// The particles the largest rank holds, owned and ghosts, when `particles` on a lattice of
/// spacing `dx` (m) fill a box shared by `ranks` ranks with a halo `halo` (m) deep: each
/// part a cube (square) of side `a = (particles / ranks)^(1/n) dx`, its halo the shell of
/// width `halo` around it on every side, `((a + 2 halo)^n - a^n) / dx^n`. An upper bound for
/// the compact parts of recursive bisection (a part on an open face of the box has no halo
/// there); a part cannot hold more ghosts than the other ranks' particles.
pub fn rank_particles(particles: usize, ranks: usize, n: usize, dx: f64, halo: f64) -> f64 {
    let ranks = ranks.max(1);
    let owned = (particles as f64 / ranks as f64).ceil();
    if ranks == 1 {
        return owned;
    }
    let side = owned.powf(1.0 / n as f64);
    let ghosts = (side + 2.0 * halo / dx).powi(n as i32) - owned;
    owned + ghosts.min(particles as f64 - owned).max(0.0)
}

impl<D: Dim> Simulation<D> {
    /// Refuses, before a scene allocates them, `particles` on a lattice of spacing `dx` (m)
    /// when the largest rank's estimate ([`rank_particles`] times the bytes per particle)
    /// exceeds the [`DomainDecomposition::memory_budget`]; the error names the fewest ranks
    /// on which the scene fits. `Ok` without a budget. The scene helpers (the Taylor-Green
    /// starts of the `validation` module) call it; a scene of one's own calls it before
    /// spawning.
    pub fn check_memory_budget(&self, particles: usize, dx: f64) -> SphResult<()> {
        let world = self.world();
        let Some(config) = world.get_resource::<DomainDecomposition>() else {
            return Ok(());
        };
        let Some(budget) = config.budget else {
            return Ok(());
        };
        let radius = world.resource::<SmoothingKernel>().radius();
        let depth = world
            .get_resource::<HaloDepth>()
            .map_or(1.0, |d| d.supports)
            .max(config.halo_supports);
        let halo = depth * radius;
        let per = budget.bytes_per_particle(D::N);
        let bytes = |ranks: usize| rank_particles(particles, ranks, D::N, dx, halo) * per;
        let ranks = config.ranks.size();
        let needed = bytes(ranks);
        if needed <= budget.bytes_per_rank as f64 {
            return Ok(());
        }
        // The estimate falls with the rank count towards the halo's floor: search upwards,
        // doubling, then bisect.
        let fits = |r: usize| bytes(r) <= budget.bytes_per_rank as f64;
        let mut hi = ranks.max(1);
        while !fits(hi) && hi < 1 << 24 {
            hi *= 2;
        }
        let ranks_needed = fits(hi).then(|| {
            let mut lo = hi / 2;
            while hi - lo > 1 {
                let mid = (lo + hi) / 2;
                if fits(mid) { hi = mid } else { lo = mid }
            }
            hi
        });
        let advice = match ranks_needed {
            Some(r) => format!("run it on at least {r} ranks, or raise the budget"),
            None => "no rank count fits: the halo of one part alone exceeds the budget".into(),
        };
        Err(SphError::MemoryBudget {
            particles,
            ranks,
            needed: needed as u64,
            budget: budget.bytes_per_rank,
            bytes_per_particle: per,
            ranks_needed,
            advice,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_estimate_is_the_part_and_its_shell() {
        // One rank: every particle, no halo.
        assert_eq!(rank_particles(1000, 1, 3, 0.1, 0.2), 1000.0);
        // 8 ranks of a 20^3 lattice: parts of 10^3, a shell 2 deep: 14^3.
        assert!((rank_particles(8000, 8, 3, 0.1, 0.2) - 14f64.powi(3)).abs() < 1e-9);
        // 2D, 4 ranks of 40^2: 20^2 parts, a shell 4 deep: 28^2.
        assert!((rank_particles(1600, 4, 2, 0.025, 0.1) - 784.0).abs() < 1e-9);
        // Never more than the whole system.
        assert_eq!(rank_particles(100, 50, 2, 0.1, 1.0), 100.0);
    }
}
