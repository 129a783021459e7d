//! One Parquet file from one batch, with the writer's I/O failures kept apart from Parquet's.

use crate::error::{SphError, SphResult};
use arrow_array::RecordBatch;
use parquet::arrow::ArrowWriter;
use parquet::file::properties::WriterProperties;
use std::io::Write;
use std::path::Path;
use std::sync::Arc;

/// Encodes one batch into `w` as a complete Parquet file (footer written); returns `w`.
/// A failure of `w` itself (disk full, ...) is reported as [`SphError::Io`], anything else
/// as [`SphError::Parquet`].
pub fn encode<W: Write + Send>(
    w: W,
    batch: &RecordBatch,
    props: WriterProperties,
    path: &Path,
) -> SphResult<W> {
    let seen = Arc::new(std::sync::Mutex::new(None));
    let classify =
        |e: parquet::errors::ParquetError| match seen.lock().ok().and_then(|mut s| s.take()) {
            Some(io) => SphError::io("writing", path, io),
            None => SphError::parquet(path, e),
        };
    let sink = Sink {
        inner: w,
        error: seen.clone(),
    };
    let mut writer = ArrowWriter::try_new(sink, batch.schema(), Some(props)).map_err(&classify)?;
    writer.write(batch).map_err(&classify)?;
    Ok(writer.into_inner().map_err(&classify)?.inner)
}

/// Remembers the first I/O error of the wrapped writer, which the Parquet writer passes on
/// only as text.
struct Sink<W> {
    inner: W,
    error: Arc<std::sync::Mutex<Option<std::io::Error>>>,
}

impl<W> Sink<W> {
    fn record(&self, e: &std::io::Error) {
        if let Ok(mut slot) = self.error.lock()
            && slot.is_none()
        {
            *slot = Some(std::io::Error::new(e.kind(), e.to_string()));
        }
    }
}

impl<W: Write> Write for Sink<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.inner.write(buf).inspect_err(|e| self.record(e))
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush().inspect_err(|e| self.record(e))
    }
}
