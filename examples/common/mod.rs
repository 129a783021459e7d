//! Helpers the validation examples share: a points table written as Parquet, and a line or
//! scatter chart rendered to PNG with the embedded font (no system font libraries).

#![allow(dead_code)] // each example uses part of it

pub mod channel;

use arrow_array::{ArrayRef, Float64Array, RecordBatch, StringArray, UInt64Array};
use std::path::Path;
use std::sync::Arc;

/// Installs the examples' log subscriber: ecsph's `tracing` events on stderr, filtered by
/// `RUST_LOG` (default `warn`; `RUST_LOG=ecsph=info` shows snapshots and time-step limits,
/// `RUST_LOG=ecsph=debug` every step and system set).
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

/// One named column of a points table.
pub enum Column {
    /// Numbers.
    F64(&'static str, Vec<f64>),
    /// Counts and ids.
    U64(&'static str, Vec<u64>),
    /// Labels.
    Str(&'static str, Vec<String>),
}

/// Writes the columns as one Parquet file (zstd, the library's default properties).
pub fn write_table(path: &Path, columns: Vec<Column>) -> Result<(), Box<dyn std::error::Error>> {
    let cols: Vec<(&str, ArrayRef)> = columns
        .into_iter()
        .map(|c| match c {
            Column::F64(n, v) => (n, Arc::new(Float64Array::from(v)) as ArrayRef),
            Column::U64(n, v) => (n, Arc::new(UInt64Array::from(v)) as ArrayRef),
            Column::Str(n, v) => (n, Arc::new(StringArray::from(v)) as ArrayRef),
        })
        .collect();
    let batch = RecordBatch::try_from_iter(cols)?;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    ecsph::output::encode(
        std::fs::File::create(path)?,
        &batch,
        Default::default(),
        path,
    )?;
    Ok(())
}

/// Registers the embedded DejaVu Sans as plotters' "sans-serif" (no system font needed).
pub fn register_font() -> Result<(), Box<dyn std::error::Error>> {
    use plotters::style::FontStyle;
    // A second registration (several charts in one run) is refused harmlessly: ignore it
    // once the font is known to work.
    static DONE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular())
            .is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err("cannot load the embedded font".into())
    }
}

/// Sets rayon's global pool to `threads` threads (0: rayon's default).
pub fn set_threads(threads: usize) -> Result<(), Box<dyn std::error::Error>> {
    if threads > 0 {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build_global()?;
    }
    Ok(())
}

/// How a series is drawn.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// A line.
    Line,
    /// Markers.
    Points,
}

/// One series of a chart.
pub struct Series {
    /// Legend label.
    pub label: String,
    /// `(x, y)` points.
    pub points: Vec<(f64, f64)>,
    /// Line or markers.
    pub style: Style,
    /// Palette index.
    pub color: usize,
}

/// A chart of `series` with axis labels (linear axes, ranges from the data).
pub fn chart(
    path: &Path,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[Series],
) -> Result<(), Box<dyn std::error::Error>> {
    use plotters::prelude::*;
    let _ =
        plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
    let all = series.iter().flat_map(|s| s.points.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, y) in all {
        if x.is_finite() && y.is_finite() {
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
        }
    }
    if !(x1 > x0) {
        x1 = x0 + 1.0;
    }
    if !(y1 > y0) {
        y1 = y0 + 1.0;
    }
    let pad = 0.05 * (y1 - y0);
    let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut c = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(80)
        .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))?;
    c.configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .label_style(("sans-serif", 15))
        .draw()?;
    for s in series {
        let color = Palette99::pick(s.color).to_rgba();
        match s.style {
            Style::Line => c
                .draw_series(LineSeries::new(s.points.clone(), color.stroke_width(2)))?
                .label(s.label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color)),
            Style::Points => c
                .draw_series(s.points.iter().map(|&p| Circle::new(p, 3, color.filled())))?
                .label(s.label.clone())
                .legend(move |(x, y)| Circle::new((x + 10, y), 4, color.filled())),
        };
    }
    c.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()?;
    root.present()?;
    Ok(())
}

/// `mcg`, `morris` or `lambda0` (the general form with `lambda = 0`).
pub fn parse_model(name: &str) -> Result<ecsph::prelude::PaperDissipation, String> {
    use ecsph::prelude::PaperDissipation;
    match name {
        "mcg" => Ok(PaperDissipation::MonaghanClearyGingold),
        "morris" => Ok(PaperDissipation::Morris),
        "lambda0" => Ok(PaperDissipation::Newtonian { lambda: 0.0 }),
        other => Err(format!("unknown model `{other}` (mcg, morris, lambda0)")),
    }
}
