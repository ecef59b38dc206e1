//! `photopose texture ...`: surface analysis and texture-map synthesis.

use std::path::PathBuf;

use anyhow::{Context, bail};
use photopose_texture::Surface;
use photopose_texture::formats::RasterOptions;
use photopose_texture::iso::{IsoParameters, SpatialParameters, parameters, spatial};
use photopose_texture::spectrum::{Peak, analyse};
use photopose_texture::synth::{SynthSpec, pbf_defaults_toml, synthesize_maps};
use serde::Serialize;

/// How to read surfaces that carry no sampling of their own (grids and images).
#[derive(clap::Args, Clone)]
pub struct RasterArgs {
    /// Pitch of an input grid or image, mm ("0.001", or "0.001,0.002" for x,y).
    #[arg(long)]
    input_pitch: Option<String>,
    /// Height of one stored unit of a grid or image, µm.
    #[arg(long, default_value_t = 1.0)]
    z_scale: f64,
    /// A stored value that marks a missing point.
    #[arg(long)]
    missing: Option<f64>,
}

impl RasterArgs {
    fn options(&self) -> anyhow::Result<RasterOptions> {
        let pitch_mm = match &self.input_pitch {
            None => None,
            Some(p) => {
                let v: Vec<f64> = p
                    .split(',')
                    .map(|x| x.trim().parse())
                    .collect::<Result<_, _>>()
                    .with_context(|| format!("--input-pitch `{p}`: expected mm, or x,y in mm"))?;
                match v.as_slice() {
                    [d] => Some((*d, *d)),
                    [x, y] => Some((*x, *y)),
                    _ => bail!("--input-pitch `{p}`: expected one or two numbers"),
                }
            }
        };
        Ok(RasterOptions { pitch_mm, z_scale_um: self.z_scale, missing: self.missing })
    }
}

#[derive(clap::Subcommand)]
pub enum Command {
    /// ISO 25178 parameters (height, Sdq, Sal, Str) and the most prominent spatial
    /// frequencies of a measured surface, with a plot of its radially averaged spectrum.
    ///
    /// Reads .x3p, .sur, .sdf; and .csv/.txt/.asc grids, 16-bit .png/.tif and .exr height
    /// maps with --input-pitch.
    ///
    /// Example: photopose texture analyse sample-land.x3p --form 2 --plot psd.png --json
    Analyse {
        /// The surface file.
        surface: PathBuf,
        #[command(flatten)]
        raster: RasterArgs,
        /// Form removal: degree of the least-squares polynomial (0 mean, 1 plane, 2 quadratic,
        /// 3 cubic).
        #[arg(long, default_value_t = 1, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(0..=3))]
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
    /// Synthesise tileable texture maps (height, normal, albedo, roughness; PNG and EXR)
    /// at physical scale, from a measured surface or from the parametric PBF Ti-64 model.
    ///
    /// --from keeps the measurement's prominent frequencies and height distribution and
    /// writes one set; --pbf writes up-skin, wall and down-skin sets for the renderer to
    /// blend by the surface normal against the build direction. The height map is
    /// SIZE x SIZE samples at PITCH mm; the maps are made at --texel mm (default: the pitch).
    ///
    /// Examples:
    ///   photopose texture synth --pbf --size 1024 --pitch 0.004 --texel 0.016 --out maps/
    ///   photopose texture synth --from sample-land.x3p --form 2 --size 2048 --out land/
    Synth {
        /// A measured surface to imitate.
        #[arg(long, conflicts_with = "pbf", required_unless_present_any = ["pbf", "print_defaults"])]
        from: Option<PathBuf>,
        /// Use the parametric PBF Ti-6Al-4V model (defaults from the literature).
        #[arg(long)]
        pbf: bool,
        /// With --pbf: a TOML file of model parameters per skin (`[up]`, `[wall]`, `[down]`),
        /// each overriding the defaults `--print-defaults` shows.
        #[arg(long, requires = "pbf")]
        pbf_config: Option<PathBuf>,
        /// Print the PBF model's default parameters as TOML and exit.
        #[arg(long)]
        print_defaults: bool,
        #[command(flatten)]
        raster: RasterArgs,
        /// With --from: form removal degree before the analysis (0 to 3).
        #[arg(long, default_value_t = 1, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(0..=3))]
        form: usize,
        /// Samples per side of the height map.
        #[arg(long, default_value_t = 1024)]
        size: usize,
        /// Pitch of the height map, mm per sample (default: the measurement's, or 0.004).
        #[arg(long)]
        pitch: Option<f64>,
        /// Texel size of the maps, mm (a whole multiple of the pitch).
        #[arg(long)]
        texel: Option<f64>,
        /// Seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output folder.
        #[arg(long, required_unless_present = "print_defaults")]
        out: Option<PathBuf>,
        /// Print a JSON summary.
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
    spatial: SpatialParameters,
    peaks: Vec<Peak>,
}

pub fn run(cmd: Command) -> anyhow::Result<()> {
    match cmd {
        Command::Analyse { surface, raster, form, peaks, prominence, plot, json } => {
            analyse_cmd(surface, &raster, form, peaks, prominence, plot, json)
        }
        Command::Synth { print_defaults: true, .. } => {
            print!("{}", pbf_defaults_toml());
            Ok(())
        }
        Command::Synth {
            from,
            pbf: _,
            pbf_config,
            print_defaults: _,
            raster,
            form,
            size,
            pitch,
            texel,
            seed,
            out,
            json,
        } => {
            let out = out.expect("clap requires --out");
            let spec = SynthSpec {
                from,
                raster: raster.options()?,
                pbf_config,
                form,
                size,
                pitch_mm: pitch,
                texel_mm: texel,
                seed,
            };
            let r = synthesize_maps(&spec, &out)?;
            if json {
                return crate::print_json(&r);
            }
            println!(
                "wrote {} : {} x {} maps at {} mm per texel (height map {} x {} at {} mm)",
                r.out, r.maps_size, r.maps_size, r.texel_mm, r.size, r.size, r.pitch_mm
            );
            for k in &r.skins {
                let str = k.spatial.str.map_or("-".to_string(), |v| format!("{v:.3}"));
                println!(
                    "  {:<5} Sa {:7.3} um  Sq {:7.3} um  Ssk {:6.3}  Sku {:6.3}  Sal {:.4} mm  Str {str}",
                    k.skin.name(),
                    k.iso.sa,
                    k.iso.sq,
                    k.iso.ssk,
                    k.iso.sku,
                    k.spatial.sal_mm
                );
            }
            Ok(())
        }
    }
}

fn analyse_cmd(
    surface: PathBuf,
    raster: &RasterArgs,
    form: usize,
    peaks: usize,
    prominence: f64,
    plot: Option<PathBuf>,
    json: bool,
) -> anyhow::Result<()> {
    let s = Surface::load_with(&surface, &raster.options()?)?;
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
        spatial: spatial(&lev, false, 0.2),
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
    let sp = &report.spatial;
    match sp.str {
        Some(v) => println!("Sal {:.5} mm  Str {v:.4}  lay {:.1} deg", sp.sal_mm, sp.lay_deg),
        None => {
            println!("Sal {:.5} mm  Str - (the ACF does not decay along the lay, {:.1} deg)", sp.sal_mm, sp.lay_deg)
        }
    }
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
    photopose_io::atomic::write_with(path, |tmp| -> anyhow::Result<()> {
        let root = BitMapBackend::new(tmp, (800, 500)).into_drawing_area();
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
        Ok(())
    })?;
    Ok(())
}
