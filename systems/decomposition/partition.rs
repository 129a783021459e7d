//! Which rank owns which part of space: recursive coordinate bisection (Berger & Bokhari 1987,
//! IEEE Trans. Comput. C-36, 570) or slabs along one axis, both cut at particle-count
//! quantiles.
//!
//! A partition is a binary tree of cuts: a node splits its ranks `r0..r1` into
//! `r0..r0 + k/2` below the cut and the rest at or above it (`k = r1 - r0`), at the coordinate
//! below which `k/2 / k` of the node's particles lie. Bisection cuts each node along the
//! longest extent of its particles, so that the parts stay compact (the halo of a part is its
//! surface); slabs cut every node along the same axis. An odd rank count is split unevenly
//! (3 = 1 + 2), with the particles in proportion. The partition changes nothing in the
//! results (every rank count and every cut gives the one-rank state bit for bit): it decides
//! only how much work and how much halo each rank has.
//!
//! Why not the `coupe` crate (0.1; read, not adopted): its recursive coordinate and inertial
//! bisections return a part number per point for `2^k` parts only, cycle the axes rather than
//! cut the longest extent, and keep no cuts, so that a particle that moves between re-cuts
//! has no owner to look up; its Hilbert curve is two-dimensional; and it brings 72 crates
//! (nalgebra, ndarray, sprs, an async runtime) into a build this crate keeps at a few minutes.
//! On a periodic 256 x 64 x 64 box on 4 ranks, cycling the axes (x, then y) gives parts of
//! 128 x 32 x 64 with about 63 000 ghosts each (24% of owned), cutting the longest extent
//! gives 64^3 cubes with 24 576 (9.4%).

use crate::distributed::{Ranks, from_bytes, to_bytes};
use crate::error::SphResult;

/// How the ranks divide space.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Partitioning {
    /// Recursive coordinate bisection: every cut across the longest extent of the part it
    /// splits (the default: compact parts, the least halo for a given rank count from 4
    /// ranks on).
    #[default]
    Bisection,
    /// Slabs along one axis (`None`: the longest extent of the whole fluid).
    Slabs(Option<usize>),
}

/// One cut of a [`Partition`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cut {
    /// Axis of the cut (0 = x).
    pub axis: usize,
    /// Coordinate of the cut (m): a point with `x[axis] < at` lies below it.
    pub at: f64,
    /// Ranks `ranks.0..ranks.1` share the node; `ranks.0..mid` lie below the cut.
    pub ranks: (usize, usize),
    /// The first rank at or above the cut.
    pub mid: usize,
    /// Child nodes below and above the cut (`None`: a single rank).
    pub below: Option<usize>,
    /// See [`below`](Self::below).
    pub above: Option<usize>,
}

/// A partition of space among `ranks` ranks (see the [module docs](self)).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Partition {
    /// The cuts, root first (empty for one rank).
    pub cuts: Vec<Cut>,
    /// Number of ranks.
    pub ranks: usize,
}

impl Partition {
    /// The partition of `points` (the first `n` coordinates of each are used) among `ranks`
    /// ranks. Reorders `points`.
    pub fn new(points: &mut [[f64; 3]], n: usize, ranks: usize, how: Partitioning) -> Self {
        let mut p = Partition {
            cuts: Vec::new(),
            ranks: ranks.max(1),
        };
        let axis = match how {
            Partitioning::Bisection => None,
            Partitioning::Slabs(Some(a)) => Some(a.min(n - 1)),
            Partitioning::Slabs(None) => Some(longest(points, n)),
        };
        p.split(points, n, (0, p.ranks), axis);
        p
    }

    /// Appends the cut of the ranks `r` at `at` on `axis`, the first `low` of them below it,
    /// its halves still open; returns its node.
    fn push_cut(&mut self, axis: usize, at: f64, r: (usize, usize), low: usize) -> usize {
        self.cuts.push(Cut {
            axis,
            at,
            ranks: r,
            mid: r.0 + low,
            below: None,
            above: None,
        });
        self.cuts.len() - 1
    }

    /// Adds the node of ranks `r` over `points`, cut along `fixed` or, when `None`, the
    /// longest extent; returns its index (`None` for one rank).
    fn split(
        &mut self,
        points: &mut [[f64; 3]],
        n: usize,
        r: (usize, usize),
        fixed: Option<usize>,
    ) -> Option<usize> {
        let k = r.1 - r.0;
        if k < 2 {
            return None;
        }
        let low = k / 2;
        let axis = fixed.unwrap_or_else(|| longest(points, n));
        // The count quantile: the first point at or above the cut is the one at `m` in the
        // order along the axis.
        let m = points.len() * low / k;
        let at = if points.is_empty() {
            0.0
        } else {
            let (_, x, _) = points.select_nth_unstable_by(m, |a, b| a[axis].total_cmp(&b[axis]));
            x[axis]
        };
        // Points at the cut's coordinate go above it, whichever side of `m` the selection
        // left them.
        let (mut below, mut above): (Vec<[f64; 3]>, Vec<[f64; 3]>) =
            points.iter().partition(|p| p[axis] < at);
        let node = self.push_cut(axis, at, r, low);
        let b = self.split(&mut below, n, (r.0, r.0 + low), fixed);
        let a = self.split(&mut above, n, (r.0 + low, r.1), fixed);
        self.cuts[node].below = b;
        self.cuts[node].above = a;
        Some(node)
    }

    /// The partition that [`new`](Self::new) gives for the union of every rank's `points`,
    /// computed without gathering them: each cut's count quantile is found by histograms of
    /// the node's coordinates summed over the ranks ([`BINS`] bins, refined in the bin that
    /// holds the quantile until at most [`GATHERED`] candidates are left, which are then
    /// gathered and selected exactly). Collective: every rank calls it with its own points;
    /// each rank holds `O(points + BINS)` memory, never the whole system. The cuts equal
    /// those of [`new`](Self::new) bit for bit (the quantile is the same point of the union).
    pub fn distributed(
        ranks: &Ranks,
        points: &[[f64; 3]],
        n: usize,
        how: Partitioning,
    ) -> SphResult<Self> {
        let mut p = Partition {
            cuts: Vec::new(),
            ranks: ranks.size().max(1),
        };
        let fixed = match how {
            Partitioning::Bisection => None,
            Partitioning::Slabs(Some(a)) => Some(a.min(n - 1)),
            Partitioning::Slabs(None) => {
                let (_, lo, hi) = extents(ranks, points, n)?;
                Some(longest_of(&lo, &hi, n))
            }
        };
        p.split_distributed(ranks, points.to_vec(), n, (0, p.ranks), fixed)?;
        Ok(p)
    }

    /// [`split`](Self::split) with the quantile found collectively (see
    /// [`distributed`](Self::distributed)); `points` are this rank's of the node. Every rank
    /// walks the same tree (it depends only on the rank counts), so the collectives match.
    fn split_distributed(
        &mut self,
        ranks: &Ranks,
        points: Vec<[f64; 3]>,
        n: usize,
        r: (usize, usize),
        fixed: Option<usize>,
    ) -> SphResult<Option<usize>> {
        let k = r.1 - r.0;
        if k < 2 {
            return Ok(None);
        }
        let low = k / 2;
        let (total, lo, hi) = extents(ranks, &points, n)?;
        let axis = fixed.unwrap_or_else(|| longest_of(&lo, &hi, n));
        let m = total * low / k;
        let at = if total == 0 {
            0.0
        } else {
            let values: Vec<f64> = points.iter().map(|p| p[axis]).collect();
            select(ranks, values, m, lo[axis], hi[axis])?
        };
        let (below, above): (Vec<[f64; 3]>, Vec<[f64; 3]>) =
            points.into_iter().partition(|p| p[axis] < at);
        let node = self.push_cut(axis, at, r, low);
        let b = self.split_distributed(ranks, below, n, (r.0, r.0 + low), fixed)?;
        let a = self.split_distributed(ranks, above, n, (r.0 + low, r.1), fixed)?;
        self.cuts[node].below = b;
        self.cuts[node].above = a;
        Ok(Some(node))
    }

    /// The part of space rank `rank` owns: the box of the points with `lower[k] <= x[k] <
    /// upper[k]` on every axis (m; infinite where no cut bounds it), which are the points
    /// [`owner`](Self::owner) gives to `rank`. A rank the partition does not know owns an
    /// empty box.
    pub fn part(&self, rank: usize) -> ([f64; 3], [f64; 3]) {
        let (mut lower, mut upper) = ([f64::NEG_INFINITY; 3], [f64::INFINITY; 3]);
        if rank >= self.ranks.max(1) {
            return ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        }
        let mut node = (!self.cuts.is_empty()).then_some(0);
        while let Some(n) = node {
            let c = &self.cuts[n];
            if rank < c.mid {
                upper[c.axis] = upper[c.axis].min(c.at);
                node = c.below;
            } else {
                lower[c.axis] = lower[c.axis].max(c.at);
                node = c.above;
            }
        }
        (lower, upper)
    }

    /// The rank that owns the point `x` (m).
    pub fn owner(&self, x: [f64; 3]) -> usize {
        let Some(mut node) = (!self.cuts.is_empty()).then_some(0) else {
            return 0;
        };
        loop {
            let c = &self.cuts[node];
            let (next, rank) = if x[c.axis] < c.at {
                (c.below, c.ranks.0)
            } else {
                (c.above, c.mid)
            };
            match next {
                Some(n) => node = n,
                None => return rank,
            }
        }
    }
}

/// The axis of the longest extent of `points` (the lowest axis on a tie; 0 when empty).
fn longest(points: &[[f64; 3]], n: usize) -> usize {
    let (lo, hi) = bounds(points, n);
    longest_of(&lo, &hi, n)
}

fn bounds(points: &[[f64; 3]], n: usize) -> ([f64; 3], [f64; 3]) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in points {
        for k in 0..n {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi)
}

/// The axis of the longest extent of the box `lo..hi` (the lowest on a tie; 0 when empty).
fn longest_of(lo: &[f64; 3], hi: &[f64; 3], n: usize) -> usize {
    (0..n)
        .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])).then(b.cmp(&a)))
        .filter(|_| lo[0] <= hi[0])
        .unwrap_or(0)
}

/// Histogram bins per refinement of a distributed quantile.
pub const BINS: usize = 1024;
/// Candidates (over all ranks) below which a distributed quantile gathers them and selects
/// exactly.
pub const GATHERED: usize = 4096;

/// The count and bounds of the union of every rank's `points` (two collectives).
fn extents(ranks: &Ranks, points: &[[f64; 3]], n: usize) -> SphResult<(usize, [f64; 3], [f64; 3])> {
    let (lo, hi) = bounds(points, n);
    let mut count = [points.len() as f64];
    ranks.sum(&mut count)?;
    let mut m = [-lo[0], -lo[1], -lo[2], hi[0], hi[1], hi[2]];
    ranks.max(&mut m)?;
    Ok((count[0] as usize, [-m[0], -m[1], -m[2]], [m[3], m[4], m[5]]))
}

/// The `m`-th smallest (from 0) of the union of every rank's `values`, which lie in
/// `lo..=hi`: the bin of a [`BINS`]-bin histogram (summed over the ranks) that holds it is
/// kept and binned again over its own bounds, until its candidates are few enough to gather
/// or all equal. The bin of `x` is monotone in `x`, so the bins are ordered and the count
/// below a bin is the rank of its first value.
fn select(ranks: &Ranks, mut values: Vec<f64>, mut m: usize, lo: f64, hi: f64) -> SphResult<f64> {
    let (mut lo, mut hi) = (lo, hi);
    let mut count = usize::MAX;
    loop {
        if lo == hi {
            return Ok(lo);
        }
        if count <= GATHERED {
            let mut all: Vec<f64> = ranks
                .all_gather(&to_bytes(&values))?
                .iter()
                .flat_map(|b| from_bytes(b).collect::<Vec<_>>())
                .collect();
            all.sort_unstable_by(f64::total_cmp);
            return Ok(all.get(m).copied().unwrap_or(hi));
        }
        let scale = BINS as f64 / (hi - lo);
        let bin = |x: f64| (((x - lo) * scale) as usize).min(BINS - 1);
        let mut histogram = vec![0.0; BINS];
        for &x in &values {
            histogram[bin(x)] += 1.0;
        }
        ranks.sum(&mut histogram)?;
        let mut below = 0usize;
        let mut chosen = BINS - 1;
        for (b, &c) in histogram.iter().enumerate() {
            if below + c as usize > m {
                chosen = b;
                break;
            }
            below += c as usize;
        }
        m -= below;
        count = histogram[chosen] as usize;
        values.retain(|&x| bin(x) == chosen);
        let (l, h) = values
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| {
                (l.min(x), h.max(x))
            });
        let mut e = [-l, h];
        ranks.max(&mut e)?;
        (lo, hi) = (-e[0], e[1]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::SplitMix64;

    fn cloud(n: usize, count: usize, extent: [f64; 3], seed: u64) -> Vec<[f64; 3]> {
        let mut rng = SplitMix64::new(seed);
        (0..count)
            .map(|_| {
                let mut p = [0.0; 3];
                for k in 0..n {
                    p[k] = rng.uniform() * extent[k];
                }
                p
            })
            .collect()
    }

    fn counts(p: &Partition, points: &[[f64; 3]]) -> Vec<usize> {
        let mut c = vec![0; p.ranks];
        for x in points {
            c[p.owner(*x)] += 1;
        }
        c
    }

    /// A rank's part is exactly the set of points `owner` gives it: each of a cloud's points
    /// (and the cuts' own coordinates, which lie in the part above) falls in the box of its
    /// owner and of no other rank.
    #[test]
    fn each_part_is_the_box_of_its_owners_points() {
        let points = cloud(3, 4_001, [3.0, 1.0, 2.0], 11);
        for ranks in [1, 2, 3, 5, 8] {
            for how in [Partitioning::Bisection, Partitioning::Slabs(None)] {
                let p = Partition::new(&mut points.clone(), 3, ranks, how);
                let cuts = p.cuts.iter().map(|c| {
                    let mut x = [0.5; 3];
                    x[c.axis] = c.at;
                    x
                });
                for x in points.iter().copied().chain(cuts) {
                    let inside: Vec<usize> = (0..ranks)
                        .filter(|&r| {
                            let (lo, hi) = p.part(r);
                            (0..3).all(|k| lo[k] <= x[k] && x[k] < hi[k])
                        })
                        .collect();
                    assert_eq!(inside, [p.owner(x)], "{ranks} ranks, {how:?}, {x:?}");
                }
            }
        }
        let (lo, hi) = Partition::default().part(3);
        assert!(lo[0] > hi[0], "a rank outside the partition owns nothing");
    }

    #[test]
    fn bisection_balances_counts_for_any_rank_count() {
        for (n, extent) in [(2, [2.0, 1.0, 0.0]), (3, [1.0, 3.0, 2.0])] {
            let points = cloud(n, 10_007, extent, 7);
            for ranks in 1..=9 {
                let p = Partition::new(&mut points.clone(), n, ranks, Partitioning::Bisection);
                let c = counts(&p, &points);
                assert_eq!(c.iter().sum::<usize>(), points.len());
                // Each cut is exact to one point per level: at most ceil(log2 ranks) off.
                let ideal = points.len() as f64 / ranks as f64;
                let levels = (ranks as f64).log2().ceil() as usize + 1;
                for (r, &k) in c.iter().enumerate() {
                    assert!(
                        (k as f64 - ideal).abs() <= levels as f64 + 1.0,
                        "{n}D, {ranks} ranks: rank {r} holds {k}, ideal {ideal}"
                    );
                }
            }
        }
    }

    #[test]
    fn bisection_cuts_the_longest_extent_and_slabs_one_axis() {
        let points = cloud(3, 4000, [1.0, 4.0, 2.0], 3);
        let p = Partition::new(&mut points.clone(), 3, 4, Partitioning::Bisection);
        // The root across y (4 m), each half (2 m in y, 2 m in z, 1 m in x) across y again
        // or z: never x.
        assert_eq!(p.cuts[0].axis, 1);
        assert!(p.cuts.iter().all(|c| c.axis != 0), "{:?}", p.cuts);
        let s = Partition::new(&mut points.clone(), 3, 4, Partitioning::Slabs(Some(2)));
        assert!(s.cuts.iter().all(|c| c.axis == 2));
        let auto = Partition::new(&mut points.clone(), 3, 4, Partitioning::Slabs(None));
        assert!(auto.cuts.iter().all(|c| c.axis == 1));
        // Slabs: the owner grows with z.
        let mut last = 0;
        for k in 0..100 {
            let o = s.owner([0.5, 2.0, 2.0 * k as f64 / 100.0]);
            assert!(o >= last);
            last = o;
        }
        assert_eq!(last, 3);
    }

    /// Every rank's share of `points`: a strided subset (the worst case for the histograms:
    /// every rank's points span the whole box).
    fn distributed_cuts(
        points: &[[f64; 3]],
        n: usize,
        size: usize,
        how: Partitioning,
    ) -> Vec<Partition> {
        let points = points.to_vec();
        crate::distributed::ThreadRanks::run(size, move |comm| {
            let ranks = Ranks::new(comm);
            let mine: Vec<[f64; 3]> = points
                .iter()
                .skip(ranks.rank())
                .step_by(size)
                .copied()
                .collect();
            Partition::distributed(&ranks, &mine, n, how).expect("collectives")
        })
    }

    #[test]
    fn distributed_cuts_equal_those_of_the_gathered_points() {
        // A random cloud (distinct values: the refinement goes down to GATHERED candidates),
        // a lattice (planes of equal coordinates: the refinement ends on a single value),
        // few points (gathered at once) and none.
        let mut lattice = Vec::new();
        for k in 0..24 {
            for j in 0..20 {
                for i in 0..30 {
                    lattice.push([i as f64 * 0.1, j as f64 * 0.1, k as f64 * 0.1]);
                }
            }
        }
        let clouds = [
            (3, cloud(3, 60_000, [1.0, 3.0, 2.0], 11)),
            (2, cloud(2, 50_000, [2.0, 1.0, 0.0], 5)),
            (3, lattice),
            (2, cloud(2, 7, [1.0, 1.0, 0.0], 2)),
            (3, Vec::new()),
        ];
        for (n, points) in &clouds {
            for size in [2, 3, 5] {
                for how in [Partitioning::Bisection, Partitioning::Slabs(None)] {
                    let want = Partition::new(&mut points.clone(), *n, size, how);
                    for got in distributed_cuts(points, *n, size, how) {
                        assert_eq!(
                            got,
                            want,
                            "{n}D, {} points, {size} ranks, {how:?}",
                            points.len()
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn more_ranks_than_points_leaves_ranks_empty_without_failing() {
        let points = cloud(2, 3, [1.0, 1.0, 0.0], 1);
        let p = Partition::new(&mut points.clone(), 2, 8, Partitioning::Bisection);
        let c = counts(&p, &points);
        assert_eq!(c.iter().sum::<usize>(), 3);
        assert!(c.iter().filter(|&&k| k == 0).count() >= 5);
        let none = Partition::new(&mut [], 3, 4, Partitioning::Bisection);
        assert!((0..4).contains(&none.owner([0.3, 0.2, 0.1])));
    }
}
