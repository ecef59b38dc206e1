//! `photopose demo`: flags, progress and the closing summary over
//! [`photopose_pipeline::demo`].

use std::path::PathBuf;

use photopose_pipeline::demo::{DemoEvent, DemoLook, DemoPlan};

/// `--look`, as [`DemoLook`].
#[derive(Clone, Copy, clap::ValueEnum)]
enum Look {
    Default,
    BackgroundAndLights,
    Recommended,
}

/// Arguments of `photopose demo`.
#[derive(clap::Args)]
#[command(after_help = "\
Stages: 1 dataset (the four bundled artefacts on the default rig; --quick: the pyramid,
its background, stage and lights randomised; see --look), 2 training (the paper's
network 3: simple blocks, one dense layer, Adam), 3 evaluation on the validation split and on
a held-out test set rendered with another seed, 4 report. About 4 minutes on 2 cores;
--quick about 3. Rerunning resumes where it stopped.

Example:
  photopose demo --out demo && xdg-open demo/report.html")]
pub struct Args {
    /// Output folder.
    #[arg(long, default_value = "photopose-demo")]
    out: PathBuf,
    /// A smaller, faster run: the pyramid only, 64 px input, 2,000 images with the
    /// background, stage and lights randomised.
    #[arg(long)]
    quick: bool,
    /// The training images' look: `default` (the default rig's), `background-and-lights`
    /// (those randomised; the quick demo's default) or `recommended` (`photopose dataset rig
    /// --randomise`; the full demo's 400 images per artefact are too few for it,
    /// docs/robustness.md). The test set keeps the default rig's look.
    #[arg(long, value_enum)]
    look: Option<Look>,
    /// The same as `--look recommended`.
    #[arg(long, conflicts_with = "look")]
    randomise: bool,
    /// Override the samples per artefact (for tests).
    #[arg(long, hide = true)]
    count: Option<u64>,
    /// Override the epoch budget (for tests).
    #[arg(long, hide = true)]
    epochs: Option<usize>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let mut plan = if a.quick { DemoPlan::quick() } else { DemoPlan::full() };
    if let Some(c) = a.count {
        plan = plan.with_count(c);
    }
    if let Some(e) = a.epochs {
        plan.epochs = e;
    }
    if a.randomise {
        plan.look = DemoLook::Recommended;
    }
    if let Some(look) = a.look {
        plan.look = match look {
            Look::Default => DemoLook::Default,
            Look::BackgroundAndLights => DemoLook::BackgroundAndLights,
            Look::Recommended => DemoLook::Recommended,
        };
    }
    let render_bar = indicatif::ProgressBar::new(0);
    render_bar.set_style(
        indicatif::ProgressStyle::with_template("  {bar:40} {pos}/{len} images, {per_sec}, ETA {eta}")
            .expect("template"),
    );
    let train_bar = crate::net_cmd::TrainBar::new(false);
    let r = photopose_pipeline::demo::run(&plan, &a.out, &|e| match e {
        DemoEvent::Stage { n, what } => eprintln!("[{n}/4] {what}"),
        DemoEvent::Rendering { done, total } => {
            render_bar.set_length(total);
            render_bar.set_position(done);
        }
        DemoEvent::Rendered { dir, report: r } => {
            render_bar.finish_and_clear();
            render_bar.reset();
            eprintln!("  {}: {} rendered, {} already there ({:.0} s)", dir.display(), r.rendered, r.skipped, r.seconds);
        }
        DemoEvent::Training(p) => train_bar.show(p),
    })?;
    train_bar.finish();
    println!(
        "{}: test MAE {:.4} (mean baseline {:.4}), rotation {:.1} deg, translation {:.1} mm; open {}",
        a.out.display(),
        r.test.mae_norm_mean,
        r.test.baseline_mae_norm_mean,
        r.test.rotation_error_deg[0],
        r.test.translation_error_mm[0],
        a.out.join("report.html").display()
    );
    Ok(())
}
