//! The order of a snapshot's rows: along a Z-order (Morton) curve through space, so that each
//! row group covers a compact box (ecsph's own choice). A reader that filters on `x`, `y`,
//! `z` (a restart on several ranks, a polars or DuckDB query) then skips the row groups
//! whose statistics lie outside its box; in the neighbour list's cell order a row group
//! would be a thin slab spanning the whole width of the part.

use arrow_array::{Array, Float64Array, RecordBatch, UInt32Array};

/// Bits per axis of the curve's key (3 x 21 = 63 bits).
const BITS: u32 = 21;

/// `batch` with its rows in Z order of the `x`, `y`, `z` columns (those present), ties
/// (rows in one key cell) in their given order; `batch` itself when it has no position
/// column. Null and non-finite coordinates sort as the box's lowest.
pub(crate) fn z_ordered(batch: RecordBatch) -> Result<RecordBatch, arrow_schema::ArrowError> {
    let axes: Vec<&Float64Array> = ["x", "y", "z"]
        .iter()
        .filter_map(|n| batch.column_by_name(n))
        .filter_map(|c| c.as_any().downcast_ref::<Float64Array>())
        .collect();
    let n = batch.num_rows();
    if axes.is_empty() || n < 2 {
        return Ok(batch);
    }
    let value = |a: &Float64Array, row: usize| {
        let v = if a.is_valid(row) {
            a.value(row)
        } else {
            f64::NAN
        };
        v.is_finite().then_some(v)
    };
    let bounds: Vec<(f64, f64)> = axes
        .iter()
        .map(|a| {
            (0..n)
                .filter_map(|row| value(a, row))
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                    (lo.min(v), hi.max(v))
                })
        })
        .collect();
    let top = ((1u64 << BITS) - 1) as f64;
    let mut keyed: Vec<(u64, u32)> = (0..n)
        .map(|row| {
            let mut key = 0u64;
            for (k, (a, &(lo, hi))) in axes.iter().zip(&bounds).enumerate() {
                let q = match value(a, row) {
                    Some(v) if hi > lo => ((v - lo) / (hi - lo) * top).clamp(0.0, top) as u64,
                    _ => 0,
                };
                key |= spread(q) << k;
            }
            (key, row as u32)
        })
        .collect();
    keyed.sort_unstable();
    if keyed
        .iter()
        .enumerate()
        .all(|(i, &(_, row))| row as usize == i)
    {
        return Ok(batch);
    }
    let indices = UInt32Array::from_iter_values(keyed.into_iter().map(|(_, row)| row));
    arrow_select::take::take_record_batch(&batch, &indices)
}

/// The bits of `q` (the low [`BITS`]) spread three apart: bit `b` to bit `3 b`.
fn spread(q: u64) -> u64 {
    let mut x = q & ((1 << BITS) - 1);
    x = (x | (x << 32)) & 0x1f00000000ffff;
    x = (x | (x << 16)) & 0x1f0000ff0000ff;
    x = (x | (x << 8)) & 0x100f00f00f00f00f;
    x = (x | (x << 4)) & 0x10c30c30c30c30c3;
    (x | (x << 2)) & 0x1249249249249249
}

#[cfg(test)]
mod tests {
    use super::*;
    use arrow_array::UInt64Array;
    use arrow_schema::{DataType, Field, Schema};
    use std::sync::Arc;

    #[test]
    fn spread_puts_each_bit_three_apart() {
        for b in 0..BITS {
            assert_eq!(spread(1 << b), 1 << (3 * b), "bit {b}");
        }
        assert_eq!(spread(u64::MAX), 0x1249249249249249);
    }

    /// A 2D lattice in x-fastest order comes out in Z order: every aligned block of 4^k rows
    /// is a 2^k x 2^k square of the lattice, and the ids travel with their rows.
    #[test]
    fn a_lattice_comes_out_in_blocks() {
        let side = 16usize;
        let (x, y): (Vec<f64>, Vec<f64>) = (0..side * side)
            .map(|k| ((k % side) as f64, (k / side) as f64))
            .unzip();
        let id: Vec<u64> = (0..(side * side) as u64).collect();
        let schema = Schema::new(vec![
            Field::new("id", DataType::UInt64, false),
            Field::new("x", DataType::Float64, true),
            Field::new("y", DataType::Float64, true),
        ]);
        let batch = RecordBatch::try_new(
            Arc::new(schema),
            vec![
                Arc::new(UInt64Array::from(id)),
                Arc::new(Float64Array::from(x)),
                Arc::new(Float64Array::from(y)),
            ],
        )
        .unwrap();
        let z = z_ordered(batch).unwrap();
        let col = |n: &str| {
            z.column_by_name(n)
                .unwrap()
                .as_any()
                .downcast_ref::<Float64Array>()
                .unwrap()
                .values()
                .to_vec()
        };
        let (x, y) = (col("x"), col("y"));
        let id = z.column(0).as_any().downcast_ref::<UInt64Array>().unwrap();
        for row in 0..side * side {
            assert_eq!(
                id.value(row),
                (y[row] as usize * side + x[row] as usize) as u64
            );
        }
        for block in [4usize, 16, 64] {
            let width = (block as f64).sqrt();
            for chunk in x.chunks(block).zip(y.chunks(block)) {
                let span = |v: &[f64]| {
                    v.iter().cloned().fold(f64::MIN, f64::max)
                        - v.iter().cloned().fold(f64::MAX, f64::min)
                };
                assert_eq!((span(chunk.0), span(chunk.1)), (width - 1.0, width - 1.0));
            }
        }
    }
}
