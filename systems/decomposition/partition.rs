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
        let node = self.cuts.len();
        self.cuts.push(Cut {
            axis,
            at,
            ranks: r,
            mid: r.0 + low,
            below: None,
            above: None,
        });
        let b = self.split(&mut below, n, (r.0, r.0 + low), fixed);
        let a = self.split(&mut above, n, (r.0 + low, r.1), fixed);
        self.cuts[node].below = b;
        self.cuts[node].above = a;
        Some(node)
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
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in points {
        for k in 0..n {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (0..n)
        .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])).then(b.cmp(&a)))
        .filter(|_| !points.is_empty())
        .unwrap_or(0)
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
