//! PNG charts of a report, drawn with plotters into a bitmap and saved with `image`. Text uses
//! the Hack font egui ships (through plotters' ab_glyph support), so no system fonts are read.

use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

/// Why a chart could not be drawn or saved.
#[derive(Debug, thiserror::Error)]
pub enum ChartError {
    /// Nothing to draw.
    #[error("chart {0}: no finite values to draw")]
    Empty(String),
    /// plotters failed.
    #[error("chart {name}: {message}")]
    Draw {
        /// The chart.
        name: String,
        /// plotters' message.
        message: String,
    },
    /// Saving the PNG failed.
    #[error("writing chart {path}: {source}")]
    Save {
        /// Where.
        path: String,
        /// Why.
        source: image::ImageError,
    },
}

const SIZE: (u32, u32) = (960, 600);

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bytes are egui's own font; it parses (the grid captions use it too).
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            epaint_default_fonts::HACK_REGULAR,
        );
    });
}

fn draw_err(name: &str) -> impl Fn(String) -> ChartError + '_ {
    move |message| ChartError::Draw {
        name: name.to_string(),
        message,
    }
}

fn save(buf: Vec<u8>, path: &Path) -> Result<(), ChartError> {
    let img = image::RgbImage::from_raw(SIZE.0, SIZE.1, buf).expect("buffer has the chart's size");
    img.save(path).map_err(|source| ChartError::Save {
        path: path.display().to_string(),
        source,
    })
}

fn palette(i: usize) -> RGBColor {
    const C: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
    ];
    C[i % C.len()]
}

/// Log-axis range around positive values, padded by a factor.
fn log_range(values: impl Iterator<Item = f64>) -> Option<std::ops::Range<f64>> {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && *v > 0.0)
        .fold((f64::INFINITY, 0.0f64), |(l, h), v| (l.min(v), h.max(v)));
    (hi > 0.0).then(|| lo / 2.0..hi * 2.0)
}

/// A bar per (label, value) on a logarithmic value axis (the quantities span decades).
/// Bars whose value is not positive and finite are left out (and named "n/a" on the axis).
pub fn bars(
    path: &Path,
    title: &str,
    y_label: &str,
    bars: &[(String, f64)],
) -> Result<(), ChartError> {
    register_font();
    let range =
        log_range(bars.iter().map(|b| b.1)).ok_or_else(|| ChartError::Empty(title.into()))?;
    let mut buf = vec![0u8; (SIZE.0 * SIZE.1 * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, SIZE).into_drawing_area();
        let e = |err: DrawingAreaErrorKind<_>| draw_err(title)(format!("{err:?}"));
        root.fill(&WHITE).map_err(e)?;
        let n = bars.len();
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(120)
            .y_label_area_size(80)
            .build_cartesian_2d((0..n).into_segmented(), range.log_scale())
            .map_err(|err| draw_err(title)(format!("{err:?}")))?;
        let labels: Vec<String> = bars.iter().map(|b| b.0.clone()).collect();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .y_desc(y_label)
            .x_labels(n)
            .x_label_style(
                ("sans-serif", 13)
                    .into_font()
                    .transform(FontTransform::Rotate90),
            )
            .x_label_formatter(&|v| match v {
                SegmentValue::CenterOf(i) => labels.get(*i).cloned().unwrap_or_default(),
                _ => String::new(),
            })
            .draw()
            .map_err(|err| draw_err(title)(format!("{err:?}")))?;
        let floor = chart.y_range().start;
        chart
            .draw_series(
                bars.iter()
                    .enumerate()
                    .filter(|(_, b)| b.1.is_finite() && b.1 > 0.0)
                    .map(|(i, b)| {
                        let mut r = Rectangle::new(
                            [
                                (SegmentValue::Exact(i), floor),
                                (SegmentValue::Exact(i + 1), b.1),
                            ],
                            palette(0).filled(),
                        );
                        r.set_margin(0, 0, 6, 6);
                        r
                    }),
            )
            .map_err(|err| draw_err(title)(format!("{err:?}")))?;
        root.present()
            .map_err(|err| draw_err(title)(format!("{err:?}")))?;
    }
    save(buf, path)
}

/// One configuration of the speed–accuracy trade.
#[derive(Debug, Clone, PartialEq)]
pub struct TradePoint {
    /// Its name ("L1 full cell").
    pub label: String,
    /// The series it belongs to (colour), e.g. the backend.
    pub series: String,
    /// Frame time in seconds (x, log scale).
    pub seconds: f64,
    /// PSNR in dB (y); +∞ (identical to the reference) is drawn at the top edge.
    pub psnr_db: f64,
}

/// Frame time against PSNR, one point per configuration, with the Pareto front drawn.
pub fn trade_scatter(path: &Path, title: &str, points: &[TradePoint]) -> Result<(), ChartError> {
    register_font();
    let x = log_range(points.iter().map(|p| p.seconds))
        .ok_or_else(|| ChartError::Empty(title.into()))?;
    let finite: Vec<f64> = points
        .iter()
        .map(|p| p.psnr_db)
        .filter(|v| v.is_finite())
        .collect();
    let top = finite.iter().cloned().fold(20.0f64, f64::max) + 8.0;
    let bottom = finite
        .iter()
        .cloned()
        .fold(top - 8.0, f64::min)
        .min(top - 16.0)
        - 4.0;
    let y_of = |p: f64| if p.is_finite() { p } else { top - 2.0 };
    let mut buf = vec![0u8; (SIZE.0 * SIZE.1 * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, SIZE).into_drawing_area();
        root.fill(&WHITE)
            .map_err(|err| draw_err(title)(format!("{err:?}")))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(x.log_scale(), bottom..top)
            .map_err(|err| draw_err(title)(format!("{err:?}")))?;
        chart
            .configure_mesh()
            .x_desc("frame time (s, log scale)")
            .y_desc("PSNR vs exact full-data (dB; top edge = identical)")
            .draw()
            .map_err(|err| draw_err(title)(format!("{err:?}")))?;
        let xy: Vec<(f64, f64)> = points.iter().map(|p| (p.seconds, p.psnr_db)).collect();
        let front = super::pareto_front(&xy);
        chart
            .draw_series(LineSeries::new(
                front
                    .iter()
                    .map(|&i| (points[i].seconds, y_of(points[i].psnr_db))),
                BLACK.stroke_width(2),
            ))
            .map_err(|err| draw_err(title)(format!("{err:?}")))?
            .label("Pareto front")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
        let mut series: Vec<&str> = Vec::new();
        for p in points {
            if !series.contains(&p.series.as_str()) {
                series.push(&p.series);
            }
        }
        for (s, name) in series.iter().enumerate() {
            let colour = palette(s + 1);
            chart
                .draw_series(
                    points
                        .iter()
                        .filter(|p| p.series == *name && p.seconds > 0.0)
                        .map(|p| {
                            EmptyElement::at((p.seconds, y_of(p.psnr_db)))
                                + Circle::new((0, 0), 6, colour.filled())
                                + Text::new(p.label.clone(), (8, -6), ("sans-serif", 12))
                        }),
                )
                .map_err(|err| draw_err(title)(format!("{err:?}")))?
                .label(name.to_string())
                .legend(move |(x, y)| Circle::new((x + 10, y), 6, colour.filled()));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .position(SeriesLabelPosition::LowerRight)
            .draw()
            .map_err(|err| draw_err(title)(format!("{err:?}")))?;
        root.present()
            .map_err(|err| draw_err(title)(format!("{err:?}")))?;
    }
    save(buf, path)
}

/// Measured (x, y) series on log–log axes, each with its fitted power law drawn dashed.
pub fn scaling(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[(String, Vec<(f64, f64)>)],
) -> Result<(), ChartError> {
    register_font();
    let all = || series.iter().flat_map(|s| s.1.iter());
    let x = log_range(all().map(|p| p.0)).ok_or_else(|| ChartError::Empty(title.into()))?;
    let y = log_range(all().map(|p| p.1)).ok_or_else(|| ChartError::Empty(title.into()))?;
    let mut buf = vec![0u8; (SIZE.0 * SIZE.1 * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, SIZE).into_drawing_area();
        root.fill(&WHITE)
            .map_err(|err| draw_err(title)(format!("{err:?}")))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d(x.clone().log_scale(), y.log_scale())
            .map_err(|err| draw_err(title)(format!("{err:?}")))?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .draw()
            .map_err(|err| draw_err(title)(format!("{err:?}")))?;
        for (s, (name, pts)) in series.iter().enumerate() {
            let colour = palette(s);
            let pts: Vec<(f64, f64)> = pts
                .iter()
                .copied()
                .filter(|p| p.0 > 0.0 && p.1 > 0.0)
                .collect();
            let fit = super::power_law(&pts);
            let label = match fit {
                Some(f) => format!("{name} (∝ n^{:.2})", f.exponent),
                None => name.clone(),
            };
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(2)))
                .map_err(|err| draw_err(title)(format!("{err:?}")))?
                .label(label)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, colour.filled())))
                .map_err(|err| draw_err(title)(format!("{err:?}")))?;
            if let Some(f) = fit {
                let (a, b) = (pts[0].0, pts[pts.len() - 1].0);
                let line: Vec<(f64, f64)> = (0..=20)
                    .map(|i| a * (b / a).powf(i as f64 / 20.0))
                    .map(|x| (x, f.at(x)))
                    .collect();
                chart
                    .draw_series(DashedLineSeries::new(line, 6, 4, colour.stroke_width(1)))
                    .map_err(|err| draw_err(title)(format!("{err:?}")))?;
            }
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(|err| draw_err(title)(format!("{err:?}")))?;
        root.present()
            .map_err(|err| draw_err(title)(format!("{err:?}")))?;
    }
    save(buf, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("hsne-chart-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    fn non_white(path: &Path) -> usize {
        let img = image::open(path).unwrap().to_rgb8();
        img.pixels().filter(|p| p.0 != [255, 255, 255]).count()
    }

    #[test]
    fn charts_draw_something_and_refuse_nothing_to_draw() {
        let p = tmp("bars.png");
        bars(
            &p,
            "t",
            "s",
            &[
                ("a".into(), 1.0),
                ("b".into(), 100.0),
                ("c".into(), f64::NAN),
            ],
        )
        .unwrap();
        assert!(non_white(&p) > 1000);
        assert!(matches!(
            bars(&p, "t", "s", &[("a".into(), 0.0)]),
            Err(ChartError::Empty(_))
        ));

        let p = tmp("trade.png");
        let pt = |l: &str, s: &str, t: f64, q: f64| TradePoint {
            label: l.into(),
            series: s.into(),
            seconds: t,
            psnr_db: q,
        };
        trade_scatter(
            &p,
            "trade",
            &[
                pt("exact", "exact", 5.0, f64::INFINITY),
                pt("cell", "cell", 0.5, 50.0),
                pt("pos", "position", 0.01, 30.0),
            ],
        )
        .unwrap();
        assert!(non_white(&p) > 1000);

        let p = tmp("scaling.png");
        scaling(
            &p,
            "s",
            "voxels",
            "s",
            &[("knn".into(), vec![(1e3, 1.0), (1e4, 12.0), (1e5, 150.0)])],
        )
        .unwrap();
        assert!(non_white(&p) > 1000);
    }
}
