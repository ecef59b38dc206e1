//! `photopose demo`: the whole pipeline from bundled defaults into one folder: a dataset of
//! the bundled artefacts, a network trained on it, evaluation on held-out images, and a
//! report (Markdown and a self-contained HTML page). A rerun resumes every stage.

use std::path::{Path, PathBuf};

use anyhow::Context;
use photopose_dataset::generate::{GenerateSpec, bundled_sources, generate};
use photopose_dataset::loader::CachedDataset;
use photopose_dataset::rig::{DEFAULT_RIG, Rig};
use photopose_dataset::store::{Outputs, Split, Store};
use photopose_net::Predictor;
use photopose_net::model::{Block, Head};
use photopose_net::train::Optimiser;

use crate::net_cmd::{RunConfig, train_one};

/// Arguments of `photopose demo`.
#[derive(clap::Args)]
#[command(after_help = "\
Stages: 1 dataset (the four bundled artefacts on the default rig), 2 training (the paper's
network 3: simple blocks, one dense layer, Adam), 3 evaluation on the validation split and on
a held-out test set rendered with another seed, 4 report. About 15 minutes here; --quick
about 2. Rerunning resumes where it stopped.

Example:
  photopose demo --out demo && xdg-open demo/report.html")]
pub struct Args {
    /// Output folder.
    #[arg(long, default_value = "photopose-demo")]
    out: PathBuf,
    /// A smaller, faster run (the pyramid only, smaller images, fewer epochs).
    #[arg(long)]
    quick: bool,
    /// Override the samples per artefact (for tests).
    #[arg(long, hide = true)]
    count: Option<u64>,
    /// Override the epoch budget (for tests).
    #[arg(long, hide = true)]
    epochs: Option<usize>,
}

struct Plan {
    artefacts: Vec<&'static str>,
    image: [u32; 2],
    count: u64,
    test_count: u64,
    input: u32,
    epochs: usize,
}

fn stage(n: usize, what: &str) {
    eprintln!("[{n}/4] {what}");
}

fn render_dataset(
    rig: &Rig,
    cam: photopose_render::Camera,
    names: &[&str],
    count: u64,
    seed: u64,
    out: &Path,
) -> anyhow::Result<()> {
    let spec = GenerateSpec {
        rig: rig.clone(),
        rig_dir: ".".into(),
        camera: cam,
        artefacts: bundled_sources(names)?,
        count,
        seed,
        outputs: Outputs { depth: false, masks: false },
        val_percent: 10,
        out: out.to_path_buf(),
        shard: (0, 1),
        limit: None,
    };
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template("  {bar:40} {pos}/{len} images, {per_sec}, ETA {eta}")
            .expect("template"),
    );
    let r = generate(&spec, &|d, t| {
        bar.set_length(t);
        bar.set_position(d);
    })?;
    bar.finish_and_clear();
    eprintln!("  {}: {} rendered, {} already there ({:.0} s)", out.display(), r.rendered, r.skipped, r.seconds);
    Ok(())
}

fn b64_png(path: &Path) -> anyhow::Result<String> {
    use base64::Engine;
    let b = std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
    Ok(format!("data:image/png;base64,{}", base64::engine::general_purpose::STANDARD.encode(b)))
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let mut plan = if a.quick {
        Plan { artefacts: vec!["pyramid"], image: [320, 240], count: 400, test_count: 40, input: 64, epochs: 40 }
    } else {
        Plan {
            artefacts: vec!["pyramid", "am_artefact", "freeform", "thin_wall"],
            image: [320, 240],
            count: 400,
            test_count: 40,
            input: 96,
            epochs: 40,
        }
    };
    if let Some(c) = a.count {
        plan.count = c;
        plan.test_count = (c / 5).max(2);
    }
    if let Some(e) = a.epochs {
        plan.epochs = e;
    }
    let out = &a.out;
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    let text =
        DEFAULT_RIG.replace("image_size = [640, 480]", &format!("image_size = [{}, {}]", plan.image[0], plan.image[1]));
    let rig: Rig = toml::from_str(&text).expect("bundled rig");
    let cam = rig.validate(Path::new("default.toml"))?;
    photopose_dataset::store::write_atomic(&out.join("rig.toml"), text.as_bytes())?;

    stage(
        1,
        &format!(
            "dataset: {} x {} images of {:?} at {}x{}",
            plan.artefacts.len(),
            plan.count,
            plan.artefacts,
            plan.image[0],
            plan.image[1]
        ),
    );
    let data_dir = out.join("dataset");
    render_dataset(&rig, cam, &plan.artefacts, plan.count, 1, &data_dir)?;
    let test_dir = out.join("test");
    render_dataset(&rig, cam, &plan.artefacts, plan.test_count, 2, &test_dir)?;
    photopose_dataset::preview::contact_sheet(&Store::new(&data_dir), &out.join("dataset_preview.png"), 8, 4, 240)?;

    stage(
        2,
        &format!(
            "training network 3 (6D rotation head) at {0}x{0} (up to {1} epochs, early stopping)",
            plan.input, plan.epochs
        ),
    );
    let mut cfg = RunConfig::default();
    cfg.model.input.width = plan.input;
    cfg.model.input.height = plan.input;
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
    cfg.train.max_epochs = plan.epochs;
    let data = CachedDataset::load(&data_dir, cfg.model.input)?;
    let run_dir = out.join("run");
    let tr = train_one(&data_dir, &data, &cfg, &run_dir, false)?;
    std::fs::copy(run_dir.join("curves.png"), out.join("loss_curves.png"))?;

    stage(3, "evaluation on the validation split and the held-out test set");
    let model = Predictor::load(&run_dir.join("bundle"))?;
    let train_mean = data.mean_target(&data.split(Split::Train));
    let (val, _) = photopose_net::eval::evaluate(&model, &data, &data_dir, Some(Split::Val), Some(train_mean))?;
    let test = CachedDataset::load(&test_dir, cfg.model.input)?;
    let (tst, preds) = photopose_net::eval::evaluate(&model, &test, &test_dir, None, Some(train_mean))?;
    let ov_dir = out.join("overlays");
    std::fs::create_dir_all(&ov_dir)?;
    let mut overlays = Vec::new();
    let meta = model.meta();
    for (k, (i, p)) in preds.iter().take(6).enumerate() {
        let l = &test.labels[*i];
        let img_path = test_dir.join(&l.image);
        let img = image::open(&img_path).with_context(|| format!("{}: cannot read", img_path.display()))?;
        let (ai, _) = test.manifest.locate(l.id);
        let (mesh, _) =
            photopose_render::mesh::load_mesh(&test_dir.join(&test.manifest.artefacts[ai].file), &Default::default())?;
        let props = mesh.properties();
        let cam = meta.camera.clone().into_camera()?.scaled(img.width(), img.height())?;
        let o = ov_dir.join(format!("test_{k}.png"));
        photopose_net::overlay::draw_overlay(
            &img,
            &cam,
            &photopose_net::overlay::feature_edges(&mesh, 30.0),
            glam::DVec3::from(props.center_of_mass.unwrap_or([0.0; 3])),
            0.3 * props.diameter,
            &p.cam_from_model,
            Some(&l.cam_from_model),
            &o,
        )
        .map_err(|e| anyhow::anyhow!("{}: {e}", o.display()))?;
        overlays.push((o, l.artefact.clone(), p.six, l.six));
    }

    stage(4, "report");
    let mut md = format!(
        "# photopose demo\n\nDataset: {} artefact(s) x {} images at {}x{} (`dataset/`), test set {} x {} images from another seed (`test/`).\n\
         Network: {} parameters, input {}x{}, best epoch {} of {}{}.\n\n",
        plan.artefacts.len(),
        plan.count,
        plan.image[0],
        plan.image[1],
        plan.artefacts.len(),
        plan.test_count,
        tr.parameters,
        plan.input,
        plan.input,
        tr.best_epoch,
        tr.epochs,
        if tr.early_stopped { " (early stopping)" } else { "" }
    );
    md += &photopose_net::eval::markdown(&val, "Validation split").replace("# ", "## ");
    md += "\n";
    md += &photopose_net::eval::markdown(&tst, "Held-out test set").replace("# ", "## ");
    md += "\n![dataset](dataset_preview.png)\n\n![loss curves](loss_curves.png)\n\n";
    for (o, a, p, t) in &overlays {
        md += &format!(
            "![{a}]({}) predicted x {:.1} y {:.1} z {:.1} mm yaw {:.1} deg; true x {:.1} y {:.1} z {:.1} mm yaw {:.1} deg\n\n",
            o.strip_prefix(out).unwrap_or(o).display(),
            p.x,
            p.y,
            p.z,
            p.yaw,
            t.x,
            t.y,
            t.z,
            t.yaw
        );
    }
    md += &format!("Total time: {:.0} s.\n", t0.elapsed().as_secs_f64());
    photopose_dataset::store::write_atomic(&out.join("report.md"), md.as_bytes())?;
    std::fs::write(
        out.join("metrics.json"),
        serde_json::to_vec_pretty(&serde_json::json!({"validation": val, "test": tst, "train": tr}))?,
    )?;
    let mut html = String::from(
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>photopose demo</title><style>\
         body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}table{border-collapse:collapse}\
         td,th{border:1px solid #ccc;padding:3px 8px}img{max-width:100%}.ov{display:inline-block;width:32%;margin:0.5%}\
         </style></head><body>",
    );
    html += &markdown_to_html(md.split("\n![dataset]").next().unwrap_or(""));
    html += &format!("<h2>Dataset</h2><img src=\"{}\">", b64_png(&out.join("dataset_preview.png"))?);
    html += &format!("<h2>Training</h2><img src=\"{}\">", b64_png(&out.join("loss_curves.png"))?);
    html += "<h2>Predictions on held-out images</h2><p>Orange: predicted outline, centre of mass and axes; green: true outline.</p>";
    for (o, a, p, t) in &overlays {
        html += &format!(
            "<div class=\"ov\"><img src=\"{}\"><br>{a}: yaw {:.1}&deg; (true {:.1}&deg;), z {:.1} mm (true {:.1})</div>",
            b64_png(o)?,
            p.yaw,
            t.yaw,
            p.z,
            t.z
        );
    }
    html += &format!("<p>Total time {:.0} s.</p></body></html>", t0.elapsed().as_secs_f64());
    photopose_dataset::store::write_atomic(&out.join("report.html"), html.as_bytes())?;
    println!(
        "{}: test MAE {:.4} (mean baseline {:.4}), rotation {:.1} deg, translation {:.1} mm; open {}",
        out.display(),
        tst.mae_norm_mean,
        tst.baseline_mae_norm_mean,
        tst.rotation_error_deg[0],
        tst.translation_error_mm[0],
        out.join("report.html").display()
    );
    Ok(())
}

/// Just enough Markdown for the report: headings, tables, paragraphs, bold.
fn markdown_to_html(md: &str) -> String {
    let esc = |s: &str| s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;");
    let inline = |s: &str| {
        let mut out = String::new();
        for (i, part) in esc(s).split("**").enumerate() {
            out += &if i % 2 == 1 { format!("<b>{part}</b>") } else { part.replace('`', "") };
        }
        out
    };
    let mut html = String::new();
    let mut in_table = false;
    for line in md.lines() {
        let l = line.trim();
        if l.starts_with('|') {
            if l.contains("---") {
                continue;
            }
            if !in_table {
                html += "<table>";
                in_table = true;
            }
            html += "<tr>";
            for c in l.trim_matches('|').split('|') {
                html += &format!("<td>{}</td>", inline(c.trim()));
            }
            html += "</tr>";
            continue;
        }
        if in_table {
            html += "</table>";
            in_table = false;
        }
        if let Some(h) = l.strip_prefix("## ") {
            html += &format!("<h2>{}</h2>", inline(h));
        } else if let Some(h) = l.strip_prefix("# ") {
            html += &format!("<h1>{}</h1>", inline(h));
        } else if !l.is_empty() {
            html += &format!("<p>{}</p>", inline(l));
        }
    }
    if in_table {
        html += "</table>";
    }
    html
}
