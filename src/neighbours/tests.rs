use super::build::half_window;
use super::*;
use crate::dim::{D2, D3};
use crate::testing::SplitMix64;
use glam::{DVec2, DVec3};

fn brute<D: Dim>(points: &[D::Vector], domain: &Domain<D>, r: f64) -> Vec<Vec<usize>> {
    (0..points.len())
        .map(|i| {
            (0..points.len())
                .filter(|&j| j != i && domain.separation(points[i], points[j]).length() < r)
                .collect()
        })
        .collect()
}

fn check<D: Dim>(points: &[D::Vector], domain: &Domain<D>, r: f64) -> usize {
    let ids: Vec<u64> = (0..points.len() as u64).collect();
    let mut list = NeighbourList::<D>::default();
    list.rebuild(points, &ids, domain, r);
    let expect = brute(points, domain, r);
    let mut pairs = 0;
    for (k, want) in expect.iter().enumerate() {
        let i = list.dense[k] as usize;
        assert_eq!(list.ids[i], k as u64);
        let mut got: Vec<usize> = list
            .of(i)
            .iter()
            .map(|&j| list.ids[j as usize] as usize)
            .collect();
        // The list is in stencil order; compare as sets.
        got.sort_unstable();
        assert_eq!(&got, want, "neighbours of particle {k}");
        pairs += got.len();
    }
    pairs
}

#[test]
fn matches_brute_force_in_a_periodic_box_2d() {
    let mut rng = SplitMix64::new(7);
    let pts: Vec<DVec2> = (0..600)
        .map(|_| DVec2::new(rng.uniform(), 2.0 * rng.uniform()))
        .collect();
    let domain = Domain::<D2>::periodic(DVec2::ZERO, DVec2::new(1.0, 2.0));
    // Enough pairs that wrap-around is exercised.
    assert!(check(&pts, &domain, 0.11) > 6000);
    // Small boxes: 2 and 3 cells per axis, where stencil cells repeat.
    check(&pts, &domain, 0.45);
    check(&pts, &domain, 0.3);
}

#[test]
fn matches_brute_force_periodic_and_open_3d() {
    let mut rng = SplitMix64::new(11);
    let pts: Vec<DVec3> = (0..500)
        .map(|_| DVec3::new(rng.uniform(), rng.uniform(), rng.uniform()))
        .collect();
    let periodic = Domain::<D3>::periodic(DVec3::ZERO, DVec3::ONE);
    assert!(check(&pts, &periodic, 0.15) > 3000);
    let mut mixed = Domain::<D3>::bounded(DVec3::ZERO, DVec3::ONE);
    mixed.periodic = [true, false, true];
    check(&pts, &mixed, 0.2);
    check(&pts, &Domain::<D3>::unbounded(), 0.2);
}

/// A half list is the full list with each pair kept once, from the particle whose partner
/// lies less than half the cell order ahead: the same neighbours in the same order, for
/// exact stencils, repeated stencil cells (2 and 3 cells per periodic axis), open and mixed
/// domains, and even and odd particle counts.
#[test]
fn half_lists_are_full_lists_with_each_pair_once() {
    fn check_half<D: Dim>(pts: &[D::Vector], domain: &Domain<D>, r: f64) {
        let ids: Vec<u64> = (0..pts.len() as u64).collect();
        let (mut full, mut half) = (NeighbourList::<D>::default(), NeighbourList::<D>::default());
        full.rebuild(pts, &ids, domain, r);
        half.rebuild_half(pts, &ids, domain, r);
        assert!(half.is_half() && !full.is_half());
        assert_eq!(full.ids, half.ids);
        let n = full.len();
        let mut reach = 0;
        for i in 0..n {
            let want: Vec<u32> = full
                .of(i)
                .iter()
                .copied()
                .filter(|&j| (j as usize + n - i) % n <= half_window(i, n))
                .collect();
            assert_eq!(half.of(i), &want[..], "particle {i} of {n}");
            for &j in &want {
                reach = reach.max((j as usize + n - i) % n);
            }
        }
        assert_eq!(2 * half.pair_count(), full.pair_count());
        assert_eq!(half.reach, reach);
        assert!(half.candidates < full.candidates);
    }
    let mut rng = SplitMix64::new(3);
    for count in [600, 601] {
        let pts: Vec<DVec2> = (0..count)
            .map(|_| DVec2::new(rng.uniform(), 2.0 * rng.uniform()))
            .collect();
        let domain = Domain::<D2>::periodic(DVec2::ZERO, DVec2::new(1.0, 2.0));
        for r in [0.11, 0.45, 0.3] {
            check_half::<D2>(&pts, &domain, r);
        }
        check_half::<D2>(&pts, &Domain::<D2>::unbounded(), 0.1);
    }
    let pts: Vec<DVec3> = (0..500)
        .map(|_| DVec3::new(rng.uniform(), rng.uniform(), rng.uniform()))
        .collect();
    check_half::<D3>(&pts, &Domain::<D3>::periodic(DVec3::ZERO, DVec3::ONE), 0.15);
    let mut mixed = Domain::<D3>::bounded(DVec3::ZERO, DVec3::ONE);
    mixed.periodic = [true, false, true];
    check_half::<D3>(&pts, &mixed, 0.2);
}

/// Each pair once, scattered to both particles, gives the full list's kernel sums to
/// round-off, and the same bits on 1 and 3 threads and on either vector unit; a full list
/// is refused.
#[test]
fn half_list_scatter_gives_the_full_sums_for_any_thread_count() {
    use crate::kernel::{Kernel, KernelEval, WendlandC2};
    use crate::systems::density::half_kernel_sums;
    let (nx, dx) = (150, 1.0 / 150.0);
    let mut pts = crate::testing::lattice::<D2>([nx, nx, 1], dx);
    crate::testing::perturb(&mut pts, 0.2 * dx, 9);
    let ids: Vec<u64> = (0..pts.len() as u64).collect();
    let domain = Domain::<D2>::periodic(DVec2::ZERO, DVec2::ONE);
    let h = 1.3 * dx;
    let r = h * WendlandC2::SUPPORT;
    let kern = KernelEval::<D2, WendlandC2>::new(h);
    let mut full = NeighbourList::<D2>::default();
    full.rebuild(&pts, &ids, &domain, r);
    let mut half = NeighbourList::<D2>::default();
    half.rebuild_half(&pts, &ids, &domain, r);
    assert!(half.scatter_chunks() >= 4, "{}", half.scatter_chunks());
    let want: Vec<f64> = (0..full.len())
        .map(|i| {
            let mut s = kern.w0();
            full.for_each_neighbour(i, |_, rij| s += kern.w(rij.length()));
            s
        })
        .collect();
    let run = |threads: usize, portable: bool| {
        crate::testing::on_threads(threads, portable, || {
            let mut out = Vec::new();
            half_kernel_sums::<D2, WendlandC2>(&half, h, &mut out);
            out
        })
    };
    let one = run(1, false);
    for (a, b) in one.iter().zip(&want) {
        assert!((a - b).abs() <= 1e-14 * b, "{a} vs {b}");
    }
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&one), bits(&run(3, false)));
    assert_eq!(bits(&one), bits(&run(2, true)));
    let refused =
        std::panic::catch_unwind(|| half_kernel_sums::<D2, WendlandC2>(&full, h, &mut Vec::new()));
    assert!(refused.is_err());
}

/// The candidate scan on the AVX2 lanes and on the portable ones finds the same lists in
/// the same order (and the coincident pair), in 2D and 3D.
#[test]
fn the_scan_is_the_same_on_every_vector_unit() {
    fn lists<D: Dim>(
        pts: &[D::Vector],
        domain: &Domain<D>,
        r: f64,
        portable: bool,
    ) -> (Vec<Vec<u32>>, Option<(usize, usize)>) {
        let ids: Vec<u64> = (0..pts.len() as u64).collect();
        let mut list = NeighbourList::<D>::default();
        crate::simd::with_path(portable, || {
            assert_eq!(
                crate::simd::avx2(),
                !portable && crate::simd::avx2_available()
            );
            list.rebuild(pts, &ids, domain, r);
        });
        (
            (0..list.len()).map(|i| list.of(i).to_vec()).collect(),
            list.coincident,
        )
    }
    let mut rng = SplitMix64::new(5);
    let mut p2: Vec<DVec2> = (0..3000)
        .map(|_| DVec2::new(rng.uniform(), rng.uniform()))
        .collect();
    p2.push(p2[17]);
    let d2 = Domain::<D2>::periodic(DVec2::ZERO, DVec2::ONE);
    let (a, ca) = lists::<D2>(&p2, &d2, 0.03, true);
    assert_eq!((a, ca), lists::<D2>(&p2, &d2, 0.03, false));
    assert!(ca.is_some());
    let p3: Vec<DVec3> = (0..3000)
        .map(|_| DVec3::new(rng.uniform(), rng.uniform(), rng.uniform()))
        .collect();
    let d3 = Domain::<D3>::periodic(DVec3::ZERO, DVec3::ONE);
    assert_eq!(
        lists::<D3>(&p3, &d3, 0.1, true),
        lists::<D3>(&p3, &d3, 0.1, false)
    );
}

/// The pair loops' separations: the interior fast path (no minimum image) gives exactly
/// the minimum-image separation, for particles near the periodic faces and away from them.
#[test]
fn for_each_neighbour_gives_minimum_image_separations() {
    let mut rng = SplitMix64::new(5);
    let pts: Vec<DVec2> = (0..800)
        .map(|_| DVec2::new(rng.uniform(), rng.uniform()))
        .collect();
    let ids: Vec<u64> = (0..800).collect();
    let domain = Domain::<D2>::periodic(DVec2::ZERO, DVec2::ONE);
    let mut list = NeighbourList::<D2>::default();
    list.rebuild(&pts, &ids, &domain, 0.08);
    let (mut interior, mut pairs) = (0, 0);
    for i in 0..list.len() {
        interior += list.interior[i] as usize;
        let mut seen = Vec::new();
        list.for_each_neighbour(i, |j, rij| {
            assert_eq!(rij, domain.separation(list.positions[i], list.positions[j]));
            seen.push(j as u32);
            pairs += 1;
        });
        assert_eq!(seen, list.of(i));
    }
    assert!(
        interior > 400 && interior < 800,
        "{interior} interior particles"
    );
    assert_eq!(pairs, list.pair_count());
}

/// The two-at-a-time loop visits the same neighbours in the same order with the same
/// separations and squared distances, bit for bit, near the periodic faces and away.
#[test]
fn neighbour_pairs_match_the_one_at_a_time_loop() {
    let mut rng = SplitMix64::new(9);
    for _ in 0..2 {
        let pts: Vec<DVec3> = (0..700)
            .map(|_| DVec3::new(rng.uniform(), rng.uniform(), rng.uniform()))
            .collect();
        let ids: Vec<u64> = (0..700).collect();
        let domain = Domain::<D3>::periodic(DVec3::ZERO, DVec3::ONE);
        let mut list = NeighbourList::<D3>::default();
        list.rebuild(&pts, &ids, &domain, 0.17);
        let (mut odd, mut even) = (0, 0);
        for i in 0..list.len() {
            let mut one = Vec::new();
            list.for_each_neighbour(i, |j, r| one.push((j, r, r.length_squared())));
            let mut two = Vec::new();
            list.for_each_neighbour_pair(
                i,
                &mut two,
                |v, j, r, r2| {
                    v.push((j[0], r[0], r2[0]));
                    v.push((j[1], r[1], r2[1]));
                },
                |v, j, r, r2| v.push((j, r, r2)),
            );
            let bits = |v: &[(usize, DVec3, f64)]| -> Vec<(usize, [u64; 4])> {
                v.iter()
                    .map(|(j, r, r2)| (*j, [r.x, r.y, r.z, *r2].map(f64::to_bits)))
                    .collect()
            };
            assert_eq!(bits(&one), bits(&two), "neighbours of {i}");
            if one.len() % 2 == 1 {
                odd += 1
            } else {
                even += 1
            }
        }
        assert!(odd > 50 && even > 50, "{odd} odd and {even} even counts");
    }
}

/// An `nx x nx` lattice in the periodic unit box, perturbed by `amplitude * dx`: points,
/// ids, domain and spacing.
fn perturbed_box(nx: usize, amplitude: f64, seed: u64) -> (Vec<DVec2>, Vec<u64>, Domain<D2>, f64) {
    let dx = 1.0 / nx as f64;
    let mut pts = crate::testing::lattice::<D2>([nx, nx, 1], dx);
    crate::testing::perturb(&mut pts, amplitude * dx, seed);
    let ids = (0..pts.len() as u64).collect();
    (
        pts,
        ids,
        Domain::<D2>::periodic(DVec2::ZERO, DVec2::ONE),
        dx,
    )
}

/// Verlet's criterion (Verlet 1967): a list built with `R + s` is kept while every
/// particle moved less than `s / 2` since the build, and then holds every pair now closer
/// than `R`; one particle beyond `s / 2`, or no anchor kept, means a rebuild.
#[test]
fn refresh_keeps_the_list_while_every_particle_moved_less_than_half_the_skin() {
    let (pts, ids, domain, dx) = perturbed_box(24, 0.2, 11);
    let (support, skin) = (2.6 * dx, 0.3 * dx);
    let mut list = NeighbourList::<D2>::default();
    list.rebuild(&pts, &ids, &domain, support + skin);
    assert!(
        !list.refresh(&pts, &ids, &domain, support + skin, support),
        "no anchor kept: rebuild"
    );
    list.keep_anchor(true);
    let mut rng = SplitMix64::new(12);
    let moved: Vec<DVec2> = pts
        .iter()
        .map(|&p| {
            let a = std::f64::consts::TAU * rng.uniform();
            p + 0.49 * skin * DVec2::new(a.cos(), a.sin())
        })
        .collect();
    assert!(list.refresh(&moved, &ids, &domain, support + skin, support));
    for (k, &p) in moved.iter().enumerate() {
        assert_eq!(list.positions[list.dense[k] as usize], p, "positions now");
    }
    let want = brute(&moved, &domain, support);
    for (k, want) in want.iter().enumerate() {
        let got: std::collections::HashSet<usize> = list
            .of(list.dense[k] as usize)
            .iter()
            .map(|&j| list.ids[j as usize] as usize)
            .collect();
        assert!(
            want.iter().all(|j| got.contains(j)),
            "pairs within R of {k}"
        );
    }
    // Checked against the build's positions, not the refreshed ones: the same moves
    // again add up to more than s / 2 for some particle.
    let twice: Vec<DVec2> = moved.iter().zip(&pts).map(|(&m, &p)| m + (m - p)).collect();
    assert!(!list.refresh(&twice, &ids, &domain, support + skin, support));
    let mut one = pts.clone();
    one[7] += DVec2::new(0.51 * skin, 0.0);
    assert!(!list.refresh(&one, &ids, &domain, support + skin, support));
    let mut swapped = ids.clone();
    swapped.swap(3, 4);
    assert!(!list.refresh(&pts, &swapped, &domain, support + skin, support));
}

/// The list's capacity follows its pairs: the scan's room stays within a sixteenth of the
/// stored pairs plus 1024 entries per block, also after a build with fewer pairs.
#[test]
fn list_memory_follows_the_pairs() {
    let (pts, ids, domain, dx) = perturbed_box(64, 0.1, 13);
    let blocks = pts.len().div_ceil(BLOCK);
    let mut list = NeighbourList::<D2>::default();
    let mut last = usize::MAX;
    for r in [4.0 * dx, 2.6 * dx, 1.5 * dx] {
        list.rebuild(&pts, &ids, &domain, r);
        let m = list.memory();
        let pairs = 4 * list.pair_count();
        assert!(m.pairs >= pairs + 4 * pts.len(), "pairs and offsets");
        assert!(
            m.room <= pairs / 16 + 4 * 1024 * blocks,
            "room {} for {pairs} B of pairs",
            m.room
        );
        assert!(m.particles >= (2 * 16 + 8) * pts.len());
        assert!(m.total() < last, "fewer pairs, less memory");
        last = m.total();
    }
}

/// A list of part of a system, framed by the whole (a rank's part and halo), stores only
/// the cells around its points, also when the part lies across a periodic face (the
/// window wraps), and gives every point the neighbours, in the same order, that the
/// whole system's list gives it.
#[test]
fn a_part_framed_by_the_whole_stores_its_window_and_keeps_the_order() {
    fn case<D: Dim>(domain: Domain<D>, r: f64, part: impl Fn(D::Vector) -> bool) {
        let mut rng = SplitMix64::new(11);
        let points: Vec<D::Vector> = (0..6000)
            .map(|_| {
                let a: Vec<f64> = (0..D::N)
                    .map(|k| domain.lower.get(k) + rng.uniform() * domain.length(k))
                    .collect();
                D::Vector::from_slice(&a)
            })
            .collect();
        let ids: Vec<u64> = (0..points.len() as u64).collect();
        let mut whole = NeighbourList::<D>::default();
        whole.rebuild(&points, &ids, &domain, r);
        let (mut mine, mut my_ids) = (Vec::new(), Vec::new());
        for (&p, &id) in points.iter().zip(&ids) {
            if part(p) {
                mine.push(p);
                my_ids.push(id);
            }
        }
        let mut list = NeighbourList::<D> {
            frame: Some(GridFrame::of::<D>(&points)),
            ..Default::default()
        };
        list.rebuild(&mine, &my_ids, &domain, r);
        assert!(
            2 * list.cells() < whole.cells(),
            "{} cells of {}",
            list.cells(),
            whole.cells()
        );
        let by_id = |l: &NeighbourList<D>, d: usize| -> Vec<u64> {
            l.of(d).iter().map(|&j| l.ids[j as usize]).collect()
        };
        let mut interior = 0;
        for d in 0..list.len() {
            let id = list.ids[d];
            let w = whole.dense[id as usize] as usize;
            let (got, want) = (by_id(&list, d), by_id(&whole, w));
            // A point within `r` of the part's edge misses the neighbours beyond it.
            if want.iter().all(|j| part(points[*j as usize])) {
                assert_eq!(got, want, "point {id}");
                interior += 1;
            }
        }
        assert!(interior > list.len() / 2, "{interior} of {}", list.len());
    }
    let periodic = Domain::<D2>::periodic(DVec2::ZERO, DVec2::ONE);
    // A band across the periodic face x = 0 = 1.
    case::<D2>(periodic.clone(), 0.03, |p| p.x < 0.15 || p.x > 0.85);
    case::<D2>(periodic, 0.03, |p| p.y > 0.3 && p.y < 0.6);
    let open = Domain::<D3>::bounded(DVec3::ZERO, DVec3::ONE);
    case::<D3>(open, 0.1, |p| p.z < 0.3 && p.x > 0.5);
    let mixed = Domain::<D3> {
        periodic: [true, false, true],
        ..Domain::bounded(DVec3::ZERO, DVec3::ONE)
    };
    case::<D3>(mixed, 0.1, |p| p.x > 0.7 || p.x < 0.1);
}

#[test]
fn sparse_cloud_gets_a_bounded_grid() {
    // Two clusters far apart: the cell count must not explode.
    let mut pts: Vec<DVec2> = (0..50).map(|k| DVec2::new(k as f64 * 0.01, 0.0)).collect();
    pts.push(DVec2::new(1e9, 1e9));
    let n = check(&pts, &Domain::<D2>::unbounded(), 0.025);
    assert_eq!(
        n,
        2 * 49 + 2 * 48,
        "ordered pairs at distance 0.01 and 0.02"
    );
}

/// Everything a build writes, for comparing two builds.
fn build_state<D: Dim>(l: &NeighbourList<D>) -> impl PartialEq + std::fmt::Debug + use<D> {
    let pairs: Vec<u32> = (0..l.len()).flat_map(|i| l.of(i).to_vec()).collect();
    (
        (
            l.positions.clone(),
            l.ids.clone(),
            l.dense.clone(),
            l.order.clone(),
        ),
        (
            l.interior.clone(),
            l.wall.clone(),
            l.walls,
            l.cell_start.clone(),
        ),
        (
            l.offsets.clone(),
            pairs,
            l.coincident,
            l.candidates,
            l.reach,
        ),
        l.coords.clone(),
    )
}

#[test]
fn the_build_is_the_same_for_any_thread_count() {
    // Enough points for several runs of the parallel counting sort (`SORT_RUN`), and a
    // list rebuilt from more points than it now gets, against fresh builds.
    fn check<D: Dim>(pts: &[D::Vector], wall: &[bool], domain: &Domain<D>, r: f64) {
        let ids: Vec<u64> = (0..pts.len() as u64).map(|k| k * 7 % 1_000_003).collect();
        let build = |threads: usize, reuse: bool| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut l = NeighbourList::<D>::default();
            l.set_half(true);
            pool.install(|| {
                if reuse {
                    let more: Vec<D::Vector> = pts.iter().chain(pts).copied().collect();
                    let more_ids: Vec<u64> = (0..more.len() as u64).collect();
                    l.rebuild(&more, &more_ids, domain, r);
                }
                l.rebuild_with_walls(pts, &ids, wall, domain, r)
            });
            build_state(&l)
        };
        let one = build(1, false);
        for threads in [2, 3, 5] {
            assert_eq!(build(threads, false), one, "{threads} threads");
            assert_eq!(build(threads, true), one, "{threads} threads, reused list");
        }
        assert_eq!(build(1, true), one, "1 thread, reused list");
    }
    let mut rng = SplitMix64::new(11);
    let n2 = 4 * SORT_RUN + 123;
    let pts: Vec<DVec2> = (0..n2)
        .map(|_| DVec2::new(rng.uniform(), rng.uniform()))
        .collect();
    let domain = Domain::<D2>::periodic(DVec2::ZERO, DVec2::ONE);
    check::<D2>(&pts, &[], &domain, 0.012);
    let n3 = 3 * SORT_RUN + 45;
    let pts: Vec<DVec3> = (0..n3)
        .map(|_| DVec3::new(rng.uniform(), rng.uniform(), 0.5 * rng.uniform()))
        .collect();
    let wall: Vec<bool> = pts.iter().map(|p| p.z < 0.05).collect();
    let mut domain = Domain::<D3>::periodic(DVec3::ZERO, DVec3::ONE);
    domain.periodic = [true, false, false];
    check::<D3>(&pts, &wall, &domain, 0.04);
}

#[test]
fn order_is_deterministic_and_cell_sorted() {
    let mut rng = SplitMix64::new(3);
    let pts: Vec<DVec2> = (0..2000)
        .map(|_| DVec2::new(rng.uniform(), rng.uniform()))
        .collect();
    let ids: Vec<u64> = (0..2000).collect();
    let domain = Domain::<D2>::periodic(DVec2::ZERO, DVec2::ONE);
    let mut a = NeighbourList::<D2>::default();
    a.rebuild(&pts, &ids, &domain, 0.05);
    let single = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let mut b = NeighbourList::<D2>::default();
    single.install(|| b.rebuild(&pts, &ids, &domain, 0.05));
    let all = |l: &NeighbourList<D2>| -> Vec<u32> {
        (0..l.len()).flat_map(|i| l.of(i).to_vec()).collect()
    };
    assert_eq!(all(&a), all(&b));
    assert_eq!(a.offsets, b.offsets);
    assert_eq!(a.dense, b.dense);
    // The same particles stored in another order give the same cell-ordered arrays.
    let rev_pts: Vec<DVec2> = pts.iter().rev().cloned().collect();
    let rev_ids: Vec<u64> = ids.iter().rev().cloned().collect();
    let mut c = NeighbourList::<D2>::default();
    c.rebuild(&rev_pts, &rev_ids, &domain, 0.05);
    assert_eq!(a.ids, c.ids);
    assert_eq!(a.positions, c.positions);
    assert_eq!(all(&a), all(&c));
}
