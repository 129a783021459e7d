use crate::simd::Lanes;

/// For each 4-bit mask, its set bits' positions in increasing order, then the unset ones:
/// the lane order of a left-packing store.
pub(super) const LEFT_PACK: [[u8; 4]; 16] = {
    let mut t = [[0u8; 4]; 16];
    let mut m = 0;
    while m < 16 {
        let mut at = 0;
        let mut k = 0;
        while k < 4 {
            if m >> k & 1 == 1 {
                t[m][at] = k as u8;
                at += 1;
            }
            k += 1;
        }
        k = 0;
        while k < 4 {
            if m >> k & 1 == 0 {
                t[m][at] = k as u8;
                at += 1;
            }
            k += 1;
        }
        m += 1;
    }
    t
};

/// The candidates `s..e` (dense indices) within `sqrt(r2)` of `qi`, written to the front of
/// `out` in order, four at a time in lanes over the axis arrays `coords`; returns their number
/// and whether one of them may coincide with `qi` (a squared distance below the smallest
/// normal `f64`: the caller looks for an exact zero).
///
/// Branch-free: every candidate is written and the count advances only for those inside
/// (about a third in 2D: a branch on it would be mispredicted often). Each squared distance
/// is `length_squared`'s, the same operations in the same order, so the list is the one the
/// one-at-a-time test gives.
#[inline(always)]
pub(super) fn scan<L: Lanes>(
    qi: [f64; 3],
    dims: usize,
    coords: &[Vec<f64>; 3],
    (s, e): (usize, usize),
    r2: f64,
    out: &mut [u32],
) -> (usize, bool) {
    let out = &mut out[..e - s];
    let (mut cnt, mut maybe_same) = (0, 0u32);
    let (bound, tiny) = (L::splat(r2), L::splat(f64::MIN_POSITIVE));
    let q = qi.map(L::splat);
    let mut j = s;
    while j + 4 <= e {
        let d = q[0] - L::load(&coords[0][j..]);
        let mut d2 = d * d;
        for k in 1..dims {
            let d = q[k] - L::load(&coords[k][j..]);
            d2 = d2 + d * d;
        }
        let inside = d2.lt_mask(bound) as usize;
        maybe_same |= d2.lt_mask(tiny);
        // Left-packed: the inside lanes' indices first, in order, written as one 4-wide
        // store (`cnt <= j - s`, so the four slots lie within `out`); the count advances
        // by the number inside.
        let lanes = LEFT_PACK[inside];
        let base = j as u32;
        out[cnt..cnt + 4].copy_from_slice(&[0, 1, 2, 3].map(|k| base + lanes[k] as u32));
        cnt += inside.count_ones() as usize;
        j += 4;
    }
    while j < e {
        let d = qi[0] - coords[0][j];
        let mut d2 = d * d;
        for k in 1..dims {
            let d = qi[k] - coords[k][j];
            d2 += d * d;
        }
        out[cnt] = j as u32;
        cnt += (d2 < r2) as usize;
        maybe_same |= (d2 < f64::MIN_POSITIVE) as u32;
        j += 1;
    }
    (cnt, maybe_same != 0)
}
