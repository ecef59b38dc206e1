//! `photopose train | eval | predict | sweep`: the networks.

use std::path::{Path, PathBuf};

use anyhow::Context;
use photopose_dataset::loader::CachedDataset;
use photopose_dataset::store::Split;
use photopose_net::Predictor;
use photopose_net::config::{Augment, LrSchedule, RunConfig};
use photopose_net::log::TrainReport;
use photopose_net::model::{Head, InputTransform};
use photopose_net::sweep::{TABLE1, sweep, tables};
use photopose_net::train::{Progress, train_run};
use serde::Serialize;

/// Flags shared by train and sweep that override the config.
#[derive(clap::Args, Clone, Default)]
pub struct Overrides {
    /// Network input, WIDTHxHEIGHT.
    #[arg(long)]
    input: Option<String>,
    /// Grey input (one channel).
    #[arg(long)]
    grey: bool,
    /// Rotation head: euler (the paper's) or sixd.
    #[arg(long, value_enum)]
    head: Option<HeadArg>,
    /// At most this many epochs.
    #[arg(long)]
    epochs: Option<usize>,
    /// Early-stopping patience, epochs.
    #[arg(long)]
    patience: Option<usize>,
    /// Seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Learning rate.
    #[arg(long)]
    lr: Option<f64>,
    /// Learning-rate schedule: `constant`, or `cosine` (annealed from --lr to nearly 0 over
    /// --epochs; on the paper protocol it lowered the training loss, not the test error:
    /// docs/robustness.md).
    #[arg(long, value_enum)]
    lr_schedule: Option<LrScheduleArg>,
    /// Batch size.
    #[arg(long)]
    batch: Option<usize>,
    /// libtorch threads.
    #[arg(long)]
    threads: Option<i32>,
    /// Training-time augmentation: `default` (brightness, contrast, noise) or
    /// `photometric` (also per-channel gain, tone curve and a smooth illumination field:
    /// lower error on other lighting and on Cycles renders, docs/robustness.md).
    #[arg(long, value_enum)]
    augment: Option<AugmentArg>,
    /// Share of the training images mirrored left-right, their translation targets with them
    /// and their rotation left out of the loss (`train.augment.mirror`; applied after
    /// --augment): the translation then does not lean towards the lit side.
    #[arg(long)]
    mirror: Option<f64>,
    /// Share mirrored upside down in the same way (`train.augment.flip`).
    #[arg(long)]
    flip: Option<f64>,
    /// Mirror in the first N epochs only (`train.augment.mirror_epochs`): the later ones
    /// train the rotation on every input.
    #[arg(long, value_name = "N")]
    mirror_epochs: Option<usize>,
    /// A fixed transform of the input before the network: `none`, or `log-gradient` (the
    /// edges of the log grey level, one channel: a crop network's error on Cycles renders a
    /// fifth lower, docs/robustness.md).
    #[arg(long, value_enum)]
    input_transform: Option<InputTransformArg>,
    /// Validate and keep an exponential moving average of the weights, with this decay per
    /// optimiser step (`train.ema_decay`; for example 0.999: about the last 1,000 steps).
    #[arg(long, value_name = "DECAY")]
    ema_decay: Option<f64>,
}

/// `--input-transform`.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum InputTransformArg {
    /// The image as it is.
    None,
    /// Gradient magnitude of the log grey level.
    LogGradient,
}

/// `--lr-schedule`.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LrScheduleArg {
    /// The learning rate throughout.
    Constant,
    /// Cosine annealing over the epochs.
    Cosine,
}

/// `--augment`.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AugmentArg {
    /// Brightness and contrast +-20 %, noise 0.02.
    Default,
    /// The default plus per-channel gain, tone curve and illumination field.
    Photometric,
}

fn parse_size(s: &str) -> anyhow::Result<(u32, u32)> {
    let (w, h) = s.split_once('x').with_context(|| format!("`{s}`: expected WIDTHxHEIGHT, e.g. 128x128"))?;
    Ok((w.parse()?, h.parse()?))
}

/// `--head`.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum HeadArg {
    /// The paper's six values.
    Euler,
    /// Translation and the 6D rotation.
    Sixd,
}

/// `--split` of `eval`.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SplitArg {
    /// The dataset's validation split.
    Val,
    /// Every sample (a held-out dataset).
    All,
}

impl Overrides {
    fn apply(&self, c: &mut RunConfig) -> anyhow::Result<()> {
        if let Some(s) = &self.input {
            let (w, h) = parse_size(s)?;
            c.model.input.width = w;
            c.model.input.height = h;
        }
        if self.grey {
            c.model.input.channels = 1;
        }
        if let Some(h) = self.head {
            c.model.head = match h {
                HeadArg::Euler => Head::Euler,
                HeadArg::Sixd => Head::SixD,
            };
        }
        if let Some(e) = self.epochs {
            c.train.max_epochs = e;
        }
        if let Some(p) = self.patience {
            c.train.patience = p;
        }
        if let Some(s) = self.seed {
            c.train.seed = s;
        }
        if let Some(l) = self.lr {
            c.train.lr = l;
        }
        if let Some(k) = self.lr_schedule {
            c.train.lr_schedule = match k {
                LrScheduleArg::Constant => LrSchedule::Constant,
                LrScheduleArg::Cosine => LrSchedule::Cosine,
            };
        }
        if let Some(b) = self.batch {
            c.train.batch = b;
        }
        if let Some(t) = self.threads {
            c.train.threads = t;
        }
        if let Some(a) = self.augment {
            c.train.augment = match a {
                AugmentArg::Default => Augment::default(),
                AugmentArg::Photometric => Augment::photometric(),
            };
        }
        if let Some(m) = self.mirror {
            c.train.augment.mirror = m;
        }
        if let Some(f) = self.flip {
            c.train.augment.flip = f;
        }
        if let Some(n) = self.mirror_epochs {
            c.train.augment.mirror_epochs = Some(n);
        }
        if let Some(d) = self.ema_decay {
            c.train.ema_decay = d;
        }
        if let Some(t) = self.input_transform {
            c.model.input_transform = match t {
                InputTransformArg::None => InputTransform::None,
                InputTransformArg::LogGradient => InputTransform::LogGradient,
            };
        }
        Ok(())
    }
}

fn load_config(path: Option<&PathBuf>) -> anyhow::Result<RunConfig> {
    Ok(match path {
        None => RunConfig::default(),
        Some(p) => RunConfig::load(p)?,
    })
}

/// Train one configuration with a progress bar; returns the report.
fn train_one(
    data_dir: &Path,
    data: &CachedDataset,
    cfg: &RunConfig,
    out: &Path,
    quiet: bool,
) -> anyhow::Result<TrainReport> {
    let bar = TrainBar::new(quiet);
    let r = train_run(data_dir, data, cfg, out, &mut |p| bar.show(p))?;
    bar.finish();
    Ok(r)
}

/// A progress bar over a run's batches, with a line per epoch.
pub(crate) struct TrainBar {
    bar: indicatif::ProgressBar,
    quiet: bool,
}

impl TrainBar {
    pub(crate) fn new(quiet: bool) -> Self {
        let bar = indicatif::ProgressBar::new(0);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} epoch {msg} {bar:30} {pos}/{len} batches, {per_sec}, ETA {eta}",
            )
            .expect("template"),
        );
        if quiet {
            bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
        }
        Self { bar, quiet }
    }

    pub(crate) fn show(&self, p: Progress) {
        match p {
            Progress::Batch { epoch, batch, batches, loss } => {
                self.bar.set_length(batches as u64);
                self.bar.set_position(batch as u64);
                self.bar.set_message(format!("{epoch} loss {loss:.4}"));
            }
            Progress::Epoch(e) if !self.quiet => self.bar.suspend(|| {
                eprintln!(
                    "epoch {:3}  train {:.5}  val {:.5}  MAE {:.4}  ({:.1} s, {:.1} img/s)",
                    e.epoch, e.train_loss, e.val_loss, e.mae_norm_mean, e.seconds, e.train_images_per_s
                )
            }),
            Progress::Epoch(_) => {}
        }
    }

    pub(crate) fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// Arguments of `photopose train`.
#[derive(clap::Args)]
#[command(after_help = "\
Example:
  photopose train --data data/pyramid --out runs/net3 --input 128x128
  photopose train --print-defaults > net.toml   # edit, then --config net.toml")]
pub struct TrainArgs {
    /// Dataset folder (from `photopose dataset generate`).
    #[arg(long, required_unless_present = "print_defaults")]
    data: Option<PathBuf>,
    /// Output folder (bundle/, last/, log.jsonl, log.csv, curves.png); rerun to resume.
    #[arg(long, required_unless_present = "print_defaults")]
    out: Option<PathBuf>,
    /// Training config (TOML with [model] and [train]).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Print the default config and exit.
    #[arg(long)]
    print_defaults: bool,
    #[command(flatten)]
    overrides: Overrides,
    /// Train an object-centred crop network: it sees a square crop around the part that
    /// this whole-image bundle locates (copied into the new bundle as `locator/`); give a
    /// square --input.
    #[arg(long)]
    locator: Option<PathBuf>,
    /// The crop's side in mm at the part's depth (default: 2.2 times the farthest vertex
    /// of the dataset's artefacts from their origin). Needs --locator.
    #[arg(long, requires = "locator")]
    crop_extent: Option<f64>,
    /// A crop network (6D head): record in its bundle that predictions average its
    /// rotation over its crop and four crops shifted by this fraction of the side (in (0,
    /// 0.25], for example 0.03; `predict --rotation-shift` overrides it). Needs --locator.
    #[arg(long, value_name = "FRACTION", requires = "locator")]
    rotation_shift: Option<f64>,
    /// A crop network: record in its bundle that predictions read this many more crops,
    /// each centred on the previous one's estimate (at most 3; `predict --recrop`
    /// overrides it). Needs --locator.
    #[arg(long, value_name = "N", requires = "locator")]
    recrop: Option<u32>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run_train(a: TrainArgs) -> anyhow::Result<()> {
    if a.print_defaults {
        print!("{}", toml::to_string_pretty(&RunConfig::default())?);
        return Ok(());
    }
    let (data_dir, out) = (a.data.expect("clap"), a.out.expect("clap"));
    let mut cfg = load_config(a.config.as_ref())?;
    a.overrides.apply(&mut cfg)?;
    if let Some(loc) = &a.locator {
        let c = photopose_net::bundle::crop_config_for(&data_dir, loc, a.crop_extent, cfg.model.crop);
        cfg.model.crop = Some(match c {
            Err(photopose_net::NetError::Invalid(e)) if e.field == "extent_mm" => anyhow::bail!("--crop-extent: {e}"),
            c => c?,
        });
    }
    cfg.model.validate()?;
    if let Some(d) = a.rotation_shift {
        photopose_net::bundle::check_rotation_shift(&cfg.model, d)
            .map_err(|e| anyhow::anyhow!("--rotation-shift: {e}"))?;
    }
    if let Some(n) = a.recrop {
        photopose_net::bundle::check_recrop(&cfg.model, n).map_err(|e| anyhow::anyhow!("--recrop: {e}"))?;
    }
    let data = CachedDataset::load_with(&data_dir, cfg.model.input, cfg.model.crop)?;
    let r = train_one(&data_dir, &data, &cfg, &out, a.json)?;
    match (&a.locator, cfg.model.crop) {
        (Some(loc), _) => {
            photopose_net::bundle::attach_locator(&out.join("bundle"), loc)?;
            if a.rotation_shift.is_some() || a.recrop.is_some() {
                photopose_net::bundle::set_read_defaults(&out.join("bundle"), a.rotation_shift, a.recrop)?;
            }
        }
        (None, Some(_)) => eprintln!(
            "{}: a crop network: attach its locator by running this again with --locator",
            out.join("bundle").display()
        ),
        (None, None) => {}
    }
    if a.json {
        return crate::print_json(&r);
    }
    println!(
        "{}: {} parameters, {} epochs{}, best epoch {}: val loss {:.5}, MAE {:.4} (normalised); {:.2} mm, {:.2} deg yaw",
        out.display(),
        r.parameters,
        r.epochs,
        if r.early_stopped { " (early stop)" } else { "" },
        r.best_epoch,
        r.best.val_loss,
        r.best.mae_norm_mean,
        r.best.mae_phys[..3].iter().sum::<f64>() / 3.0,
        r.best.mae_phys[5]
    );
    if r.translation_shift != [0.0; 3] {
        let [x, y, z] = r.translation_shift;
        println!("  translation outputs calibrated on the validation images: {x:+.4} {y:+.4} {z:+.4} added");
    }
    Ok(())
}

/// Arguments of `photopose eval`.
#[derive(clap::Args)]
#[command(after_help = "Example:\n  photopose eval --model runs/net3/bundle --data data/pyramid --out runs/net3/eval")]
pub struct EvalArgs {
    /// Model bundle folder.
    #[arg(long)]
    model: PathBuf,
    /// Dataset folder.
    #[arg(long)]
    data: PathBuf,
    /// Which samples: the dataset's validation split, or all (a held-out dataset).
    #[arg(long, value_enum, default_value_t = SplitArg::Val)]
    split: SplitArg,
    /// Folder for report.json, report.md and results.csv (BOP).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// Also refine every prediction against its full-resolution image and tabulate the
    /// errors before (network) and after (refined) side by side (into --out too).
    #[arg(long)]
    refine: bool,
    #[command(flatten)]
    load: LoadArgs,
}

pub fn run_eval(a: EvalArgs) -> anyhow::Result<()> {
    let p = a.load.load(&a.model, photopose_net::Precision::F32)?;
    let split = match a.split {
        SplitArg::Val => Some(Split::Val),
        SplitArg::All => None,
    };
    let data = photopose_net::eval::load_for(&p, &a.data)?;
    let (r, preds) = photopose_net::eval::evaluate(&p, &data, &a.data, split, None)?;
    if let Some(out) = &a.out {
        std::fs::create_dir_all(out)?;
        let w = |name: &str, b: &[u8]| photopose_dataset::store::write_atomic(&out.join(name), b);
        w("report.json", &serde_json::to_vec_pretty(&r)?)?;
        w("report.md", photopose_net::eval::markdown(&r, &format!("Evaluation of {}", a.model.display())).as_bytes())?;
        w("results.csv", photopose_net::eval::bop_csv(&data, &preds).as_bytes())?;
    }
    let refined = if a.refine {
        let (cases, results) =
            photopose_pipeline::refined::refine_predictions(&a.data, &preds, &photopose_refine::Options::default())?;
        if let Some(out) = &a.out {
            photopose_refine::eval::write_report(&out.join("refine"), &cases, &results, true)?;
        }
        Some(results)
    } else {
        None
    };
    if a.json {
        let mut v = serde_json::to_value(&r)?;
        if let Some(results) = &refined {
            v["refined"] = serde_json::to_value(results)?;
        }
        return crate::print_json(&v);
    }
    print!(
        "{}",
        photopose_net::eval::markdown(&r, &format!("Evaluation of {} on {}", a.model.display(), a.data.display()))
    );
    if let Some(results) = &refined {
        println!("\n## Refinement of the network's predictions\n");
        println!("{}", photopose_refine::eval::table(results));
    }
    Ok(())
}

/// Arguments of `photopose predict`.
#[derive(clap::Args)]
#[command(after_help = "\
Prints one JSON object per image: cam_from_model (R row-major, t mm), the six values and
the time. Without --camera an image must have the training camera's field of view (it is
resized to the network input; another aspect is refused). With --camera, the calibration of
the photographs (any size, aspect, focal length or lens), each is resampled into the
training camera's geometry first.

Example:
  photopose predict --model runs/net3/bundle photo.png --overlay photo_pose.png")]
pub struct PredictArgs {
    /// Model bundle folder.
    #[arg(long)]
    model: PathBuf,
    /// Images.
    #[arg(required = true)]
    images: Vec<PathBuf>,
    /// Draw the CAD outline at the predicted (with --refine: refined) pose, the centre of
    /// mass and the axes (one image: this file; several: a folder).
    #[arg(long)]
    overlay: Option<PathBuf>,
    /// A dataset label (labels/ID.json) of the image: the true pose is drawn too.
    #[arg(long)]
    label: Option<PathBuf>,
    /// Which of the bundle's artefacts the image shows (default: the first).
    #[arg(long)]
    artefact: Option<String>,
    /// The calibration of the images (any format photopose reads), when they do not come
    /// from the training camera.
    #[arg(long)]
    camera: Option<PathBuf>,
    /// Refine each prediction against the image (CAD contour alignment through the bundle's
    /// calibrated camera); the JSON gets a `refined` object.
    #[arg(long)]
    refine: bool,
    /// Arithmetic: f32 (as trained) or bf16 (faster on CPUs with AMX/AVX-512-BF16, outputs
    /// within about 1e-3 normalised).
    #[arg(long, value_enum, default_value = "f32")]
    precision: PrecisionArg,
    #[command(flatten)]
    load: LoadArgs,
}

/// How a bundle is loaded for eval, robustness and predict.
#[derive(clap::Args)]
pub struct LoadArgs {
    /// The translation averaged with that of the input's mirror image (a crop network's
    /// crop, a whole-image network's image), read back through the mirror: on or off
    /// (default: on where the network was trained on mirrored inputs, `train --mirror`).
    #[arg(long, value_enum)]
    mirror_average: Option<OnOff>,
    /// A crop network's rotation averaged over its crop and four crops shifted by this
    /// fraction of the crop's side (in (0, 0.25], for example 0.03; 6D rotation head only;
    /// four more crops through the network; 0: the centred crop alone). Default: what the
    /// bundle records (`train --rotation-shift`), else none.
    #[arg(long, value_name = "FRACTION")]
    rotation_shift: Option<f64>,
    /// A crop network reads this many more crops, each centred on (and scaled by the depth
    /// of) the previous crop's estimate, and returns the last one's pose (at most 3; 0: the
    /// locator's crop alone). Default: what the bundle records (`train --recrop`), else 0.
    #[arg(long, value_name = "N")]
    recrop: Option<u32>,
}

impl LoadArgs {
    /// The bundle in `model` at `precision`.
    fn load(&self, model: &Path, precision: photopose_net::Precision) -> anyhow::Result<Predictor> {
        let mirror_average = self.mirror_average.map(|m| matches!(m, OnOff::On));
        let (rotation_shift, recrop) = (self.rotation_shift, self.recrop);
        let opts = photopose_net::PredictorOptions { precision, mirror_average, rotation_shift, recrop };
        Ok(Predictor::load_with(model, opts)?)
    }
}

/// A switch's two values.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum OnOff {
    On,
    Off,
}

/// `--precision` values.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum PrecisionArg {
    F32,
    Bf16,
}

#[derive(Serialize)]
struct PredictOut {
    image: String,
    cam_from_model: photopose_render::pose::Isometry3,
    six: photopose_dataset::sample::SixDof,
    normalised: [f64; 6],
    ms: f64,
    /// Whether the translation is the average with the input's mirror image's.
    mirror_average: bool,
    /// The crop shift a crop network's rotation was averaged over, if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    rotation_shift: Option<f64>,
    /// How many more crops a crop network read around its own estimate, if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    recrop: Option<u32>,
    /// A crop network's crop in the photograph and the crop camera's K (row-major, at the
    /// network's input size).
    #[serde(skip_serializing_if = "Option::is_none")]
    crop: Option<CropOut>,
    #[serde(skip_serializing_if = "Option::is_none")]
    refined: Option<photopose_refine::Refined>,
}

#[derive(serde::Serialize)]
struct CropOut {
    #[serde(flatten)]
    crop: photopose_dataset::crop::CropBox,
    input: u32,
    k: [f64; 9],
}

pub fn run_predict(a: PredictArgs) -> anyhow::Result<()> {
    let precision = match a.precision {
        PrecisionArg::F32 => photopose_net::Precision::F32,
        PrecisionArg::Bf16 => photopose_net::Precision::Bf16,
    };
    let p = a.load.load(&a.model, precision)?;
    let meta = p.meta().clone();
    let truth = match &a.label {
        Some(l) => {
            let t = std::fs::read_to_string(l).with_context(|| format!("{}: cannot read", l.display()))?;
            let lab: photopose_dataset::store::Label =
                serde_json::from_str(&t).with_context(|| format!("{}: not a photopose label", l.display()))?;
            Some(lab.cam_from_model)
        }
        None => None,
    };
    let art = match &a.artefact {
        Some(n) => meta
            .artefacts
            .iter()
            .position(|x| x == n)
            .with_context(|| format!("--artefact `{n}`: the bundle knows {:?}", meta.artefacts))?,
        None => 0,
    };
    let mesh_path = a.model.join(&meta.artefact_files[art]);
    let photo_camera = match &a.camera {
        Some(c) => Some(photopose_render::camera::load_camera(c)?),
        None => None,
    };
    let mut refiner: Option<photopose_refine::Refiner> = None;
    for (k, path) in a.images.iter().enumerate() {
        let img = image::open(path).with_context(|| format!("{}: cannot read the image", path.display()))?;
        let (pr, cam) = match &photo_camera {
            Some(c) => (p.predict_calibrated(&img, c).with_context(|| path.display().to_string())?, *c),
            None => (p.predict(&img)?, meta.camera.clone().into_camera()?.scaled(img.width(), img.height())?),
        };
        let refined = if a.refine {
            if refiner.as_ref().is_none_or(|r| *r.camera() != cam) {
                let (mesh, _) = photopose_render::mesh::load_mesh(&mesh_path, &Default::default())?;
                refiner = Some(photopose_refine::Refiner::new(&mesh, cam, Default::default())?);
            }
            let r = refiner.as_ref().expect("built above");
            Some(r.refine(&img.to_rgb8(), &pr.cam_from_model).with_context(|| path.display().to_string())?)
        } else {
            None
        };
        let drawn = refined.as_ref().map_or(pr.cam_from_model, |r| r.cam_from_model);
        println!(
            "{}",
            serde_json::to_string(&PredictOut {
                image: path.display().to_string(),
                cam_from_model: pr.cam_from_model,
                six: pr.six,
                normalised: pr.normalised,
                ms: pr.seconds * 1000.0,
                mirror_average: p.mirror_average(),
                rotation_shift: p.rotation_shift(),
                recrop: Some(p.recrop()).filter(|&n| n > 0),
                crop: match pr.crop {
                    Some(b) => {
                        let input = meta.model.input.width;
                        let k = b.camera(&cam, input)?.k_row_major();
                        Some(CropOut { crop: b, input, k })
                    }
                    None => None,
                },
                refined,
            })?
        );
        if let Some(o) = &a.overlay {
            let out = if a.images.len() == 1 {
                o.clone()
            } else {
                o.join(format!("{}_pose.png", path.file_stem().map(|s| s.to_string_lossy()).unwrap_or_default()))
            };
            let (mesh, _) = photopose_render::mesh::load_mesh(&mesh_path, &Default::default())?;
            let outline = photopose_net::overlay::PartOutline::new(&mesh);
            outline.draw(&img, &cam, &drawn, truth.as_ref().filter(|_| k == 0), &out)?;
        }
    }
    Ok(())
}

/// Arguments of `photopose sweep`.
#[derive(clap::Args)]
#[command(after_help = "\
Trains the ten configurations of the paper's Table 1 on one dataset and writes sweep.md and
sweep.csv (dense layers, learning rate, optimiser, block, batch, model loss, prediction MAE,
epochs, seconds per epoch). Each network trains into OUT/netN and resumes if rerun.
Without --config the input is 96x96 and at most 20 epochs per network (about 40 minutes
for 2,250 images here); the table's columns override the rest.

Example:
  photopose sweep --data data/pyramid --out runs/sweep --input 96x96 --epochs 12")]
pub struct SweepArgs {
    /// Dataset folder.
    #[arg(long)]
    data: PathBuf,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Base config (TOML); the table's columns override it.
    #[arg(long)]
    config: Option<PathBuf>,
    #[command(flatten)]
    overrides: Overrides,
    /// Only these networks (1-10, comma separated).
    #[arg(long)]
    only: Option<String>,
}

pub fn run_sweep(a: SweepArgs) -> anyhow::Result<()> {
    let mut base = load_config(a.config.as_ref())?;
    if a.config.is_none() {
        // Sized so that the ten networks on 2,250 images finish within an hour on 2 cores.
        base.model.input.width = 96;
        base.model.input.height = 96;
        base.train.max_epochs = 20;
    }
    a.overrides.apply(&mut base)?;
    let only: Vec<usize> = match &a.only {
        Some(s) => s.split(',').map(|x| x.trim().parse()).collect::<Result<_, _>>().context("--only: numbers 1-10")?,
        None => (1..=10).collect(),
    };
    let data = CachedDataset::load(&a.data, base.model.input)?;
    let bar = TrainBar::new(false);
    let mut current = 0;
    let rows = sweep(&a.data, &data, &base, &only, &a.out, &mut |n, p| {
        if n != current {
            current = n;
            let (dense, lr, opt, block, batch) = TABLE1[n - 1];
            bar.bar.suspend(|| eprintln!("network {n}: {dense} dense, lr {lr}, {opt:?}, {block:?}, batch {batch}"));
        }
        bar.show(p)
    })?;
    bar.finish();
    print!("{}", tables(&rows).0);
    Ok(())
}

/// Arguments of `photopose robustness`.
#[derive(clap::Args)]
#[command(after_help = "\
Evaluates every sample of each test set (each a photopose dataset) and prints one row per
set: MAE (normalised), its ratio to the in-domain MAE, the constant baseline (predicting
the in-domain set's mean label), and the mean rotation and translation errors. With
--refine, each prediction is refined against its image and the row adds the final pose's
errors: what a shifted look costs the whole pipeline.

Example:
  photopose robustness --model runs/net3/bundle --data test --shifted 'light background=test_light' \\
      --shifted cycles=test_cycles --out runs/net3/robustness")]
pub struct RobustnessArgs {
    /// Model bundle folder.
    #[arg(long)]
    model: PathBuf,
    /// The in-domain test set (rendered like the training set, another seed).
    #[arg(long)]
    data: PathBuf,
    /// A shifted test set, NAME=FOLDER (repeat for more).
    #[arg(long, value_parser = parse_named)]
    shifted: Vec<(String, PathBuf)>,
    /// Folder for robustness.md and robustness.json.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// Also refine every prediction against its full-resolution image and add the refined
    /// errors to each row (within 1 mm and 0.5 degrees, ADD < 0.1 d, medians, converged).
    #[arg(long)]
    refine: bool,
    #[command(flatten)]
    load: LoadArgs,
}

fn parse_named(s: &str) -> Result<(String, PathBuf), String> {
    match s.split_once('=') {
        Some((name, dir)) if !name.trim().is_empty() && !dir.is_empty() => Ok((name.trim().to_string(), dir.into())),
        _ => Err(format!("`{s}`: expected NAME=FOLDER")),
    }
}

pub fn run_robustness(a: RobustnessArgs) -> anyhow::Result<()> {
    let p = a.load.load(&a.model, photopose_net::Precision::F32)?;
    let mut sets = vec![("in-domain".to_string(), a.data.clone())];
    sets.extend(a.shifted.iter().cloned());
    let options = photopose_refine::Options::default();
    let rows = photopose_pipeline::refined::robustness(&p, &sets, a.refine.then_some(&options))?;
    let md = photopose_pipeline::refined::robustness_markdown(&rows);
    if let Some(out) = &a.out {
        std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
        photopose_dataset::store::write_atomic(&out.join("robustness.md"), md.as_bytes())?;
        photopose_dataset::store::write_atomic(&out.join("robustness.json"), &serde_json::to_vec_pretty(&rows)?)?;
    }
    if a.json {
        return crate::print_json(&rows);
    }
    print!("{md}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Flags {
        #[command(flatten)]
        o: Overrides,
    }

    #[test]
    fn augment_flag_picks_the_preset_and_leaves_the_rest() {
        let mut cfg = RunConfig::default();
        Flags::parse_from(["t", "--augment", "photometric"]).o.apply(&mut cfg).unwrap();
        assert_eq!(cfg.train.augment, Augment::photometric());
        assert!(cfg.train.augment.illumination > 0.0 && cfg.train.augment.brightness == Augment::default().brightness);
        Flags::parse_from(["t", "--augment", "default"]).o.apply(&mut cfg).unwrap();
        assert_eq!(cfg.train.augment, Augment::default());
        assert!(Flags::try_parse_from(["t", "--augment", "heavy"]).is_err());
        Flags::parse_from(["t", "--input-transform", "log-gradient"]).o.apply(&mut cfg).unwrap();
        assert_eq!(cfg.model.input_transform, InputTransform::LogGradient);
        assert_eq!(cfg.train.augment, Augment::default());
    }

    #[test]
    fn lr_schedule_flag_sets_the_schedule() {
        let mut cfg = RunConfig::default();
        assert_eq!(cfg.train.lr_schedule, LrSchedule::Constant);
        Flags::parse_from(["t", "--lr-schedule", "cosine"]).o.apply(&mut cfg).unwrap();
        assert_eq!(cfg.train.lr_schedule, LrSchedule::Cosine);
        Flags::parse_from(["t", "--epochs", "5"]).o.apply(&mut cfg).unwrap();
        assert_eq!(cfg.train.lr_schedule, LrSchedule::Cosine, "other flags leave it");
        assert!(Flags::try_parse_from(["t", "--lr-schedule", "step"]).is_err());
    }
}
