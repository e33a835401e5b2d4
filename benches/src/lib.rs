//! Benchmark helpers: the time-vs-error records of `bench-error` and their log-log plot.

use std::path::Path;

use plotters::prelude::*;

pub mod bvh_workload;

/// One measured configuration.
#[derive(Clone, Debug)]
pub struct ErrorRecord {
    /// Curve name, e.g. `volpath`, `raymarch step 1`, `mitsuba llvm_ad_rgb`.
    pub method: String,
    /// Samples per pixel.
    pub spp: u32,
    /// Ray-march step in voxels (0 when not applicable).
    pub step: f64,
    /// Render time only, seconds.
    pub render_s: f64,
    /// Load + render, seconds.
    pub total_s: f64,
    /// Root mean squared error against the reference.
    pub rmse: f64,
    /// relMSE against the reference (mean of (a-b)^2/(b^2+1e-2)).
    pub rel_mse: f64,
}

impl ErrorRecord {
    /// The CSV header matching [`ErrorRecord::csv_row`].
    pub const CSV_HEADER: &'static str = "method,spp,step,render_s,total_s,rmse,rel_mse,rel_mse_x_s";

    /// One CSV row; relMSE × render seconds is the inverse efficiency.
    pub fn csv_row(&self) -> String {
        format!(
            "{},{},{},{:.4},{:.4},{:.6e},{:.6e},{:.6e}",
            self.method,
            self.spp,
            self.step,
            self.render_s,
            self.total_s,
            self.rmse,
            self.rel_mse,
            self.rel_mse * self.render_s
        )
    }
}

/// Font for plot labels, embedded so plots need no system fonts.
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Draws relMSE against render seconds on log-log axes, one curve per method.
pub fn plot_error_vs_time(path: &Path, title: &str, records: &[ErrorRecord]) -> Result<(), Box<dyn std::error::Error>> {
    plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).map_err(|_| "font registration failed")?;
    let root = BitMapBackend::new(path, (900, 620)).into_drawing_area();
    root.fill(&WHITE)?;
    let finite: Vec<&ErrorRecord> = records
        .iter()
        .filter(|r| r.render_s > 0.0 && r.rel_mse > 0.0 && r.rel_mse.is_finite())
        .collect();
    if finite.is_empty() {
        return Err("nothing to plot".into());
    }
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, 0.0f64, f64::INFINITY, 0.0f64);
    for r in &finite {
        x0 = x0.min(r.render_s);
        x1 = x1.max(r.render_s);
        y0 = y0.min(r.rel_mse);
        y1 = y1.max(r.rel_mse);
    }
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(16)
        .x_label_area_size(44)
        .y_label_area_size(70)
        .build_cartesian_2d((x0 / 1.5..x1 * 1.5).log_scale(), (y0 / 1.5..y1 * 1.5).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("render time [s]")
        .y_desc("relMSE vs reference")
        .x_label_formatter(&|v| format!("{v:.2}"))
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .label_style(("sans-serif", 14))
        .draw()?;
    let mut methods: Vec<String> = Vec::new();
    for r in &finite {
        if !methods.contains(&r.method) {
            methods.push(r.method.clone());
        }
    }
    for (i, m) in methods.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let mut pts: Vec<(f64, f64)> = finite.iter().filter(|r| &r.method == m).map(|r| (r.render_s, r.rel_mse)).collect();
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        chart
            .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))?
            .label(m.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        chart.draw_series(pts.iter().map(|p| Circle::new(*p, 4, color.filled())))?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()?;
    root.present()?;
    Ok(())
}
