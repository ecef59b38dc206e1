//! `photopose doctor`: what GPU adapter and libtorch this machine gives photopose.

use anyhow::bail;
use serde::Serialize;

/// Arguments of `photopose doctor`.
#[derive(clap::Args)]
pub struct Args {
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    /// Print the input limits every reader checks (a Markdown table) and exit.
    #[arg(long)]
    limits: bool,
}

#[derive(Serialize)]
struct Report {
    gpu: Result<photopose_render::gpu::AdapterReport, String>,
    libtorch: Result<photopose_net::LibtorchInfo, String>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if args.limits {
        print!("{}", photopose_io::limits::markdown());
        return Ok(());
    }
    let gpu = photopose_render::gpu::GpuContext::new().map(|c| c.report()).map_err(|e| e.to_string());
    let libtorch = photopose_net::libtorch_info()
        .map_err(|e| format!("{e}. Run scripts/bootstrap.sh, or point LIBTORCH at a libtorch 2.13.0 and rebuild"));
    let report = Report { gpu, libtorch };
    if args.json {
        crate::print_json(&report)?;
    } else {
        match &report.gpu {
            Ok(a) => {
                println!("GPU adapter : {}", a.name);
                println!("  backend   : {}", a.backend);
                println!("  type      : {}", a.device_type);
                println!("  driver    : {} {}", a.driver, a.driver_info);
                println!(
                    "  software  : {}",
                    if a.software { "yes (software rasteriser on the CPU)" } else { "no (hardware GPU)" }
                );
            }
            Err(e) => println!("GPU adapter : MISSING: {e}"),
        }
        match &report.libtorch {
            Ok(t) => {
                println!("libtorch    : {}", t.version.as_deref().unwrap_or("unknown version"));
                println!("  location  : {}", t.library_dir.as_deref().unwrap_or("?"));
                println!("  threads   : {}", t.threads);
                println!("  CUDA      : {}", if t.cuda { "available" } else { "not available (CPU)" });
                println!("  oneDNN    : {}", if t.mkldnn { "yes" } else { "no" });
            }
            Err(e) => println!("libtorch    : MISSING: {e}"),
        }
    }
    match (&report.gpu, &report.libtorch) {
        (Ok(_), Ok(t)) => {
            if let Some(v) = &t.version
                && !v.starts_with("2.13.")
            {
                bail!("libtorch {v} found, but photopose is built for 2.13.0 (tch 0.26)");
            }
            Ok(())
        }
        (Err(e), _) => bail!("{e}"),
        (_, Err(e)) => bail!("{e}"),
    }
}
