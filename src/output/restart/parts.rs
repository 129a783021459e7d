//! The files of one step of a distributed run's snapshot: finding them, checking that they
//! are one run's complete set, and reading them whole or a rank's share.

use super::{Snapshot, read_rows_from, read_snapshot, row_group_count};
use crate::error::{SphError, SphResult};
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
/// [`Share::WHOLE`](crate::scene::Share::WHOLE), [`read_snapshot_parts`].
///
/// [`OutputConfig::row_group_rows`]: crate::output::OutputConfig::row_group_rows
pub fn read_snapshot_share(path: &Path, share: crate::scene::Share) -> SphResult<Snapshot> {
    if share.ranks < 2 {
        return read_snapshot_parts(path);
    }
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
        snapshots.push(read_rows_from(file, p, Some(own))?);
    }
    if parts.len() > 1 || rank_of(&parts[0]).is_some() {
        check_parts(&parts, &snapshots)?;
    }
    join(path, &parts, snapshots)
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
