//! VTK output for ParaView: each particle snapshot also as a VTK XML unstructured grid
//! (`vtk/step-<step>.r<rank>.vtu`), and one time-series index (`particles.pvd`) that ParaView
//! opens to play the run with the snapshots' simulated times.
//!
//! A `.vtu` file holds the snapshot's particles as points (`x, y[, z]` in m; `z = 0` in 2D)
//! with one vertex cell each, so every representation of ParaView draws them, and every column
//! of the `particles/` table as point data of the same name and values: `f64` columns as
//! `Float64` (null, e.g. a wall row of a fluid-only column, as NaN), `u64` columns as `UInt64`
//! (null as `u64::MAX`), string columns (`kind`) as `UInt8` codes into the sorted list of the
//! column's values, which the file lists in its field data as `<name>_categories`. The field
//! data also holds `TimeValue` (s, ParaView's time key) and `step`.
//!
//! The data is appended binary (VTK's "raw" encoding, little-endian, 64-bit headers),
//! compressed with zlib in independent 1 MiB blocks (VTK's `vtkZLibDataCompressor` layout), so
//! blocks compress in parallel and the bytes are the same for any number of threads.
//!
//! Files are encoded under `.staging/` and renamed into place once complete, as for Parquet;
//! `particles.pvd` is rewritten the same way after each snapshot, so a reader never sees a
//! partial file.

use crate::error::{SphError, SphResult};
use arrow_array::{Array, Float64Array, RecordBatch, StringArray, UInt64Array};
use arrow_schema::DataType;
use rayon::prelude::*;
use std::fmt::Write as _;
use std::fs;
use std::io::Write as _;
use std::path::{Path, PathBuf};

/// How the binary data of a `.vtu` file is stored.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq)]
pub enum VtkFormat {
    /// zlib-compressed blocks (`vtkZLibDataCompressor`), fast level: 2-3x smaller files.
    #[default]
    Zlib,
    /// Uncompressed.
    Raw,
}

/// zlib block size (bytes of uncompressed data per block).
const BLOCK: usize = 1 << 20;

/// One array of the appended data block.
struct Appended {
    /// The XML element, with `{offset}` left to fill.
    element: String,
    bytes: Vec<u8>,
}

fn le_f64(v: impl Iterator<Item = f64>) -> Vec<u8> {
    v.flat_map(f64::to_le_bytes).collect()
}

fn le_u64(v: impl Iterator<Item = u64>) -> Vec<u8> {
    v.flat_map(u64::to_le_bytes).collect()
}

fn column<'a>(batch: &'a RecordBatch, name: &str) -> Option<&'a dyn Array> {
    batch.column_by_name(name).map(|c| c.as_ref())
}

/// XML-escapes an attribute value.
fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('"', "&quot;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// A data array element (its offset filled in later).
fn element(vtk_type: &str, name: Option<&str>, components: usize, tuples: Option<usize>) -> String {
    let mut e = format!("<DataArray type=\"{vtk_type}\"");
    if let Some(n) = name {
        let _ = write!(e, " Name=\"{}\"", escape(n));
    }
    if components > 1 {
        let _ = write!(e, " NumberOfComponents=\"{components}\"");
    }
    if let Some(t) = tuples {
        let _ = write!(e, " NumberOfTuples=\"{t}\"");
    }
    e.push_str(" format=\"appended\" offset=\"{offset}\"/>");
    e
}

/// A one-component point-data array.
fn scalar(vtk_type: &str, name: &str, bytes: Vec<u8>) -> Appended {
    Appended {
        element: element(vtk_type, Some(name), 1, None),
        bytes,
    }
}

/// The point-data arrays of one column; `None` for a type VTK has no array for.
fn point_data(name: &str, array: &dyn Array) -> Option<(Appended, Option<Appended>)> {
    match array.data_type() {
        DataType::Float64 => {
            let a = array.as_any().downcast_ref::<Float64Array>()?;
            let bytes = le_f64(a.iter().map(|v| v.unwrap_or(f64::NAN)));
            Some((scalar("Float64", name, bytes), None))
        }
        DataType::UInt64 => {
            let a = array.as_any().downcast_ref::<UInt64Array>()?;
            let bytes = le_u64(a.iter().map(|v| v.unwrap_or(u64::MAX)));
            Some((scalar("UInt64", name, bytes), None))
        }
        DataType::Utf8 => {
            let a = array.as_any().downcast_ref::<StringArray>()?;
            let mut categories: Vec<&str> = a.iter().flatten().collect();
            categories.sort_unstable();
            categories.dedup();
            if categories.len() > 255 {
                return None;
            }
            let codes: Vec<u8> = a
                .iter()
                .map(|v| {
                    v.and_then(|s| categories.binary_search(&s).ok())
                        .map_or(u8::MAX, |k| k as u8)
                })
                .collect();
            // The category names as one string, separated by newlines (a field-data array of
            // characters: VTK's XML string arrays are not readable from appended data).
            let names = categories.join("\n").into_bytes();
            Some((
                scalar("UInt8", name, codes),
                Some(Appended {
                    element: element(
                        "UInt8",
                        Some(&format!("{name}_categories")),
                        1,
                        Some(names.len()),
                    ),
                    bytes: names,
                }),
            ))
        }
        _ => None,
    }
}

/// Encodes `bytes` as one appended block: a 64-bit size header and the data, or the zlib
/// block table and the compressed blocks.
fn encode_block(bytes: &[u8], format: VtkFormat) -> Vec<u8> {
    match format {
        VtkFormat::Raw => {
            let mut out = Vec::with_capacity(8 + bytes.len());
            out.extend_from_slice(&(bytes.len() as u64).to_le_bytes());
            out.extend_from_slice(bytes);
            out
        }
        VtkFormat::Zlib => {
            let blocks: Vec<Vec<u8>> = bytes
                .par_chunks(BLOCK)
                .map(|chunk| {
                    let mut z = flate2::write::ZlibEncoder::new(
                        Vec::with_capacity(chunk.len() / 2),
                        flate2::Compression::fast(),
                    );
                    z.write_all(chunk).expect("writing to memory");
                    z.finish().expect("writing to memory")
                })
                .collect();
            let last = bytes.len() % BLOCK;
            let mut out = Vec::new();
            out.extend_from_slice(&(blocks.len() as u64).to_le_bytes());
            out.extend_from_slice(&(BLOCK as u64).to_le_bytes());
            out.extend_from_slice(&(last as u64).to_le_bytes());
            for b in &blocks {
                out.extend_from_slice(&(b.len() as u64).to_le_bytes());
            }
            for b in blocks {
                out.extend_from_slice(&b);
            }
            out
        }
    }
}

/// Encodes a snapshot (a `particles/` record batch with `x, y[, z]` columns) as a complete
/// `.vtu` file: points, vertex cells, every other column as point data (see the module docs).
pub fn encode_vtu(batch: &RecordBatch, step: u64, time: f64, format: VtkFormat) -> Vec<u8> {
    let n = batch.num_rows();
    let coord = |name: &str| -> Vec<f64> {
        column(batch, name)
            .and_then(|c| c.as_any().downcast_ref::<Float64Array>())
            .map(|a| a.iter().map(|v| v.unwrap_or(f64::NAN)).collect())
            .unwrap_or_else(|| vec![0.0; n])
    };
    let (x, y, z) = (coord("x"), coord("y"), coord("z"));

    let mut field = vec![
        Appended {
            element: element("Float64", Some("TimeValue"), 1, Some(1)),
            bytes: time.to_le_bytes().to_vec(),
        },
        Appended {
            element: element("UInt64", Some("step"), 1, Some(1)),
            bytes: step.to_le_bytes().to_vec(),
        },
    ];
    let mut points = Vec::new();
    for (f, a) in batch.schema().fields().iter().zip(batch.columns()) {
        if matches!(f.name().as_str(), "step" | "time") {
            continue;
        }
        if let Some((data, extra)) = point_data(f.name(), a.as_ref()) {
            points.push(data);
            field.extend(extra);
        }
    }
    let xyz = Appended {
        element: element("Float64", None, 3, None),
        bytes: le_f64((0..n).flat_map(|i| [x[i], y[i], z[i]])),
    };
    let cells = [
        Appended {
            element: element("Int64", Some("connectivity"), 1, None),
            bytes: le_u64(0..n as u64),
        },
        Appended {
            element: element("Int64", Some("offsets"), 1, None),
            bytes: le_u64(1..=n as u64),
        },
        Appended {
            // VTK_VERTEX
            element: element("UInt8", Some("types"), 1, None),
            bytes: vec![1u8; n],
        },
    ];

    // The arrays in file order, each encoded on its own (in parallel: compression dominates).
    let sections: [&[Appended]; 4] = [&field, &points, std::slice::from_ref(&xyz), &cells];
    let all: Vec<&Appended> = sections.iter().flat_map(|s| s.iter()).collect();
    let encoded: Vec<Vec<u8>> = all.iter().map(|a| encode_block(&a.bytes, format)).collect();
    let mut offsets = Vec::with_capacity(all.len());
    let mut at = 0usize;
    for e in &encoded {
        offsets.push(at);
        at += e.len();
    }
    let mut k = 0;
    let mut el = |a: &Appended| {
        let s = a.element.replace("{offset}", &offsets[k].to_string());
        k += 1;
        s
    };

    let mut xml = String::new();
    xml.push_str("<?xml version=\"1.0\"?>\n");
    let compressor = match format {
        VtkFormat::Zlib => " compressor=\"vtkZLibDataCompressor\"",
        VtkFormat::Raw => "",
    };
    let _ = writeln!(
        xml,
        "<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" \
         header_type=\"UInt64\"{compressor}>"
    );
    xml.push_str("  <UnstructuredGrid>\n    <FieldData>\n");
    for a in &field {
        let _ = writeln!(xml, "      {}", el(a));
    }
    xml.push_str("    </FieldData>\n");
    let _ = writeln!(
        xml,
        "    <Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{n}\">"
    );
    xml.push_str("      <PointData>\n");
    for a in &points {
        let _ = writeln!(xml, "        {}", el(a));
    }
    xml.push_str("      </PointData>\n      <Points>\n");
    let _ = writeln!(xml, "        {}", el(&xyz));
    xml.push_str("      </Points>\n      <Cells>\n");
    for a in &cells {
        let _ = writeln!(xml, "        {}", el(a));
    }
    xml.push_str("      </Cells>\n    </Piece>\n  </UnstructuredGrid>\n");
    xml.push_str("  <AppendedData encoding=\"raw\">\n   _");
    let mut out = xml.into_bytes();
    out.reserve(at + 64);
    for e in encoded {
        out.extend_from_slice(&e);
    }
    out.extend_from_slice(b"\n  </AppendedData>\n</VTKFile>\n");
    out
}

/// The `.pvd` time-series index of `entries` (time in s, file path relative to the index).
pub fn encode_pvd(entries: &[(f64, String)], rank: u32) -> String {
    let mut s = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" \
         byte_order=\"LittleEndian\">\n  <Collection>\n",
    );
    for (t, file) in entries {
        // `{t:e}` round-trips the f64 exactly.
        let _ = writeln!(
            s,
            "    <DataSet timestep=\"{t:e}\" group=\"\" part=\"{rank}\" file=\"{}\"/>",
            escape(file)
        );
    }
    s.push_str("  </Collection>\n</VTKFile>\n");
    s
}

/// Reads back the entries of a `.pvd` index this module wrote (for appending to a run).
fn parse_pvd(text: &str) -> Vec<(f64, String)> {
    let attr = |line: &str, key: &str| -> Option<String> {
        let start = line.find(&format!("{key}=\""))? + key.len() + 2;
        let end = start + line[start..].find('"')?;
        Some(
            line[start..end]
                .replace("&quot;", "\"")
                .replace("&lt;", "<")
                .replace("&gt;", ">")
                .replace("&amp;", "&"),
        )
    };
    text.lines()
        .filter(|l| l.trim_start().starts_with("<DataSet"))
        .filter_map(|l| Some((attr(l, "timestep")?.parse().ok()?, attr(l, "file")?)))
        .collect()
}

/// The VTK series of a run directory: where the `.vtu` files and the index go.
#[derive(Debug)]
pub(crate) struct VtkSeries {
    run_dir: PathBuf,
    format: VtkFormat,
    rank: u32,
    entries: Vec<(f64, String)>,
}

/// The name of the time-series index in the run directory.
pub const PVD_NAME: &str = "particles.pvd";

/// The `.vtu` files of a run directory's `vtk/` folder.
pub(crate) fn vtu_files(run_dir: &Path) -> SphResult<Vec<PathBuf>> {
    let dir = run_dir.join("vtk");
    if !dir.exists() {
        return Ok(Vec::new());
    }
    let mut out = Vec::new();
    for e in fs::read_dir(&dir).map_err(|e| SphError::io("reading", &dir, e))? {
        let p = e.map_err(|e| SphError::io("reading", &dir, e))?.path();
        if p.extension().is_some_and(|e| e == "vtu") {
            out.push(p);
        }
    }
    out.sort();
    Ok(out)
}

impl VtkSeries {
    /// Prepares `run_dir/vtk/`; with `append`, continues the existing index.
    pub(crate) fn open(
        run_dir: &Path,
        format: VtkFormat,
        rank: u32,
        append: bool,
    ) -> SphResult<Self> {
        let dir = run_dir.join("vtk");
        fs::create_dir_all(&dir).map_err(|e| SphError::io("creating directory", &dir, e))?;
        let pvd = run_dir.join(PVD_NAME);
        let entries = if append && pvd.exists() {
            let text = fs::read_to_string(&pvd).map_err(|e| SphError::io("reading", &pvd, e))?;
            parse_pvd(&text)
        } else {
            Vec::new()
        };
        Ok(Self {
            run_dir: run_dir.to_path_buf(),
            format,
            rank,
            entries,
        })
    }

    /// Writes `content` to `target` through `.staging/` (complete, synced, then renamed).
    fn commit(&self, target: &Path, content: &[u8]) -> SphResult<()> {
        let name = target.file_name().expect("a file name");
        let staging = self.run_dir.join(".staging").join(name);
        let result = fs::File::create(&staging)
            .and_then(|mut f| {
                f.write_all(content)?;
                f.sync_all()
            })
            .map_err(|e| SphError::io("writing", &staging, e));
        if let Err(e) = result {
            let _ = fs::remove_file(&staging);
            return Err(e);
        }
        fs::rename(&staging, target).map_err(|e| SphError::io("renaming", &staging, e))
    }

    /// Writes one snapshot's `.vtu` file and rewrites the index; returns the file's path.
    pub(crate) fn write(
        &mut self,
        batch: &RecordBatch,
        step: u64,
        time: f64,
    ) -> SphResult<PathBuf> {
        let name = format!("step-{step:012}.r{:04}.vtu", self.rank);
        let target = self.run_dir.join("vtk").join(&name);
        if target.exists() {
            return Err(SphError::OutputFileExists {
                path: target.display().to_string(),
            });
        }
        self.commit(&target, &encode_vtu(batch, step, time, self.format))?;
        self.entries.push((time, format!("vtk/{name}")));
        let pvd = encode_pvd(&self.entries, self.rank);
        self.commit(&self.run_dir.join(PVD_NAME), pvd.as_bytes())?;
        Ok(target)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use arrow_array::ArrayRef;
    use arrow_schema::{Field, Schema};
    use std::io::Read;
    use std::sync::Arc;

    fn batch() -> RecordBatch {
        let schema = Schema::new(vec![
            Field::new("step", DataType::UInt64, false),
            Field::new("time", DataType::Float64, false),
            Field::new("id", DataType::UInt64, false),
            Field::new("x", DataType::Float64, true),
            Field::new("y", DataType::Float64, true),
            Field::new("s", DataType::Float64, true),
            Field::new("kind", DataType::Utf8, true),
        ]);
        let cols: Vec<ArrayRef> = vec![
            Arc::new(UInt64Array::from(vec![7u64; 3])),
            Arc::new(Float64Array::from(vec![0.5; 3])),
            Arc::new(UInt64Array::from(vec![2u64, 0, 1])),
            Arc::new(Float64Array::from(vec![0.1, 0.2, 0.3])),
            Arc::new(Float64Array::from(vec![1.0, 2.0, 3.0])),
            Arc::new(Float64Array::from(vec![Some(4.0), None, Some(6.0)])),
            Arc::new(StringArray::from(vec!["wall", "fluid", "fluid"])),
        ];
        RecordBatch::try_new(Arc::new(schema), cols).unwrap()
    }

    /// The decoded bytes of the appended array at `offset`.
    fn decode(data: &[u8], offset: usize, format: VtkFormat) -> Vec<u8> {
        let u = |k: usize| u64::from_le_bytes(data[k..k + 8].try_into().unwrap()) as usize;
        match format {
            VtkFormat::Raw => data[offset + 8..offset + 8 + u(offset)].to_vec(),
            VtkFormat::Zlib => {
                let nb = u(offset);
                let mut at = offset + 24 + 8 * nb;
                let mut out = Vec::new();
                for b in 0..nb {
                    let len = u(offset + 24 + 8 * b);
                    flate2::read::ZlibDecoder::new(&data[at..at + len])
                        .read_to_end(&mut out)
                        .unwrap();
                    at += len;
                }
                out
            }
        }
    }

    fn arrays(file: &[u8], format: VtkFormat) -> Vec<(String, Vec<u8>)> {
        let start = file.windows(3).position(|w| w == b"  _").unwrap() + 3;
        let text = std::str::from_utf8(&file[..start]).unwrap();
        text.lines()
            .filter(|l| l.contains("<DataArray"))
            .map(|l| {
                let name = l.split("Name=\"").nth(1).map_or("Points".into(), |s| {
                    s.split('"').next().unwrap().to_string()
                });
                let off: usize = l
                    .split("offset=\"")
                    .nth(1)
                    .unwrap()
                    .split('"')
                    .next()
                    .unwrap()
                    .parse()
                    .unwrap();
                (name, decode(&file[start..], off, format))
            })
            .collect()
    }

    #[test]
    fn every_column_round_trips_in_both_formats() {
        for format in [VtkFormat::Raw, VtkFormat::Zlib] {
            let file = encode_vtu(&batch(), 7, 0.5, format);
            let a: std::collections::HashMap<_, _> = arrays(&file, format).into_iter().collect();
            let f64s = |b: &[u8]| -> Vec<f64> {
                b.chunks(8)
                    .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
                    .collect()
            };
            assert_eq!(f64s(&a["TimeValue"]), [0.5]);
            assert_eq!(f64s(&a["x"]), [0.1, 0.2, 0.3]);
            assert_eq!(
                f64s(&a["Points"]),
                [0.1, 1.0, 0.0, 0.2, 2.0, 0.0, 0.3, 3.0, 0.0]
            );
            let s = f64s(&a["s"]);
            assert!(s[0] == 4.0 && s[1].is_nan() && s[2] == 6.0);
            assert_eq!(a["kind"], [1, 0, 0]);
            assert_eq!(a["kind_categories"], b"fluid\nwall");
            assert_eq!(a["types"], [1, 1, 1]);
            assert!(
                !a.contains_key("time"),
                "per-snapshot constants go to field data"
            );
        }
    }

    #[test]
    fn zlib_blocks_cover_large_arrays_exactly() {
        // More than one block, and a partial last one.
        let bytes: Vec<u8> = (0..(2 * BLOCK + 123)).map(|i| (i % 251) as u8).collect();
        let enc = encode_block(&bytes, VtkFormat::Zlib);
        assert_eq!(decode(&enc, 0, VtkFormat::Zlib), bytes);
        let exact: Vec<u8> = vec![3; BLOCK];
        let enc = encode_block(&exact, VtkFormat::Zlib);
        assert_eq!(u64::from_le_bytes(enc[16..24].try_into().unwrap()), 0);
        assert_eq!(decode(&enc, 0, VtkFormat::Zlib), exact);
    }

    #[test]
    fn the_index_reads_back() {
        let e = vec![
            (0.0, "vtk/a.vtu".to_string()),
            (0.1 + 0.2, "vtk/b&c.vtu".into()),
        ];
        assert_eq!(parse_pvd(&encode_pvd(&e, 0)), e);
    }
}
