//! The files of one step of a distributed run's snapshot: finding them, checking that they
//! are one run's complete set, and reading them whole or a rank's share.

use super::{Snapshot, read_rows_from, read_rows_kept, read_snapshot, row_group_count};
use crate::error::{SphError, SphResult};
use arrow_array::{Array, Float64Array, StringArray};
use arrow_schema::DataType;
use std::path::Path;

/// The files of one step of a distributed run's `particles/` table: `path` and its siblings
/// `step-<step>.r<rank>.parquet` of every rank, in rank order (just `path` for any other
/// name, or when it has none).
pub fn snapshot_parts(path: &Path) -> SphResult<Vec<std::path::PathBuf>> {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
    let Some(step) = name
        .strip_suffix(".parquet")
        .and_then(|n| n.rsplit_once(".r"))
        .filter(|(s, r)| s.starts_with("step-") && r.chars().all(|c| c.is_ascii_digit()))
        .map(|(s, _)| format!("{s}.r"))
    else {
        return Ok(vec![path.to_path_buf()]);
    };
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut parts: Vec<std::path::PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| SphError::io("listing", dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .and_then(|n| n.strip_prefix(&step))
                .and_then(|r| r.strip_suffix(".parquet"))
                .is_some_and(|r| !r.is_empty() && r.chars().all(|c| c.is_ascii_digit()))
        })
        .collect();
    parts.sort();
    if parts.is_empty() {
        parts.push(path.to_path_buf());
    }
    Ok(parts)
}

/// Reads one step of a run's `particles/` table as one snapshot: the file `path` and, for a
/// run split over ranks, the same step's files of every other rank (see [`snapshot_parts`]),
/// their rows joined in rank order, the metadata of the first.
///
/// The set must be whole and of one run: the files of ranks `0..ranks` (the `ranks` the first
/// file's metadata records, 1 when it records none), each at the same step and time; a missing
/// rank's file, one of a rank the run did not have, or one of another step or run is a
/// [`SphError::Restart`] naming the file.
pub fn read_snapshot_parts(path: &Path) -> SphResult<Snapshot> {
    let parts = snapshot_parts(path)?;
    if parts.len() == 1 && rank_of(&parts[0]).is_none() {
        return read_snapshot(&parts[0]);
    }
    let snapshots: Vec<Snapshot> = parts
        .iter()
        .map(|p| read_snapshot(p))
        .collect::<SphResult<_>>()?;
    check_parts(&parts, &snapshots)?;
    join(path, &parts, snapshots)
}

/// A rank's share of a snapshot for a run on `share.ranks` ranks: its
/// [`Share::range`](crate::scene::Share::range) of the row groups of the step's files
/// (numbered across the files in rank order; [`OutputConfig::row_group_rows`] rows each),
/// fluid and wall rows alike, so that no rank reads more than its share, whatever the number
/// of files; the decomposition's first exchange sends each particle to its owner. Every
/// file's footer is read and the set checked as by [`read_snapshot_parts`]. With
/// [`Share::WHOLE`](crate::scene::Share::WHOLE), [`read_snapshot_parts`]. A distributed
/// restart reads by region instead ([`read_snapshot_region`]); this is its fallback.
///
/// [`OutputConfig::row_group_rows`]: crate::output::OutputConfig::row_group_rows
pub fn read_snapshot_share(path: &Path, share: crate::scene::Share) -> SphResult<Snapshot> {
    if share.ranks < 2 {
        return read_snapshot_parts(path);
    }
    read_share(path, share, None)
}

/// The positions (m; `[x, y, z]`, 0 on an axis the table lacks) of the fluid rows of a rank's
/// share of a snapshot's row groups (as [`read_snapshot_share`] divides them), read from the
/// position and `kind` columns alone: what a distributed restart cuts space by before it
/// reads its part ([`read_snapshot_region`]).
pub fn read_snapshot_positions(
    path: &Path,
    share: crate::scene::Share,
) -> SphResult<Vec<[f64; 3]>> {
    let s = read_share(path, share, Some(&["x", "y", "z", "kind"]))?;
    let x = positions(&s.batch, path)?;
    let kind = s
        .batch
        .column_by_name("kind")
        .and_then(|c| c.as_any().downcast_ref::<StringArray>());
    Ok((0..s.batch.num_rows())
        .filter(|&row| !kind.is_some_and(|k| k.is_valid(row) && k.value(row) == "wall"))
        .map(x)
        .collect())
}

/// [`read_snapshot_share`] of the columns `columns` (`None`: all) on `share.ranks >= 1`.
fn read_share(
    path: &Path,
    share: crate::scene::Share,
    columns: Option<&[&str]>,
) -> SphResult<Snapshot> {
    let parts = snapshot_parts(path)?;
    let groups: Vec<usize> = parts
        .iter()
        .map(|p| row_group_count(p))
        .collect::<SphResult<_>>()?;
    let mine = share.range(groups.iter().sum());
    let mut first = 0;
    let mut snapshots = Vec::with_capacity(parts.len());
    for (p, &n) in parts.iter().zip(&groups) {
        let own: Vec<usize> = (0..n).filter(|g| mine.contains(&(first + g))).collect();
        first += n;
        // A file none of whose row groups is this rank's still has a footer to check.
        let file = std::fs::File::open(p).map_err(|e| SphError::io("opening", p, e))?;
        snapshots.push(read_rows_from(file, p, Some(own), columns)?);
    }
    if parts.len() > 1 || rank_of(&parts[0]).is_some() {
        check_parts(&parts, &snapshots)?;
    }
    join(path, &parts, snapshots)
}

/// One row group of a snapshot's files, as its file's footer describes it.
#[derive(Clone, Debug, PartialEq)]
pub struct RowGroup {
    /// The file's index in the order of [`snapshot_parts`].
    pub file: usize,
    /// The row group's index in its file.
    pub group: usize,
    /// Its rows.
    pub rows: usize,
    /// The box of its rows' positions (m), from the footer's statistics of the `x`, `y` and
    /// `z` columns: `[-inf, inf]` on an axis they do not bound (no statistics, or a NaN among
    /// the values), `[0, 0]` on an axis the table lacks (`z` in 2D).
    pub lower: [f64; 3],
    /// See [`lower`](Self::lower).
    pub upper: [f64; 3],
}

impl RowGroup {
    /// Whether the group's box meets the box `lower <= x < upper` (m).
    pub fn meets(&self, lower: &[f64; 3], upper: &[f64; 3]) -> bool {
        (0..3).all(|k| self.upper[k] >= lower[k] && self.lower[k] < upper[k])
    }
}

/// The row groups of every file of a snapshot's step (see [`snapshot_parts`]), from the
/// files' footers alone.
pub fn snapshot_row_groups(path: &Path) -> SphResult<Vec<RowGroup>> {
    let parts = snapshot_parts(path)?;
    let mut all = Vec::new();
    for (i, p) in parts.iter().enumerate() {
        all.extend(row_groups_of(i, p)?);
    }
    Ok(all)
}

fn row_groups_of(file: usize, path: &Path) -> SphResult<Vec<RowGroup>> {
    use parquet::file::statistics::Statistics;
    let reader = std::fs::File::open(path).map_err(|e| SphError::io("opening", path, e))?;
    super::guarded(path, || {
        let builder =
            parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(reader)
                .map_err(|e| SphError::parquet(path, e))?;
        let meta = builder.metadata();
        let schema = meta.file_metadata().schema_descr();
        let axis = ["x", "y", "z"].map(|name| {
            schema
                .columns()
                .iter()
                .position(|c| c.path().parts() == [name])
        });
        Ok(meta
            .row_groups()
            .iter()
            .enumerate()
            .map(|(group, rg)| {
                let (mut lower, mut upper) = ([0.0; 3], [0.0; 3]);
                for k in 0..3 {
                    let Some(c) = axis[k] else { continue };
                    let bounds = match rg.column(c).statistics() {
                        Some(Statistics::Double(s)) if s.nan_count_opt().unwrap_or(0) == 0 => {
                            s.min_opt().zip(s.max_opt()).map(|(a, b)| (*a, *b))
                        }
                        _ => None,
                    };
                    (lower[k], upper[k]) = bounds
                        .filter(|(a, b)| a <= b)
                        .unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
                }
                RowGroup {
                    file,
                    group,
                    rows: usize::try_from(rg.num_rows()).unwrap_or(0),
                    lower,
                    upper,
                }
            })
            .collect())
    })
}

/// What [`read_snapshot_region`] read.
#[derive(Debug, Clone)]
pub struct RegionRead {
    /// The rows in the region.
    pub snapshot: Snapshot,
    /// Rows of the row groups read (those whose box meets the region), decoded 8192 at a
    /// time, the rows outside the region dropped from each batch as it is decoded.
    pub rows_read: usize,
    /// Row groups read, of `groups` in the step's files.
    pub groups_read: usize,
    /// See [`groups_read`](Self::groups_read).
    pub groups: usize,
    /// Rows in the step's files, by their footers.
    pub rows: usize,
}

/// The rows of a snapshot (one step's files, [`snapshot_parts`]) in a part of space: only the
/// row groups whose box ([`RowGroup`], from the footers' `x`, `y`, `z` statistics) meets the
/// box `lower <= x < upper` (m) are read, and of their rows those at positions `owns` accepts
/// are kept (`owns` must accept no point outside the box). Rows are written in Z order of the
/// positions, so a row group covers a compact box and a region reads few beyond its own.
/// Every file's footer is read and the set checked as by [`read_snapshot_parts`].
///
/// ```
/// # use ecsph::prelude::*;
/// use ecsph::output::restart::read_snapshot_region;
/// # let dir = std::env::temp_dir().join(format!("ecsph-doc-region-{}", std::process::id()));
/// let scene = ecsph::validation::taylor_green::TaylorGreen { nx: 16, relax_iterations: 0, ..Default::default() };
/// let out = OutputConfig::new(&dir).row_group_rows(32);
/// let mut sim = scene.build(Some(out))?;
/// let files = sim.finish()?;
/// // The left half of the periodic unit square: 128 of the 256 particles, from 4 of the
/// // 8 row groups.
/// let (lower, upper) = ([f64::NEG_INFINITY; 3], [0.5, f64::INFINITY, f64::INFINITY]);
/// let read = read_snapshot_region(&files[0], lower, upper, |x| x[0] < 0.5)?;
/// assert_eq!(read.snapshot.batch.num_rows(), 128);
/// assert!(read.groups_read < read.groups, "{} of {} groups", read.groups_read, read.groups);
/// # std::fs::remove_dir_all(&dir).ok();
/// # Ok::<(), SphError>(())
/// ```
pub fn read_snapshot_region(
    path: &Path,
    lower: [f64; 3],
    upper: [f64; 3],
    owns: impl Fn([f64; 3]) -> bool,
) -> SphResult<RegionRead> {
    let parts = snapshot_parts(path)?;
    let (mut rows_read, mut groups_read, mut groups, mut rows) = (0, 0, 0, 0);
    let mut snapshots = Vec::with_capacity(parts.len());
    for (i, p) in parts.iter().enumerate() {
        let all = row_groups_of(i, p)?;
        groups += all.len();
        rows += all.iter().map(|g| g.rows).sum::<usize>();
        let own: Vec<usize> = all
            .iter()
            .filter(|g| g.meets(&lower, &upper))
            .map(|g| g.group)
            .collect();
        groups_read += own.len();
        // A file none of whose row groups meets the region still has a footer to check.
        let file = std::fs::File::open(p).map_err(|e| SphError::io("opening", p, e))?;
        // The rows outside the part are dropped batch by batch as they are decoded.
        let keep = |batch: &arrow_array::RecordBatch| {
            let x = positions(batch, p)?;
            Ok((0..batch.num_rows())
                .map(|row| Some(owns(x(row))))
                .collect())
        };
        let (s, decoded) = read_rows_kept(file, p, own, &keep)?;
        rows_read += decoded;
        snapshots.push(s);
    }
    if parts.len() > 1 || rank_of(&parts[0]).is_some() {
        check_parts(&parts, &snapshots)?;
    }
    Ok(RegionRead {
        snapshot: join(path, &parts, snapshots)?,
        rows_read,
        groups_read,
        groups,
        rows,
    })
}

/// The position of a row (m; NaN where a value is null, 0 on an axis the table lacks).
fn positions<'a>(
    batch: &'a arrow_array::RecordBatch,
    path: &Path,
) -> SphResult<impl Fn(usize) -> [f64; 3] + 'a> {
    let mut axes: [Option<&Float64Array>; 3] = [None; 3];
    for (k, name) in ["x", "y", "z"].iter().enumerate() {
        if let Some(c) = batch.column_by_name(name) {
            axes[k] = Some(c.as_any().downcast_ref::<Float64Array>().ok_or_else(|| {
                SphError::Restart {
                    path: path.display().to_string(),
                    reason: format!(
                        "column `{name}` has type {}, expected {}",
                        c.data_type(),
                        DataType::Float64
                    ),
                }
            })?);
        }
    }
    Ok(move |row: usize| {
        axes.map(|a| {
            a.map_or(0.0, |a| {
                if a.is_valid(row) {
                    a.value(row)
                } else {
                    f64::NAN
                }
            })
        })
    })
}

/// The parts' rows as one snapshot (their columns must agree).
fn join(
    path: &Path,
    parts: &[std::path::PathBuf],
    snapshots: Vec<Snapshot>,
) -> SphResult<Snapshot> {
    if snapshots.len() == 1 {
        return Ok(snapshots.into_iter().next().expect("one part"));
    }
    let schema = snapshots[0].batch.schema();
    for (s, p) in snapshots.iter().zip(parts) {
        if s.batch.schema().fields() != schema.fields() {
            return Err(SphError::Restart {
                path: p.display().to_string(),
                reason: format!("its columns differ from those of {}", parts[0].display()),
            });
        }
    }
    let batch = arrow_select::concat::concat_batches(&schema, snapshots.iter().map(|s| &s.batch))
        .map_err(|e| SphError::parquet(path, e))?;
    Ok(Snapshot {
        batch,
        metadata: snapshots.into_iter().next().expect("parts").metadata,
    })
}

/// The rank of a `step-<step>.r<rank>.parquet` file name.
fn rank_of(path: &Path) -> Option<usize> {
    path.file_name()?
        .to_str()?
        .strip_suffix(".parquet")?
        .rsplit_once(".r")
        .filter(|(s, _)| s.starts_with("step-"))?
        .1
        .parse()
        .ok()
}

/// The parts of one step are every rank's file of one run (see [`read_snapshot_parts`]).
fn check_parts(parts: &[std::path::PathBuf], snapshots: &[Snapshot]) -> SphResult<()> {
    let first = &snapshots[0].metadata;
    let ranks: usize = first.get("ranks").and_then(|r| r.parse().ok()).unwrap_or(1);
    let restart = |p: &Path, reason: String| SphError::Restart {
        path: p.display().to_string(),
        reason,
    };
    let mut seen = vec![false; ranks];
    for (p, s) in parts.iter().zip(snapshots) {
        let Some(r) = rank_of(p) else { continue };
        if r >= ranks {
            return Err(restart(
                p,
                format!(
                    "rank {r}'s file, but the run of {} had {ranks} ranks: the set mixes runs",
                    parts[0].display()
                ),
            ));
        }
        seen[r] = true;
        for key in ["step", "time", "ranks"] {
            if s.metadata.get(key) != first.get(key) {
                return Err(restart(
                    p,
                    format!(
                        "its {key} ({}) differs from that of {} ({}): the set mixes runs",
                        s.metadata.get(key).map_or("none", String::as_str),
                        parts[0].display(),
                        first.get(key).map_or("none", String::as_str),
                    ),
                ));
            }
        }
    }
    if let Some(missing) = seen.iter().position(|&s| !s) {
        let name = parts[0]
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.rsplit_once(".r"))
            .map_or(String::new(), |(step, _)| {
                format!("{step}.r{missing:04}.parquet")
            });
        let file = parts[0].with_file_name(name);
        return Err(restart(
            &file,
            format!(
                "the file of rank {missing} is missing: the run had {ranks} ranks, and a restart \
                 from fewer would lose their particles"
            ),
        ));
    }
    Ok(())
}
