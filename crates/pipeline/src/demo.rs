//! The demo: the whole pipeline from bundled defaults into one folder. Stages: 1 a dataset
//! of the bundled artefacts on the default rig, optionally with the recommended domain
//! randomisation (and a held-out test set from another seed on the default rig itself),
//! 2 the paper's network 3 trained on it, 3 evaluation on the validation split and the test
//! set with prediction overlays, 4 a report (`report.md`, a self-contained `report.html`,
//! `metrics.json`). A rerun resumes every stage.

use std::path::{Path, PathBuf};

use photopose_dataset::generate::{GenerateReport, GenerateSpec, bundled_sources, generate};
use photopose_dataset::loader::CachedDataset;
use photopose_dataset::randomise::Randomise;
use photopose_dataset::rig::Rig;
use photopose_dataset::sample::SixDof;
use photopose_dataset::store::{Outputs, Split, Store, write_atomic};
use photopose_net::Predictor;
use photopose_net::config::{Augment, Optimiser, RunConfig};
use photopose_net::eval::EvalReport;
use photopose_net::log::TrainReport;
use photopose_net::model::{Block, Head};
use photopose_net::overlay::PartOutline;
use photopose_net::train::{Progress, train_run};
use serde::Serialize;

use crate::PipelineError;
use crate::report::{markdown_to_html, page, png_data_uri};

/// The demo's sizes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DemoPlan {
    /// Bundled artefacts to render.
    pub artefacts: Vec<String>,
    /// Image size, px.
    pub image: [u32; 2],
    /// Training samples per artefact.
    pub count: u64,
    /// Held-out test samples per artefact.
    pub test_count: u64,
    /// Network input side, px.
    pub input: u32,
    /// Epoch budget (early stopping may end sooner).
    pub epochs: usize,
    /// The training images' look (the test set keeps the default rig's own look).
    pub look: DemoLook,
}

/// How the demo's training images look.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DemoLook {
    /// The default rig's look.
    Default,
    /// [`Randomise::background_and_lights`].
    BackgroundAndLights,
    /// [`Randomise::recommended`], with photometric augmentation in training.
    Recommended,
}

impl DemoLook {
    /// The rig's `[randomise]` section for this look.
    pub fn randomise(self) -> Randomise {
        match self {
            Self::Default => Randomise::default(),
            Self::BackgroundAndLights => Randomise::background_and_lights(),
            Self::Recommended => Randomise::recommended(),
        }
    }

    /// How the report names it.
    fn describe(self) -> &'static str {
        match self {
            Self::Default => " on the default rig",
            Self::BackgroundAndLights => " with the background, stage and lights randomised (`rig.toml`)",
            Self::Recommended => " with the recommended domain randomisation (`rig.toml`)",
        }
    }
}

impl DemoPlan {
    /// The full demo: the four bundled artefacts, 96 px input.
    pub fn full() -> Self {
        Self {
            artefacts: ["pyramid", "am_artefact", "freeform", "thin_wall"].map(String::from).to_vec(),
            image: [320, 240],
            count: 400,
            test_count: 40,
            input: 96,
            epochs: 40,
            look: DemoLook::Default,
        }
    }

    /// The quick demo: the pyramid only, 64 px input, 2,000 images with the background,
    /// stage and lights randomised (at 400 of the default rig's look, the network was worse
    /// than a constant on a lighter background; docs/robustness.md).
    pub fn quick() -> Self {
        Self {
            artefacts: vec!["pyramid".into()],
            input: 64,
            count: 2000,
            look: DemoLook::BackgroundAndLights,
            ..Self::full()
        }
    }

    /// `count` training samples per artefact, and a fifth of them (at least 2) for the test.
    pub fn with_count(mut self, count: u64) -> Self {
        self.count = count;
        self.test_count = (count / 5).max(2);
        self
    }

    /// The network of the demo: the paper's network 3 (simple blocks, one dense layer, Adam)
    /// with the 6D rotation head, and a learning rate for the demo's scale.
    pub fn run_config(&self) -> RunConfig {
        let mut cfg = RunConfig::default();
        cfg.model.input.width = self.input;
        cfg.model.input.height = self.input;
        cfg.model.block = Block::Simple;
        cfg.model.dense_layers = 1;
        // The 6D rotation head: the Euler head of the paper regresses yaw across the +-180
        // degree wrap and ends several times worse in rotation at demo scale.
        cfg.model.head = Head::SixD;
        cfg.train.optimiser = Optimiser::Adam;
        // Network 3 of the paper used 1e-5 on 2,250 images per artefact and many epochs; at
        // demo scale a larger step reaches a useful model within the time budget.
        cfg.train.lr = 1e-3;
        cfg.train.batch = 16;
        cfg.train.max_epochs = self.epochs;
        if self.look == DemoLook::Recommended {
            // The recommended ranges are learnt better with photometric augmentation on top
            // (the quick demo's background and lights measured better without).
            cfg.train.augment = Augment::photometric();
        }
        cfg
    }
}

/// What the demo reports as it goes.
pub enum DemoEvent<'a> {
    /// Stage `n` of 4 starts.
    Stage { n: usize, what: String },
    /// Dataset rendering: `done` of `total` images.
    Rendering { done: u64, total: u64 },
    /// A dataset is complete.
    Rendered { dir: &'a Path, report: &'a GenerateReport },
    /// Training progress.
    Training(Progress<'a>),
}

/// One prediction overlay of the report.
#[derive(Debug, Clone, Serialize)]
pub struct Overlay {
    /// The PNG, inside the demo folder.
    pub path: PathBuf,
    /// The artefact shown.
    pub artefact: String,
    /// Predicted and true poses (the paper's six values).
    pub predicted: SixDof,
    pub truth: SixDof,
}

/// What the demo measured.
#[derive(Debug, Clone, Serialize)]
pub struct DemoReport {
    pub plan: DemoPlan,
    pub train: TrainReport,
    pub validation: EvalReport,
    pub test: EvalReport,
    pub overlays: Vec<Overlay>,
    /// Wall time of the run, s.
    pub seconds: f64,
}

/// Run (or resume) the demo into `out`.
pub fn run(plan: &DemoPlan, out: &Path, events: &dyn Fn(DemoEvent)) -> Result<DemoReport, PipelineError> {
    let t0 = std::time::Instant::now();
    std::fs::create_dir_all(out).map_err(|e| PipelineError::file(out, e))?;
    let mut rig = Rig::default_rig();
    rig.camera.image_size = Some(plan.image);
    let camera = rig.validate(Path::new("default.toml"))?;
    let mut train_rig = rig.clone();
    train_rig.randomise = plan.look.randomise();
    write(&out.join("rig.toml"), train_rig.to_toml().as_bytes())?;

    let [w, h] = plan.image;
    let (n, count) = (plan.artefacts.len(), plan.count);
    events(DemoEvent::Stage {
        n: 1,
        what: format!("dataset: {n} x {count} images of {:?} at {w}x{h}", plan.artefacts),
    });
    let data_dir = out.join("dataset");
    let test_dir = out.join("test");
    for (dir, count, seed, rig) in [(&data_dir, plan.count, 1, &train_rig), (&test_dir, plan.test_count, 2, &rig)] {
        let names: Vec<&str> = plan.artefacts.iter().map(String::as_str).collect();
        let spec = GenerateSpec {
            rig: rig.clone(),
            rig_dir: ".".into(),
            camera,
            artefacts: bundled_sources(&names)?,
            count,
            seed,
            outputs: Outputs { depth: false, masks: false },
            val_percent: 10,
            out: dir.clone(),
            shard: (0, 1),
            limit: None,
        };
        let report = generate(&spec, &|done, total| events(DemoEvent::Rendering { done, total }))?;
        events(DemoEvent::Rendered { dir, report: &report });
    }
    photopose_dataset::preview::contact_sheet(&Store::new(&data_dir), &out.join("dataset_preview.png"), 8, 4, 240)?;

    let (input, epochs) = (plan.input, plan.epochs);
    let what =
        format!("training network 3 (6D rotation head) at {input}x{input} (up to {epochs} epochs, early stopping)");
    events(DemoEvent::Stage { n: 2, what });
    let cfg = plan.run_config();
    let data = CachedDataset::load(&data_dir, cfg.model.input)?;
    let run_dir = out.join("run");
    let train = train_run(&data_dir, &data, &cfg, &run_dir, &mut |p| events(DemoEvent::Training(p)))?;
    let curves = out.join("loss_curves.png");
    std::fs::copy(run_dir.join("curves.png"), &curves).map_err(|e| PipelineError::file(&curves, e))?;

    events(DemoEvent::Stage { n: 3, what: "evaluation on the validation split and the held-out test set".into() });
    let model = Predictor::load(&run_dir.join("bundle"))?;
    let train_mean = data.mean_target(&data.split(Split::Train));
    let (validation, _) = photopose_net::eval::evaluate(&model, &data, &data_dir, Some(Split::Val), Some(train_mean))?;
    let test_data = CachedDataset::load(&test_dir, cfg.model.input)?;
    let (test, preds) = photopose_net::eval::evaluate(&model, &test_data, &test_dir, None, Some(train_mean))?;
    let overlays = draw_overlays(&model, &test_data, &test_dir, &preds, &out.join("overlays"))?;

    events(DemoEvent::Stage { n: 4, what: "report".into() });
    let seconds = t0.elapsed().as_secs_f64();
    let report = DemoReport { plan: plan.clone(), train, validation, test, overlays, seconds };
    write_report(&report, out)?;
    Ok(report)
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), PipelineError> {
    write_atomic(path, bytes).map_err(|e| PipelineError::file(path, e))
}

/// The first six test predictions drawn over their images (predicted and true outlines).
fn draw_overlays(
    model: &Predictor,
    test: &CachedDataset,
    test_dir: &Path,
    preds: &[(usize, photopose_net::Prediction)],
    dir: &Path,
) -> Result<Vec<Overlay>, PipelineError> {
    std::fs::create_dir_all(dir).map_err(|e| PipelineError::file(dir, e))?;
    let mut overlays = Vec::new();
    for (k, (i, p)) in preds.iter().take(6).enumerate() {
        let l = &test.labels[*i];
        let img_path = test_dir.join(&l.image);
        let img = image::open(&img_path).map_err(|e| PipelineError::file(&img_path, e))?;
        let (ai, _) = test.manifest.locate(l.id);
        let mesh_path = test_dir.join(&test.manifest.artefacts[ai].file);
        let (mesh, _) = photopose_render::mesh::load_mesh(&mesh_path, &Default::default())?;
        let cam = model.meta().camera.clone().into_camera()?.scaled(img.width(), img.height())?;
        let path = dir.join(format!("test_{k}.png"));
        PartOutline::new(&mesh).draw(&img, &cam, &p.cam_from_model, Some(&l.cam_from_model), &path)?;
        overlays.push(Overlay { path, artefact: l.artefact.clone(), predicted: p.six, truth: l.six });
    }
    Ok(overlays)
}

/// The report's Markdown (figures by relative path).
pub fn markdown(r: &DemoReport, out: &Path) -> String {
    let p = &r.plan;
    let t = &r.train;
    let mut md = format!(
        "# photopose demo\n\nDataset: {} artefact(s) x {} images at {}x{} (`dataset/`){}, test set {} x {} images from another seed on the default rig (`test/`).\n\
         Network: {} parameters, input {}x{}, best epoch {} of {}{}.\n\n",
        p.artefacts.len(),
        p.count,
        p.image[0],
        p.image[1],
        p.look.describe(),
        p.artefacts.len(),
        p.test_count,
        t.parameters,
        p.input,
        p.input,
        t.best_epoch,
        t.epochs,
        if t.early_stopped { " (early stopping)" } else { "" }
    );
    md += &photopose_net::eval::markdown(&r.validation, "Validation split").replace("# ", "## ");
    md += "\n";
    md += &photopose_net::eval::markdown(&r.test, "Held-out test set").replace("# ", "## ");
    md += "\n![dataset](dataset_preview.png)\n\n![loss curves](loss_curves.png)\n\n";
    for o in &r.overlays {
        let (a, q) = (&o.predicted, &o.truth);
        md += &format!(
            "![{}]({}) predicted x {:.1} y {:.1} z {:.1} mm yaw {:.1} deg; true x {:.1} y {:.1} z {:.1} mm yaw {:.1} deg\n\n",
            o.artefact,
            o.path.strip_prefix(out).unwrap_or(&o.path).display(),
            a.x,
            a.y,
            a.z,
            a.yaw,
            q.x,
            q.y,
            q.z,
            q.yaw
        );
    }
    md += &format!("Total time: {:.0} s.\n", r.seconds);
    md
}

/// Write `report.md`, `metrics.json` and the self-contained `report.html` into `out`.
fn write_report(r: &DemoReport, out: &Path) -> Result<(), PipelineError> {
    let md = markdown(r, out);
    write(&out.join("report.md"), md.as_bytes())?;
    let metrics = serde_json::json!({"validation": r.validation, "test": r.test, "train": r.train});
    write(&out.join("metrics.json"), &serde_json::to_vec_pretty(&metrics).expect("serialisable"))?;
    let mut body = markdown_to_html(md.split("\n![dataset]").next().unwrap_or(""));
    body += &format!("<h2>Dataset</h2><img src=\"{}\">", png_data_uri(&out.join("dataset_preview.png"))?);
    body += &format!("<h2>Training</h2><img src=\"{}\">", png_data_uri(&out.join("loss_curves.png"))?);
    body += "<h2>Predictions on held-out images</h2><p>Orange: predicted outline, centre of mass and axes; green: true outline.</p>";
    for o in &r.overlays {
        let (a, q) = (&o.predicted, &o.truth);
        body += &format!(
            "<div class=\"ov\"><img src=\"{}\"><br>{}: yaw {:.1}&deg; (true {:.1}&deg;), z {:.1} mm (true {:.1})</div>",
            png_data_uri(&o.path)?,
            o.artefact,
            a.yaw,
            q.yaw,
            a.z,
            q.z
        );
    }
    body += &format!("<p>Total time {:.0} s.</p>", r.seconds);
    write(&out.join("report.html"), page("photopose demo", &body).as_bytes())
}
