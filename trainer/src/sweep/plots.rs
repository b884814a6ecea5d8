//! PNG figures of the sweep reports (plotters, bitmap backend, a compiled-in DejaVu Sans
//! Mono so text renders the same on every machine): robustness curves with error bars, and
//! CGM/basal profiles around events with and without feedback (± standard error).

use std::path::Path;
use std::sync::Once;

use anyhow::Context;
use plotters::prelude::*;

const FONT: &[u8] = include_bytes!("../../assets/DejaVuSansMono.ttf");
const FAMILY: &str = "sans-serif";
const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

fn font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // the font is compiled in and known to parse (tested); a failure would only lose text
        let _ = plotters::style::register_font(FAMILY, FontStyle::Normal, FONT);
    });
}

fn err(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::anyhow!("drawing a plot: {e}")
}

fn legend<'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, BitMapBackend<'a>, CT>,
    position: SeriesLabelPosition,
) -> anyhow::Result<()> {
    chart
        .configure_series_labels()
        .label_font((FAMILY, 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .position(position)
        .draw()
        .map_err(err)
}

/// One curve: (x, median, low, high) points.
pub struct Curve {
    /// Legend.
    pub name: String,
    /// Points in x order.
    pub points: Vec<(f64, f64, f64, f64)>,
}

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) =
        values.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(1e-9 + hi.abs() * 0.02);
    (lo - pad, hi + pad)
}

/// Median reward against a robustness factor, error bars from low to high, and an optional
/// horizontal reference (the PID benchmark). `log_x` for label counts.
pub fn robustness(
    path: &Path,
    title: &str,
    x_label: &str,
    curves: &[Curve],
    reference: Option<(&str, f64)>,
    log_x: bool,
) -> anyhow::Result<()> {
    against(path, title, (x_label, "median reward (Σ −Magni risk)"), curves, reference, log_x)
}

/// Any measure against a factor (`labels`: the x and y axes' names), as [`robustness`] draws
/// the reward.
pub fn against(
    path: &Path,
    title: &str,
    (x_label, y_label): (&str, &str),
    curves: &[Curve],
    reference: Option<(&str, f64)>,
    log_x: bool,
) -> anyhow::Result<()> {
    font();
    let root = BitMapBackend::new(path, (900, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let all = || curves.iter().flat_map(|c| c.points.iter());
    let (x0, x1) = bounds(all().map(|p| p.0));
    let (y0, y1) = bounds(all().flat_map(|p| [p.2, p.3]).chain(reference.map(|r| r.1)));
    let mut builder = ChartBuilder::on(&root);
    builder.caption(title, (FAMILY, 22)).margin(14).x_label_area_size(44).y_label_area_size(78);
    macro_rules! draw {
        ($chart:expr) => {{
            let mut chart = $chart;
            chart.configure_mesh().x_desc(x_label).y_desc(y_label).label_style((FAMILY, 14)).draw().map_err(err)?;
            if let Some((name, y)) = reference {
                chart
                    .draw_series(LineSeries::new([(x0, y), (x1, y)], BLACK.mix(0.6).stroke_width(2)))
                    .map_err(err)?
                    .label(name)
                    .legend(|(x, y)| PathElement::new([(x, y), (x + 18, y)], BLACK.mix(0.6).stroke_width(2)));
            }
            for (k, c) in curves.iter().enumerate() {
                let color = COLORS[k % COLORS.len()];
                chart
                    .draw_series(LineSeries::new(c.points.iter().map(|p| (p.0, p.1)), color.stroke_width(2)))
                    .map_err(err)?
                    .label(c.name.as_str())
                    .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], color.stroke_width(2)));
                chart.draw_series(c.points.iter().map(|p| Circle::new((p.0, p.1), 4, color.filled()))).map_err(err)?;
                chart
                    .draw_series(
                        c.points.iter().map(|p| PathElement::new([(p.0, p.2), (p.0, p.3)], color.stroke_width(2))),
                    )
                    .map_err(err)?;
            }
            legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        }};
    }
    if log_x {
        draw!(builder.build_cartesian_2d((x0.max(1.0)..x1).log_scale(), y0..y1).map_err(err)?);
    } else {
        draw!(builder.build_cartesian_2d(x0..x1, y0..y1).map_err(err)?);
    }
    root.present().map_err(err).with_context(|| format!("writing {}", path.display()))
}

/// A profile around events: (minutes from the event, mean, standard error).
pub struct Profile {
    /// Legend.
    pub name: String,
    /// CGM points.
    pub cgm: Vec<(f64, f64, f64)>,
    /// Basal points.
    pub basal: Vec<(f64, f64, f64)>,
}

/// CGM (top) and basal (bottom) around events, one colour per profile, shaded ± SE.
pub fn profiles(path: &Path, title: &str, event: &str, profiles: &[Profile]) -> anyhow::Result<()> {
    font();
    let root = BitMapBackend::new(path, (900, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(title, (FAMILY, 22)).map_err(err)?;
    let (top, bottom) = root.split_vertically(350);
    let all = || profiles.iter().flat_map(|p| p.cgm.iter().chain(&p.basal));
    let (x0, x1) = bounds(all().map(|p| p.0));
    for (area, basal, y_desc) in [(&top, false, "CGM, mg/dL"), (&bottom, true, "basal, U/min")] {
        let pts = |p: &Profile| if basal { p.basal.clone() } else { p.cgm.clone() };
        let (y0, y1) = bounds(profiles.iter().flat_map(&pts).flat_map(|(_, m, se)| [m - se, m + se]));
        let mut chart = ChartBuilder::on(area)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(78)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(format!("minutes from the {event}"))
            .y_desc(y_desc)
            .label_style((FAMILY, 14))
            .draw()
            .map_err(err)?;
        chart.draw_series(LineSeries::new([(0.0, y0), (0.0, y1)], BLACK.mix(0.4))).map_err(err)?;
        for (k, p) in profiles.iter().enumerate() {
            let color = COLORS[k % COLORS.len()];
            let v = pts(p);
            let band: Vec<(f64, f64)> =
                v.iter().map(|&(x, m, se)| (x, m + se)).chain(v.iter().rev().map(|&(x, m, se)| (x, m - se))).collect();
            chart.draw_series(std::iter::once(Polygon::new(band, color.mix(0.2).filled()))).map_err(err)?;
            chart
                .draw_series(LineSeries::new(v.iter().map(|&(x, m, _)| (x, m)), color.stroke_width(2)))
                .map_err(err)?
                .label(p.name.as_str())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], color.stroke_width(2)));
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    }
    root.present().map_err(err).with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plots_are_written_as_png() {
        assert!(plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok(), "the font parses");
        let dir = tempfile::tempdir().expect("tmp");
        let curve = Curve {
            name: "tir2 λ=2.5".into(),
            points: vec![(250.0, -30.0, -35.0, -25.0), (1000.0, -20.0, -22.0, -18.0)],
        };
        let path = dir.path().join("r.png");
        robustness(&path, "label counts", "labels", &[curve], Some(("PID", -25.0)), true).expect("plot");
        let bytes = std::fs::read(&path).expect("png");
        assert_eq!(&bytes[1..4], b"PNG");
        let p = Profile {
            name: "with".into(),
            cgm: vec![(-60.0, 120.0, 3.0), (0.0, 150.0, 5.0)],
            basal: vec![(-60.0, 0.02, 0.001), (0.0, 0.03, 0.002)],
        };
        let path = dir.path().join("p.png");
        profiles(&path, "meals", "meal", &[p]).expect("plot");
        assert_eq!(&std::fs::read(&path).expect("png")[1..4], b"PNG");
    }
}
