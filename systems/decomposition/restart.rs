//! A restart read per rank: each rank reads the rows of a snapshot that lie in its part of
//! space, so that the first exchange moves only what the first drift carried across a cut.

use super::{DomainDecomposition, Partition};
use crate::error::SphResult;
use crate::output::restart::{
    Snapshot, read_snapshot_positions, read_snapshot_region, read_snapshot_share,
};
use crate::scene::Share;
use std::path::Path;

/// What a rank read of a snapshot at a restart (in [`Decomposition::restart`]).
///
/// [`Decomposition::restart`]: super::Decomposition::restart
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RestartRead {
    /// Rows of the positions pass: this rank's share of the row groups, position and `kind`
    /// columns only.
    pub positions_read: usize,
    /// Rows of the row groups whose box meets the rank's part, read whole.
    pub rows_read: usize,
    /// Rows kept: those in the part.
    pub rows_kept: usize,
    /// Row groups read, of `groups` in the snapshot.
    pub groups_read: usize,
    /// See [`groups_read`](Self::groups_read).
    pub groups: usize,
    /// Whether the row statistics failed to bound some rows (a position missing or NaN),
    /// so that the rank read its count share instead and the first exchange moved the rows.
    pub fell_back: bool,
}

/// Reads this rank's rows of the snapshot at `path` (one step's files of a run on any number
/// of ranks) for a run of dimension `n` decomposed by `config`. Collective.
///
/// 1. Each rank reads the fluid positions of its count share of the row groups (three or
///    four columns), and the ranks cut space as the first exchange would on the restored
///    positions ([`Partition::distributed`] of the same points: the same cuts; the first
///    exchange itself cuts after the first drift, and moves what the drift carried across).
/// 2. Each rank reads the row groups whose box, by the footers' `x`, `y`, `z` statistics,
///    meets its part, and keeps the rows in it, fluid and walls
///    ([`read_snapshot_region`]).
/// 3. The kept rows must add up to the snapshot's: a row whose position the statistics did
///    not bound (null, NaN) could otherwise be read by no rank. If they do not, every rank
///    reads its count share instead ([`read_snapshot_share`]) and the first exchange sends
///    each row to its owner.
///
/// A failure on any rank (a missing or damaged file) is every rank's.
pub fn read_own_part(
    config: &DomainDecomposition,
    n: usize,
    path: &Path,
) -> SphResult<(Snapshot, RestartRead)> {
    let ranks = &config.ranks;
    let (me, size) = (ranks.rank(), ranks.size());
    let share = Share::new(me, size);
    let x = read_snapshot_positions(path, share);
    ranks.end_step(x.as_ref().err())?;
    let x = x?;
    let positions_read = x.len();
    let partition = Partition::distributed(ranks, &x, n, config.partitioning)?;
    drop(x);
    let (lower, upper) = partition.part(me);
    let read = read_snapshot_region(path, lower, upper, |x| partition.owner(x) == me);
    ranks.end_step(read.as_ref().err())?;
    let read = read?;
    let mut kept = [read.snapshot.batch.num_rows() as f64];
    ranks.sum(&mut kept)?;
    let mut info = RestartRead {
        positions_read,
        rows_read: read.rows_read,
        rows_kept: read.snapshot.batch.num_rows(),
        groups_read: read.groups_read,
        groups: read.groups,
        fell_back: false,
    };
    if kept[0] == read.rows as f64 {
        return Ok((read.snapshot, info));
    }
    tracing::warn!(
        rows = read.rows,
        kept = kept[0],
        "a snapshot's row statistics do not bound every row's position: reading by count"
    );
    drop(read);
    let whole = read_snapshot_share(path, share);
    ranks.end_step(whole.as_ref().err())?;
    let whole = whole?;
    info.rows_read = whole.batch.num_rows();
    info.rows_kept = info.rows_read;
    info.fell_back = true;
    Ok((whole, info))
}
