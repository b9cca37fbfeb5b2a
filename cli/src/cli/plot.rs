//! Feature curves as a PNG: one panel per target feature, unwarped / warped / target
//! over time (plotters' bitmap backend; text through ab_glyph with an embedded
//! DejaVu Sans, so no system font is needed).
use std::sync::OnceLock;

use anyhow::{anyhow, Result};
use plotters::prelude::*;
use plotters::style::FontStyle;

use super::output::{encode_png, Curves, Rgb};

const FONT: &str = "sans-serif";
const PANEL_HEIGHT: u32 = 260;

/// Registers the embedded font once; false if it could not be loaded.
fn font_ready() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_ok()
    })
}

/// Renders the curves (`width` px wide, one panel per curve) as PNG bytes. Labels,
/// captions and legends need the embedded font; if it cannot be used the plot is
/// drawn without text and the second value says so.
pub fn plot_png(
    title: &str,
    curves: &[Curves],
    target_label: &'static str,
    width: u32,
) -> Result<(Vec<u8>, bool)> {
    if curves.is_empty() {
        return Err(anyhow!("nothing to plot"));
    }
    let height = PANEL_HEIGHT * curves.len() as u32 + 40;
    let labelled = font_ready();
    let pixels = match draw(title, curves, target_label, width, height, labelled) {
        Ok(p) => p,
        Err(e) if labelled => {
            eprintln!("warning: plot text failed ({e}); drawing without labels");
            draw(title, curves, target_label, width, height, false)?
        }
        Err(e) => return Err(e),
    };
    let png = encode_png(&Rgb {
        width,
        height,
        data: pixels,
    })?;
    Ok((png, labelled))
}

fn finite_range(curves: &Curves) -> (f64, f64) {
    let vals = curves
        .unwarped
        .iter()
        .chain(&curves.warped)
        .chain(&curves.target)
        .copied()
        .filter(|v| v.is_finite());
    let (lo, hi) = vals.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(1e-4);
    ((lo - pad).max(0.0), (hi + pad).min(1.0).max(lo + pad))
}

fn draw(
    title: &str,
    curves: &[Curves],
    target_label: &'static str,
    width: u32,
    height: u32,
    text: bool,
) -> Result<Vec<u8>> {
    let mut buf = vec![255u8; (width * height * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
        let body = if text {
            root.titled(title, (FONT, 22)).map_err(|e| anyhow!("{e}"))?
        } else {
            root.margin(40, 0, 0, 0)
        };
        let panels = body.split_evenly((curves.len(), 1));
        for (panel, c) in panels.iter().zip(curves) {
            let t0 = c.time_s.first().copied().unwrap_or(0.0);
            let t1 = c.time_s.last().copied().unwrap_or(1.0).max(t0 + 1e-3);
            let (y0, y1) = finite_range(c);
            // Enough decimals to tell the ticks apart.
            let digits = ((-(y1 - y0).log10()).ceil().max(0.0) as usize + 1).clamp(2, 6);
            let mut b = ChartBuilder::on(panel);
            b.margin(12);
            if text {
                b.caption(&c.name, (FONT, 17))
                    .x_label_area_size(34)
                    .y_label_area_size(84);
            }
            let mut chart = b
                .build_cartesian_2d(t0..t1, y0..y1)
                .map_err(|e| anyhow!("{e}"))?;
            let fmt = move |v: &f64| format!("{v:.digits$}");
            let mut mesh = chart.configure_mesh();
            mesh.light_line_style(RGBColor(235, 235, 235));
            if text {
                mesh.x_desc("clip time (s)")
                    .y_desc("feature value")
                    .label_style((FONT, 13))
                    .y_label_formatter(&fmt);
            } else {
                mesh.disable_x_axis().disable_y_axis();
            }
            mesh.draw().map_err(|e| anyhow!("{e}"))?;
            let pts = |v: &[f64]| -> Vec<(f64, f64)> {
                c.time_s
                    .iter()
                    .zip(v)
                    .filter(|(_, y)| y.is_finite())
                    .map(|(t, y)| (*t, *y))
                    .collect()
            };
            let blue = RGBColor(40, 90, 200);
            let red = RGBColor(210, 40, 40);
            let green = RGBColor(30, 150, 60);
            let s = chart
                .draw_series(LineSeries::new(pts(&c.unwarped), blue.stroke_width(2)))
                .map_err(|e| anyhow!("{e}"))?;
            s.label("unwarped").legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], blue.stroke_width(2))
            });
            let s = chart
                .draw_series(LineSeries::new(pts(&c.warped), red.stroke_width(2)))
                .map_err(|e| anyhow!("{e}"))?;
            s.label("warped").legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], red.stroke_width(2))
            });
            let s = chart
                .draw_series(DashedLineSeries::new(
                    pts(&c.target),
                    6,
                    4,
                    green.stroke_width(1),
                ))
                .map_err(|e| anyhow!("{e}"))?;
            s.label(target_label).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], green.stroke_width(1))
            });
            if text {
                chart
                    .configure_series_labels()
                    .position(SeriesLabelPosition::UpperRight)
                    .label_font((FONT, 13))
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK)
                    .draw()
                    .map_err(|e| anyhow!("{e}"))?;
            }
        }
        root.present().map_err(|e| anyhow!("{e}"))?;
    }
    Ok(buf)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::output::decode_png;

    #[test]
    fn a_plot_has_its_panels_and_coloured_curves() {
        let t: Vec<f64> = (0..20).map(|i| i as f64 * 0.1).collect();
        let c = Curves {
            name: "coverage:hand_r+head".into(),
            unwarped: t.iter().map(|x| 0.01 + 0.002 * x).collect(),
            warped: t.iter().map(|x| 0.012 + 0.004 * x).collect(),
            target: t.iter().map(|x| 0.015 + 0.004 * x).collect(),
            time_s: t,
        };
        let (png, labelled) = plot_png("test", &[c.clone(), c], "target", 640).unwrap();
        assert!(labelled, "the embedded font registers");
        let img = decode_png(&png).unwrap();
        assert_eq!((img.width, img.height), (640, 2 * PANEL_HEIGHT + 40));
        let count = |rgb: [u8; 3]| img.data.chunks(3).filter(|p| *p == rgb).count();
        assert!(count([210, 40, 40]) > 500, "the warped curve is drawn");
        assert!(count([40, 90, 200]) > 500, "the unwarped curve is drawn");
        assert!(count([30, 150, 60]) > 100, "the target curve is drawn");
        // Text is drawn in black: captions, tick labels and legends.
        let dark = img
            .data
            .chunks(3)
            .filter(|p| p.iter().all(|&v| v < 60))
            .count();
        assert!(dark > 2000, "text and axes are drawn: {dark}");
    }
}
