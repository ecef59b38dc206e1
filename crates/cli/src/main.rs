//! `photopose`: the command-line tool, a thin layer over the photopose libraries.
//!
//! Exit codes: 0 success, 1 failure (bad input, failed check), 2 usage error (clap).

mod camera_cmd;
mod dataset_cmd;
mod demo;
mod doctor;
mod mesh_cmd;
mod net_cmd;
mod pose_arg;
mod refine_cmd;
mod render_cmd;
mod texture_cmd;

use std::process::ExitCode;

use clap::{CommandFactory, Parser, Subcommand};

/// Pose estimation of CAD parts from a single photograph: calibrated synthetic rendering,
/// PBF surface textures, dataset generation and CNN pose regression.
#[derive(Parser)]
#[command(name = "photopose", version, about, propagate_version = true)]
struct Cli {
    /// More log output (-v debug, -vv trace). `RUST_LOG` overrides.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    verbose: u8,
    /// Only errors.
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Check the GPU adapter and libtorch this machine will use.
    ///
    /// Example: photopose doctor --json
    Doctor(doctor::Args),
    /// Inspect CAD meshes.
    #[command(subcommand)]
    Mesh(mesh_cmd::Command),
    /// Inspect, convert and check camera calibrations.
    #[command(subcommand)]
    Camera(camera_cmd::Command),
    /// Render one frame of a mesh as the calibrated camera sees it: colour, depth, masks.
    ///
    /// Example: photopose render --mesh part.stl --camera calib.yml --pose pose.json --out img.png --depth d.exr
    Render(render_cmd::Args),
    /// Analyse measured surfaces (ISO 25178 parameters, prominent spatial frequencies).
    #[command(subcommand)]
    Texture(texture_cmd::Command),
    /// Datasets: generate labelled images on the rig, verify, export to BOP, preview.
    #[command(subcommand)]
    Dataset(dataset_cmd::Command),
    /// The whole pipeline on bundled defaults: dataset, training, evaluation, report.
    Demo(demo::Args),
    /// Train a pose network on a dataset (resumable; early stopping; logs and curves).
    Train(net_cmd::TrainArgs),
    /// Evaluate a model on a dataset: MAE, rotation/translation errors, ADD(-S), recalls.
    Eval(net_cmd::EvalArgs),
    /// Predict poses in photographs, optionally drawing overlays.
    Predict(net_cmd::PredictArgs),
    /// Refine a pose against a photograph (CAD contour alignment through the calibrated lens).
    ///
    /// Example: photopose refine --mesh part.stl --camera calib.yml --pose guess.json photo.png
    Refine(refine_cmd::Args),
    /// Train the ten networks of the paper's Table 1 and tabulate them.
    Sweep(net_cmd::SweepArgs),
    /// Evaluate a model on its in-domain test set and on shifted ones, side by side.
    Robustness(net_cmd::RobustnessArgs),
    /// Print shell completions.
    ///
    /// Example: photopose completions bash > /etc/bash_completion.d/photopose
    Completions {
        /// The shell.
        shell: clap_complete::Shell,
    },
}

fn init_logging(verbose: u8, quiet: bool) {
    use tracing_subscriber::EnvFilter;
    let default = match (quiet, verbose) {
        (true, _) => "error",
        (_, 0) => "info",
        (_, 1) => "debug",
        _ => "trace",
    };
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default));
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_target(false).init();
}

fn main() -> ExitCode {
    if std::env::var_os("NODEVICE_SELECT").is_none() {
        // Mesa's device-select layer complains about XDG_RUNTIME_DIR on headless machines.
        // SAFETY: no other thread exists yet.
        unsafe { std::env::set_var("NODEVICE_SELECT", "1") };
    }
    let cli = Cli::parse();
    init_logging(cli.verbose, cli.quiet);
    let result = match cli.command {
        Command::Doctor(a) => doctor::run(a),
        Command::Mesh(c) => mesh_cmd::run(c),
        Command::Camera(c) => camera_cmd::run(c),
        Command::Render(a) => render_cmd::run(a),
        Command::Texture(c) => texture_cmd::run(c),
        Command::Dataset(c) => dataset_cmd::run(c),
        Command::Demo(a) => demo::run(a),
        Command::Train(a) => net_cmd::run_train(a),
        Command::Eval(a) => net_cmd::run_eval(a),
        Command::Predict(a) => net_cmd::run_predict(a),
        Command::Sweep(a) => net_cmd::run_sweep(a),
        Command::Robustness(a) => net_cmd::run_robustness(a),
        Command::Refine(a) => refine_cmd::run(a),
        Command::Completions { shell } => {
            clap_complete::generate(shell, &mut Cli::command(), "photopose", &mut std::io::stdout());
            Ok(())
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Print a value as pretty JSON on stdout.
pub(crate) fn print_json<T: serde::Serialize>(v: &T) -> anyhow::Result<()> {
    println!("{}", serde_json::to_string_pretty(v)?);
    Ok(())
}

#[cfg(test)]
mod tests {
    /// clap's own consistency checks (unique names, valid requirements) on every subcommand.
    #[test]
    fn cli_definition_is_consistent() {
        use clap::CommandFactory;
        super::Cli::command().debug_assert();
    }
}
