//! `photopose texture ...`: surface analysis.

use std::path::PathBuf;

use anyhow::Context;
use photopose_texture::Surface;
use photopose_texture::iso::{IsoParameters, parameters};
use photopose_texture::spectrum::{Peak, analyse};
use serde::Serialize;

#[derive(clap::Subcommand)]
pub enum Command {
    /// ISO 25178 parameters and the most prominent spatial frequencies of a measured surface,
    /// with a plot of its radially averaged spectrum.
    ///
    /// Example: photopose texture analyse sample-land.x3p --form 2 --plot psd.png --json
    Analyse {
        /// The surface (.x3p).
        surface: PathBuf,
        /// Form removal: degree of the least-squares polynomial (1 plane, 2 quadratic, 3 cubic).
        #[arg(long, default_value_t = 1)]
        form: usize,
        /// How many peaks to report at most.
        #[arg(long, default_value_t = 8)]
        peaks: usize,
        /// A peak must stand this many times above the spectrum's radial median.
        #[arg(long, default_value_t = 6.0)]
        prominence: f64,
        /// Write the radially averaged amplitude spectrum as a PNG plot.
        #[arg(long)]
        plot: Option<PathBuf>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Serialize)]
struct Report {
    file: String,
    nx: usize,
    ny: usize,
    pitch_mm: [f64; 2],
    valid_points: usize,
    form_order: usize,
    iso: IsoParameters,
    peaks: Vec<Peak>,
}

pub fn run(cmd: Command) -> anyhow::Result<()> {
    let Command::Analyse { surface, form, peaks, prominence, plot, json } = cmd;
    let s = Surface::load(&surface)?;
    let mut lev = s.clone();
    lev.remove_polynomial(form);
    let a = analyse(&s, form, peaks, prominence);
    let report = Report {
        file: surface.display().to_string(),
        nx: s.nx,
        ny: s.ny,
        pitch_mm: [s.dx_mm, s.dy_mm],
        valid_points: s.valid_points(),
        form_order: form,
        iso: parameters(&lev),
        peaks: a.peaks.clone(),
    };
    if let Some(p) = &plot {
        plot_radial(p, &a.radial).with_context(|| format!("{}: cannot write the plot", p.display()))?;
    }
    if json {
        return crate::print_json(&report);
    }
    let i = &report.iso;
    println!(
        "file   : {} ({} x {} points, pitch {} x {} mm, {} valid)",
        report.file, s.nx, s.ny, s.dx_mm, s.dy_mm, report.valid_points
    );
    println!("form   : polynomial of degree {form} removed");
    println!("Sa {:.4} um  Sq {:.4} um  Ssk {:.4}  Sku {:.4}", i.sa, i.sq, i.ssk, i.sku);
    println!("Sp {:.4} um  Sv {:.4} um  Sz {:.4} um  Sdq {:.5}", i.sp, i.sv, i.sz, i.sdq);
    println!(
        "{:>4} {:>12} {:>12} {:>12} {:>10} {:>12}",
        "#", "f (1/mm)", "fx (1/mm)", "fy (1/mm)", "angle", "amp (um)"
    );
    for (k, p) in report.peaks.iter().enumerate() {
        println!(
            "{:>4} {:>12.4} {:>12.4} {:>12.4} {:>10.2} {:>12.5}",
            k + 1,
            p.freq,
            p.fx,
            p.fy,
            p.orientation_deg,
            p.amplitude_um
        );
    }
    Ok(())
}

fn plot_radial(path: &std::path::Path, radial: &[(f64, f64)]) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let pts: Vec<(f64, f64)> =
        radial.iter().filter(|(f, a)| *f > 0.0 && *a > 0.0).map(|(f, a)| (f.log10(), a.log10())).collect();
    anyhow::ensure!(pts.len() >= 2, "the spectrum has fewer than two usable points");
    let (x0, x1) = pts.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| (lo.min(p.0), hi.max(p.0)));
    let (y0, y1) = pts.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| (lo.min(p.1), hi.max(p.1)));
    let tmp = photopose_render::output::temp_path(path).with_extension("png");
    {
        let root = BitMapBackend::new(&tmp, (800, 500)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption("Radially averaged amplitude spectrum", ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .x_desc("log10 spatial frequency (1/mm)")
            .y_desc("log10 amplitude per bin (um)")
            .draw()?;
        chart.draw_series(LineSeries::new(pts, &BLUE))?;
        root.present()?;
    }
    std::fs::rename(&tmp, path)?;
    Ok(())
}
