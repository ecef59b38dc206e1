//! `photopose mesh ...`: mesh inspection.

use std::path::PathBuf;

use anyhow::Context;
use photopose_render::mesh::{LoadOptions, Units, load_mesh};
use serde::Serialize;

#[derive(clap::Subcommand)]
pub enum Command {
    /// Units, triangle count, bounding box, diameter, area, volume, centre of mass.
    ///
    /// Example: photopose mesh info part.stl --units in --json
    Info {
        /// The mesh (.stl, .obj, .ply, .gltf, .glb).
        file: PathBuf,
        /// The unit the file is drawn in (mm, cm, m, in); default: mm, or m for glTF.
        #[arg(long)]
        units: Option<Units>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Serialize)]
struct Info {
    file: String,
    #[serde(flatten)]
    report: photopose_render::mesh::LoadReport,
    materials: usize,
    textured: bool,
    #[serde(flatten)]
    props: photopose_render::MeshProperties,
}

pub fn run(cmd: Command) -> anyhow::Result<()> {
    match cmd {
        Command::Info { file, units, json } => {
            let (mesh, report) = load_mesh(&file, &LoadOptions { units, ..Default::default() })?;
            let props = mesh.properties();
            let info = Info {
                file: file.display().to_string(),
                materials: mesh.materials.len(),
                textured: mesh.uvs.is_some() && mesh.materials.iter().any(|m| m.base_color_texture.is_some()),
                report,
                props,
            };
            if json {
                return crate::print_json(&info);
            }
            let p = &info.props;
            let v3 = |v: [f64; 3]| format!("({:.4}, {:.4}, {:.4})", v[0], v[1], v[2]);
            println!("file        : {}", info.file);
            println!("format      : {:?}, read in {:?} (shown in mm)", info.report.format, info.report.units);
            println!("triangles   : {}", p.triangles);
            println!("vertices    : {} ({} distinct positions)", p.vertices, p.unique_positions);
            if info.report.degenerate_dropped > 0 {
                println!("dropped     : {} degenerate triangles", info.report.degenerate_dropped);
            }
            println!("bbox min    : {}", v3(p.bbox_min));
            println!("bbox max    : {}", v3(p.bbox_max));
            println!("size        : {}", v3(p.size));
            println!("diameter    : {:.4} mm", p.diameter);
            println!("area        : {:.4} mm^2", p.area);
            if p.closed {
                println!("closed      : yes{}", if p.inward { " (faces wind inwards)" } else { "" });
                println!("volume      : {:.4} mm^3", p.volume.unwrap_or(f64::NAN));
                println!("centre mass : {}", p.center_of_mass.map(v3).context("closed mesh without centre")?);
            } else {
                println!(
                    "closed      : no ({} boundary edges, {} non-manifold edges): no volume or centre of mass",
                    p.boundary_edges, p.bad_edges
                );
            }
            println!("materials   : {}{}", info.materials, if info.textured { " (textured)" } else { "" });
            Ok(())
        }
    }
}
