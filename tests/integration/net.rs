//! The networks end to end at a tiny size, on one network trained once for all of these
//! tests: training writes logs, curves and a bundle and resumes; evaluation beats
//! predicting the mean; the Predictor gives the same pose from two threads and in bf16;
//! eval writes its reports and refines; predict prints poses and draws overlays; a broken
//! bundle is a named error.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use photopose_dataset::loader::CachedDataset;
use photopose_net::Predictor;

use crate::common::{jsonl, photopose, photopose_json};
fn small_dataset(dir: &Path) -> std::path::PathBuf {
    let rig = crate::common::rig_toml(|r| {
        r.camera.image_size = Some([128, 96]);
        r.texture.size = 256;
    });
    crate::common::pyramid_dataset(dir, &rig, &["--count", "120", "--seed", "4"])
}

/// The trained network every test here reads: a dataset, then 6 epochs, then the same
/// run resumed with a budget of 30.
struct Trained {
    data: PathBuf,
    run: PathBuf,
    /// `train --json` of the first 6 epochs and of the resumed run.
    first: serde_json::Value,
    resumed: serde_json::Value,
}

/// `photopose train` of `data` into `out` at a 64 x 64 input, Adam 1e-3, batch 16, for
/// `epochs`, with `extra` arguments.
fn train_args(data: &Path, out: &Path, epochs: &str, extra: &[&str]) -> Vec<String> {
    let mut a: Vec<String> = ["train", "--data", data.to_str().unwrap(), "--out", out.to_str().unwrap()]
        .into_iter()
        .chain(["--input", "64x64", "--lr", "1e-3", "--batch", "16", "--epochs", epochs])
        .map(String::from)
        .collect();
    a.extend(extra.iter().map(|s| s.to_string()));
    a
}

fn as_strs(a: &[String]) -> Vec<&str> {
    a.iter().map(String::as_str).collect()
}

fn trained() -> &'static Trained {
    static TRAINED: OnceLock<Trained> = OnceLock::new();
    TRAINED.get_or_init(|| {
        // Under the target folder (Cargo's scratch space for integration tests), made
        // afresh by each run of this test binary.
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("net");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let data = small_dataset(&dir);
        let run = dir.join("run");
        let train = |epochs: &str| photopose_json(&as_strs(&train_args(&data, &run, epochs, &["--json"])));
        let first = train("6");
        let resumed = train("30");
        Trained { data, run, first, resumed }
    })
}

fn predictor(t: &Trained) -> (Predictor, CachedDataset) {
    let p = Predictor::load(&t.run.join("bundle")).unwrap();
    let data = CachedDataset::load(&t.data, p.meta().model.input).unwrap();
    (p, data)
}

/// The image of the first validation sample and the pose the evaluation predicted for it.
fn first_validation_prediction(t: &Trained) -> (Predictor, image::DynamicImage, photopose_net::Prediction, usize) {
    let (p, data) = predictor(t);
    let (_, preds) =
        photopose_net::eval::evaluate(&p, &data, &t.data, Some(photopose_dataset::store::Split::Val), None).unwrap();
    let (i, pred) = preds[0];
    let img = image::open(t.data.join(&data.labels[i].image)).unwrap();
    (p, img, pred, i)
}

#[test]
fn a_resumed_run_continues_from_its_last_epoch_and_logs_every_epoch() {
    let t = trained();
    assert_eq!(t.first["epochs"].as_u64(), Some(6));
    let r = &t.resumed;
    // Resumed at 6; it runs to 30 epochs or stops early after 10 without improvement.
    let epochs = r["epochs"].as_u64().unwrap() as usize;
    assert_eq!(r["resumed_from"].as_u64(), Some(6));
    assert!(epochs > 6 && epochs <= 30);
    if epochs < 30 {
        assert_eq!(r["early_stopped"].as_bool(), Some(true));
        assert_eq!(epochs - r["best_epoch"].as_u64().unwrap() as usize, 10);
    }
    let log = std::fs::read_to_string(t.run.join("log.jsonl")).unwrap();
    assert_eq!(log.lines().count(), epochs);
    let csv = std::fs::read_to_string(t.run.join("log.csv")).unwrap();
    assert!(csv.starts_with("epoch,train_loss,val_loss,mae_norm_mean,mae_norm_x") && csv.lines().count() == epochs + 1);
    let curves = image::open(t.run.join("curves.png")).unwrap();
    assert_eq!((curves.width(), curves.height()), (1200, 450));
    let first: serde_json::Value = serde_json::from_str(log.lines().next().unwrap()).unwrap();
    let best = r["best"]["val_loss"].as_f64().unwrap();
    assert!(best < 0.5 * first["val_loss"].as_f64().unwrap(), "loss {best} vs first {}", first["val_loss"]);
}

/// `--lr-schedule cosine` anneals the rate the optimiser uses, epoch by epoch, and the log
/// records it; the default run above keeps `--lr` throughout.
#[test]
fn a_cosine_schedule_anneals_the_learning_rate_it_trains_at() {
    let t = trained();
    // One field of every epoch in a run's log.jsonl.
    let logged = |run: &Path, field: &str| -> Vec<f64> {
        jsonl::<serde_json::Value>(&run.join("log.jsonl")).iter().map(|l| l[field].as_f64().unwrap()).collect()
    };
    assert!(logged(&t.run, "lr").iter().all(|&lr| lr == 1e-3));
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, schedule: &str| {
        let out = dir.path().join(name);
        photopose_json(&as_strs(&train_args(&t.data, &out, "3", &["--lr-schedule", schedule, "--json"])));
        out
    };
    let (cosine, constant) = (run("cosine", "cosine"), run("constant", "constant"));
    let got = logged(&cosine, "lr");
    assert_eq!(got.len(), 3);
    for (lr, expect) in got.iter().zip([1e-3, 0.75e-3, 0.25e-3]) {
        assert!((lr - expect).abs() < 1e-12, "{got:?}");
    }
    let csv = std::fs::read_to_string(cosine.join("log.csv")).unwrap();
    assert!(csv.lines().next().unwrap().ends_with(",lr"), "{csv}");
    // The first epoch trains at the same rate as a constant run, the later ones do not.
    let (a, b) = (logged(&cosine, "val_loss"), logged(&constant, "val_loss"));
    assert_eq!(a[0], b[0], "epoch 1 at the base rate in both");
    assert_ne!(a[2], b[2], "epoch 3 at a quarter of the rate");
}

/// `--ema-decay`: training follows the same raw weights (the same training loss in every
/// epoch as without it), validation and the bundle take their moving average (another
/// validation loss), and a run stopped after 2 epochs and resumed to 4 ends with the same
/// bundle and checkpoint bytes as 4 at once. A decay of 1 is refused naming the field.
#[test]
fn a_moving_average_of_the_weights_is_validated_and_kept_and_resumes_exactly() {
    let t = trained();
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, epochs: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let mut e = vec!["--json"];
        e.extend(extra);
        let report = photopose_json(&as_strs(&train_args(&t.data, &out, epochs, &e)));
        (out, report)
    };
    let logged = |run: &Path, field: &str| -> Vec<f64> {
        jsonl::<serde_json::Value>(&run.join("log.jsonl")).iter().map(|l| l[field].as_f64().unwrap()).collect()
    };
    let (plain, _) = run("plain", "4", &[]);
    let (ema, _) = run("ema", "4", &["--ema-decay", "0.9"]);
    assert_eq!(logged(&plain, "train_loss"), logged(&ema, "train_loss"), "the same raw weights train");
    let (a, b) = (logged(&plain, "val_loss"), logged(&ema, "val_loss"));
    assert!(a.iter().zip(&b).all(|(x, y)| x != y), "validated on the average: {a:?} {b:?}");
    let (resumed, _) = run("resumed", "2", &["--ema-decay", "0.9"]);
    let (_, report) = run("resumed", "4", &["--ema-decay", "0.9"]);
    assert_eq!(report["resumed_from"].as_u64(), Some(2), "{report}");
    for sub in ["last", "bundle"] {
        let keep = |d: &Path| -> std::collections::BTreeMap<String, String> {
            crate::common::tree(&d.join(sub)).into_iter().filter(|(k, _)| k.ends_with(".safetensors")).collect()
        };
        let (x, y) = (keep(&ema), keep(&resumed));
        assert!(x.keys().any(|k| k.starts_with("ema-")) || sub == "bundle", "{x:?}");
        assert_eq!(x, y, "{sub}/ differs after a resume");
    }
    let out = photopose(&as_strs(&train_args(&t.data, &dir.path().join("bad"), "1", &["--ema-decay", "1"])));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("train.ema_decay"), "{err}");
}

/// The saved weights carry the translation calibration: `train` reports the shift it
/// added, and on the validation images it was computed on the bundle's mean depth error
/// is gone (it is not zero before: the shift is not).
#[test]
fn the_saved_network_has_no_mean_depth_error_on_its_validation_images() {
    let t = trained();
    let shift: Vec<f64> =
        t.resumed["translation_shift"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert!(shift[2].abs() > 1e-4, "no depth shift was added: {shift:?}");
    let (p, data) = predictor(t);
    let (rep, _) =
        photopose_net::eval::evaluate(&p, &data, &t.data, Some(photopose_dataset::store::Split::Val), None).unwrap();
    // The shift in mm of depth (the normalised z output spans max - min).
    let norm = data.manifest.normalisation;
    let shift_mm = shift[2] * (norm.max[2] - norm.min[2]);
    assert!(
        rep.depth_bias_mm.abs() < 0.01 * shift_mm.abs(),
        "depth bias {} mm after a shift of {shift_mm} mm",
        rep.depth_bias_mm
    );
}

#[test]
fn evaluation_beats_predicting_the_mean() {
    let t = trained();
    let (p, data) = predictor(t);
    let (rep, _) =
        photopose_net::eval::evaluate(&p, &data, &t.data, Some(photopose_dataset::store::Split::Val), None).unwrap();
    assert_eq!(rep.images, 12);
    assert!(
        rep.mae_norm_mean < 0.8 * rep.baseline_mae_norm_mean,
        "MAE {} vs mean {}",
        rep.mae_norm_mean,
        rep.baseline_mae_norm_mean
    );
    assert!(rep.mae_norm_mean.is_finite() && rep.add[0].is_finite() && rep.rotation_error_deg[0].is_finite());
    // Each normalised MAE is the physical one over the DOF's span: yaw errors the short
    // way round the full turn in both.
    for (k, span) in data.manifest.normalisation.span().iter().enumerate() {
        assert!((rep.mae_norm[k] * span - rep.mae_phys[k]).abs() < 1e-6 * span, "DOF {k}: {rep:?}");
    }
}

#[test]
fn the_predictor_gives_the_evaluation_pose_from_two_threads_at_once() {
    let (p, img, first_pred, _) = first_validation_prediction(trained());
    // Both threads are spawned before either is joined, so they predict at the same time.
    let threads: Vec<_> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..2)
            .map(|_| {
                let (p, img) = (&p, img.clone());
                s.spawn(move || p.predict(&img).unwrap())
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for t in &threads {
        assert!(
            t.normalised.iter().zip(first_pred.normalised).all(|(a, b)| (a - b).abs() < 1e-4),
            "{t:?} vs {first_pred:?}"
        );
    }
}

#[test]
fn bf16_predictions_stay_close_to_f32() {
    let t = trained();
    let (_, img, first_pred, _) = first_validation_prediction(t);
    let bundle = t.run.join("bundle");
    // bf16 inference stays close to f32 (and is not bit-identical, so it really ran bf16).
    let pb = photopose_net::Predictor::load_with(
        &bundle,
        photopose_net::PredictorOptions { precision: photopose_net::Precision::Bf16, ..Default::default() },
    )
    .unwrap();
    let b = pb.predict(&img).unwrap();
    let worst = b.normalised.iter().zip(first_pred.normalised).map(|(a, c)| (a - c).abs()).fold(0.0, f64::max);
    assert!(worst < 2e-2 && worst > 0.0, "bf16 vs f32: {worst}");
}

#[test]
fn cli_eval_writes_its_reports_and_refines_every_prediction() {
    let t = trained();
    let dir = tempfile::tempdir().unwrap();
    let (bundle, d) = (t.run.join("bundle"), &t.data);
    let ev = dir.path().join("eval");
    let v = photopose_json(&[
        "eval",
        "--model",
        bundle.to_str().unwrap(),
        "--data",
        d.to_str().unwrap(),
        "--out",
        ev.to_str().unwrap(),
        "--json",
        "--refine",
    ]);
    assert_eq!(v["images"].as_u64(), Some(12));
    // Refinement of the network's predictions: one result per image, each starting where
    // the network put it. This tiny network's starts are far (ADD about half the diameter),
    // so many do not converge. Each result the refiner calls converged is either closer to
    // the truth or the pyramid's quarter-turn twin (a start tens of degrees off can settle
    // on it: its outline differs only by the small cylinder), placed where the part is.
    let refined = v["refined"].as_array().unwrap();
    assert_eq!(refined.len(), 12);
    let converged: Vec<_> = refined.iter().filter(|r| r["converged"].as_bool() == Some(true)).collect();
    let closer = converged.iter().filter(|r| r["add_after"].as_f64() < r["add_before"].as_f64()).count();
    assert!(closer > 0, "no converged refinement is closer: {refined:?}");
    for r in &converged {
        let after = &r["after"];
        let twin = (after["rotation_deg"].as_f64().unwrap() - 90.0).abs() < 2.0
            && after["across_mm"].as_f64().unwrap() < 1.0
            && after["along_mm"].as_f64().unwrap().abs() < 3.0;
        assert!(r["add_after"].as_f64() < r["add_before"].as_f64() || twin, "converged elsewhere: {r}");
    }
    assert!(ev.join("refine/results.jsonl").is_file() && ev.join("refine/table.md").is_file());
    let csv = std::fs::read_to_string(ev.join("results.csv")).unwrap();
    assert!(csv.starts_with("scene_id,im_id,obj_id,score,R,t,time") && csv.lines().count() == 13);
    assert!(std::fs::read_to_string(ev.join("report.md")).unwrap().contains("ADD-S"));
}

#[test]
fn cli_predict_prints_the_pose_and_draws_an_overlay() {
    let t = trained();
    let dir = tempfile::tempdir().unwrap();
    let (_, img, _, i) = first_validation_prediction(t);
    let (_, data) = predictor(t);
    let (bundle, d) = (t.run.join("bundle"), &t.data);
    let ov = dir.path().join("overlay.png");
    let label = d.join(format!("labels/{:06}.json", data.labels[i].id));
    let out = photopose(&[
        "predict",
        "--model",
        bundle.to_str().unwrap(),
        d.join(&data.labels[i].image).to_str().unwrap(),
        "--overlay",
        ov.to_str().unwrap(),
        "--label",
        label.to_str().unwrap(),
        "--refine",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(j["cam_from_model"]["t"][2].as_f64().unwrap() > 200.0);
    assert!(
        j["refined"]["converged"].is_boolean() && j["refined"]["cam_from_model"]["R"].as_array().unwrap().len() == 9
    );
    let (a, b) = (image::open(&ov).unwrap().to_rgb8(), img.to_rgb8());
    assert_eq!(a.dimensions(), b.dimensions());
    let changed = a.pixels().zip(b.pixels()).filter(|(x, y)| x != y).count();
    assert!(changed > 200, "the overlay changed only {changed} pixels");
    // Orange prediction outline and green truth both present.
    assert!(a.pixels().any(|p| p[0] > 240 && (120..160).contains(&p[1]) && p[2] < 30));
    assert!(a.pixels().any(|p| p[0] < 80 && p[1] > 200 && p[2] < 80));
}

#[test]
fn a_broken_bundle_is_a_named_error() {
    let t = trained();
    let dir = tempfile::tempdir().unwrap();
    let bundle = dir.path().join("bundle");
    crate::common::copy_dir(&t.run.join("bundle"), &bundle);
    let (_, data) = predictor(t);
    let d = &t.data;
    let i = 0;
    std::fs::write(bundle.join("weights.safetensors"), b"not weights").unwrap();
    let out =
        photopose(&["predict", "--model", bundle.to_str().unwrap(), d.join(&data.labels[i].image).to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("weights"), "{}", String::from_utf8_lossy(&out.stderr));
}

/// A photograph from another camera (here: the training image on a wider sensor behind the
/// same lens, a black border around it) is predicted through its calibration as the
/// training image itself is; resized without it (same aspect, so accepted) the pose is off;
/// a calibration of another size than the image is refused.
#[test]
fn a_photograph_from_another_camera_is_predicted_through_its_calibration() {
    let (p, img, pred, _) = first_validation_prediction(trained());
    let cam = p.meta().camera.clone().into_camera().unwrap().scaled(img.width(), img.height()).unwrap();
    let (pw, ph) = (img.width() + 32, img.height() + 24);
    let mut padded = image::RgbImage::new(pw, ph);
    image::imageops::replace(&mut padded, &img.to_rgb8(), 16, 12);
    let padded = image::DynamicImage::ImageRgb8(padded);
    let wide = photopose_render::Camera { width: pw, height: ph, cx: cam.cx + 16.0, cy: cam.cy + 12.0, ..cam };
    let off = |q: &photopose_net::Prediction| {
        q.normalised.iter().zip(pred.normalised).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)
    };
    let through = p.predict_calibrated(&padded, &wide).unwrap();
    let resized = p.predict(&padded).unwrap();
    eprintln!("through the calibration {:.4}, resized {:.4}", off(&through), off(&resized));
    // The calibrated path resamples to a multiple of the input size before the network's own
    // resize, so this small network's answer moves by a few hundredths (resized: ~0.2).
    assert!(off(&through) < 0.04, "through the calibration: {through:?} vs {pred:?}");
    assert!(off(&resized) > 3.0 * off(&through).max(0.01), "resized: {resized:?} vs {pred:?}");
    let e = p.predict_calibrated(&img, &wide).unwrap_err().to_string();
    assert!(e.contains("calibration describes 160x120"), "{e}");
}

/// The robustness report: a "shifted" set that is the in-domain set itself has ratio 1 and
/// the same figures; every row's constant baseline is the in-domain set's; no set at all is
/// a named error, not an empty table.
#[test]
fn the_robustness_report_compares_each_set_with_the_in_domain_one() {
    let t = trained();
    let (p, _) = predictor(t);
    let sets = vec![("in-domain".to_string(), t.data.clone()), ("again".to_string(), t.data.clone())];
    let rows = photopose_net::eval::robustness(&p, &sets).unwrap();
    assert_eq!(rows.len(), 2);
    assert_eq!(rows[0].mae_ratio, 1.0);
    assert!((rows[1].mae_ratio - 1.0).abs() < 1e-9, "{}", rows[1].mae_ratio);
    assert_eq!(rows[0].report.images, 120);
    assert_eq!(rows[0].report.baseline_mae_norm_mean, rows[1].report.baseline_mae_norm_mean);
    assert!(rows[0].report.mae_norm_mean < rows[0].report.baseline_mae_norm_mean);
    // The signed depth error is bounded by the mean translation error, and the same again.
    let r = &rows[0].report;
    assert!(r.depth_bias_mm.is_finite() && r.depth_bias_mm.abs() <= r.translation_error_mm[0] + 1e-9, "{r:?}");
    assert_eq!(r.depth_bias_mm, rows[1].report.depth_bias_mm);
    let md = photopose_net::eval::robustness_markdown(&rows);
    assert_eq!(md.lines().count(), 4, "{md}");
    assert!(md.contains("| again | 120 |"), "{md}");
    assert!(photopose_net::eval::robustness(&p, &[]).unwrap_err().to_string().contains("in-domain"));
}

/// The pipeline's robustness report with refinement: each row's refined figures are those
/// of its predictions refined one by one (the same predictions, refined again), the
/// refinement brings results within 1 mm and 0.5 degrees where the network has none, and
/// the table gains the refined columns; a prediction for a sample the dataset lacks is an
/// error naming the dataset.
#[test]
fn the_robustness_report_with_refinement_gives_each_sets_final_pose_errors() {
    let t = trained();
    let (p, data) = predictor(t);
    let options = photopose_refine::Options::default();
    let sets = vec![("in-domain".to_string(), t.data.clone())];
    let rows = photopose_pipeline::refined::robustness(&p, &sets, Some(&options)).unwrap();
    let refined = rows[0].refined.as_ref().expect("refined figures");
    assert_eq!(refined.n, 120);
    let (_, preds) = photopose_net::eval::evaluate(&p, &data, &t.data, None, None).unwrap();
    let (cases, results) = photopose_pipeline::refined::refine_predictions(&t.data, &preds, &options).unwrap();
    assert_eq!((cases.len(), results.len()), (120, 120));
    let again = photopose_refine::eval::Summary::of(&results);
    assert_eq!(serde_json::to_value(refined).unwrap(), serde_json::to_value(&again).unwrap());
    let network_within = results.iter().filter(|r| r.before.within_1mm_05deg()).count();
    eprintln!("network within 1 mm and 0.5 deg: {network_within}; refined: {refined:?}");
    assert_eq!(network_within, 0);
    assert!(
        refined.within_1mm_05deg > 0.1 && refined.median_rotation_deg < rows[0].network.report.rotation_error_deg[0],
        "{refined:?}"
    );
    let md = photopose_pipeline::refined::robustness_markdown(&rows);
    assert!(md.lines().next().unwrap().contains("refined: within 1 mm, 0.5 deg") && md.lines().count() == 3, "{md}");
    let json = serde_json::to_value(&rows).unwrap();
    assert!(json[0]["refined"]["add_01d"].is_number() && json[0]["mae_ratio"] == 1.0, "{json}");
    let beyond = vec![(10_000, preds[0].1)];
    let e = photopose_pipeline::refined::refine_predictions(&t.data, &beyond, &options).unwrap_err().to_string();
    assert!(e.contains(&t.data.display().to_string()) && e.contains("sample 10000"), "{e}");
}

/// An object-centred crop network, trained on the same images with the shared network as
/// its locator: its bundle carries the locator, each prediction the crop it saw (the crop
/// around the locator's translation, at the configured metric extent), and it beats the
/// constant; without its locator it is a named error, and a crop network is refused as a
/// locator.
#[test]
fn a_crop_network_predicts_from_crops_its_locator_places() {
    let t = trained();
    let dir = tempfile::tempdir().unwrap();
    let (run, loc) = (dir.path().join("crop"), t.run.join("bundle"));
    let train = |locator: &Path, out: &Path| {
        let extra = ["--head", "sixd", "--locator", locator.to_str().unwrap(), "--crop-extent", "90", "--json"];
        photopose(&as_strs(&train_args(&t.data, out, "25", &extra)))
    };
    let out = train(&loc, &run);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let bundle = run.join("bundle");
    assert!(bundle.join("locator/bundle.json").is_file() && bundle.join("locator/weights.safetensors").is_file());
    let p = Predictor::load(&bundle).unwrap();
    assert!(p.is_crop() && p.meta().model.crop.unwrap().extent_mm == 90.0);
    let data = CachedDataset::load(&t.data, p.meta().model.input).unwrap();
    let (rep, preds) =
        photopose_net::eval::evaluate(&p, &data, &t.data, Some(photopose_dataset::store::Split::Val), None).unwrap();
    eprintln!("crop network: MAE {:.4}, constant {:.4}", rep.mae_norm_mean, rep.baseline_mae_norm_mean);
    assert!(rep.mae_norm_mean < 0.8 * rep.baseline_mae_norm_mean, "{rep:?}");
    // Without the cached images (which a crop network does not read) the same figures.
    let labels = photopose_net::eval::load_for(&p, &t.data).unwrap();
    assert!(labels.image_bytes(0).is_empty() && labels.labels.len() == data.labels.len());
    let (again, _) =
        photopose_net::eval::evaluate(&p, &labels, &t.data, Some(photopose_dataset::store::Split::Val), None).unwrap();
    assert_eq!(again.mae_norm_mean, rep.mae_norm_mean);
    // Each crop is the one around the locator's translation.
    let locator = Predictor::load(&loc).unwrap();
    let (i, pred) = preds[0];
    let img = image::open(t.data.join(&data.labels[i].image)).unwrap();
    let l = locator.predict(&img).unwrap();
    let cam = p.meta().camera.clone().into_camera().unwrap().scaled(img.width(), img.height()).unwrap();
    let cfg = p.meta().model.crop.unwrap();
    let want = photopose_dataset::crop::CropBox::around(&cam, l.cam_from_model.translation, &cfg).unwrap();
    let got = pred.crop.expect("a crop network's prediction carries its crop");
    // (A batch of 12 and a batch of 1 differ in the last digits of the locator's output.)
    assert!((got.cx - want.cx).abs() < 1e-3 && (got.side - want.side).abs() < 1e-3, "{got:?} vs {want:?}");
    assert!(locator.predict(&img).unwrap().crop.is_none());
    // `recrop`: the second crop is the one around the first crop's estimate, the pose
    // another reading that still beats the constant; more than 3, or on a whole-image
    // network, is refused by name.
    let recrop = |n| photopose_net::PredictorOptions { recrop: Some(n), ..Default::default() };
    let again_around = Predictor::load_with(&bundle, recrop(1)).unwrap();
    let first = p.predict(&img).unwrap();
    let second = again_around.predict(&img).unwrap();
    let around = photopose_dataset::crop::CropBox::around(&cam, first.cam_from_model.translation, &cfg).unwrap();
    let moved = second.crop.unwrap();
    assert!((moved.cx - around.cx).abs() < 1e-9 && (moved.cy - around.cy).abs() < 1e-9);
    assert!((moved.side - around.side).abs() < 1e-9, "{moved:?} vs {around:?}");
    assert_ne!(second.cam_from_model.translation, first.cam_from_model.translation);
    let (rerep, _) =
        photopose_net::eval::evaluate(&again_around, &data, &t.data, Some(photopose_dataset::store::Split::Val), None)
            .unwrap();
    eprintln!("recropped once: MAE {:.4}", rerep.mae_norm_mean);
    assert!(rerep.mae_norm_mean < 0.8 * rerep.baseline_mae_norm_mean && rerep.mae_norm_mean != rep.mae_norm_mean);
    for (b, n) in [(&bundle, 4), (&loc, 1)] {
        let e = Predictor::load_with(b, recrop(n)).err().expect("a bad recrop loads");
        assert!(e.to_string().contains("recrop"), "{e}");
    }
    // Its inputs cannot be given without photographs.
    assert!(p.predict_inputs(data.image_bytes(i), 1).unwrap_err().to_string().contains("photographs"));

    // `predict` prints the crop and its camera.
    let j = crate::common::photopose_json(&[
        "predict",
        "--model",
        bundle.to_str().unwrap(),
        t.data.join(&data.labels[i].image).to_str().unwrap(),
    ]);
    let side = j["crop"]["side"].as_f64().unwrap();
    assert!((side - got.side).abs() < 1e-3, "{j}");
    assert!((j["crop"]["k"][0].as_f64().unwrap() - cam.fx * 64.0 / side).abs() < 1e-6, "{j}");
    assert_eq!(j["crop"]["input"].as_u64(), Some(64));
    assert_eq!(j["mirror_average"].as_bool(), Some(false), "{j}");

    // Without its locator.
    let bare = dir.path().join("bare");
    crate::common::copy_dir(&bundle, &bare);
    std::fs::remove_dir_all(bare.join("locator")).unwrap();
    let Err(e) = Predictor::load(&bare) else { panic!("a crop bundle without its locator loaded") };
    assert!(e.to_string().contains("locator"), "{e}");
    // A crop network as the locator.
    let out = train(&bundle, &dir.path().join("crop2"));
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("whole-image"), "{}", String::from_utf8_lossy(&out.stderr));
}

/// What `predict` says of `mirror_average` for `image`, by default and with
/// `--mirror-average off`.
fn predicted_mirror_average(bundle: &Path, image: &Path) -> (Option<bool>, Option<bool>) {
    let predict = |extra: &[&str]| {
        let mut a = vec!["predict", "--model", bundle.to_str().unwrap(), image.to_str().unwrap()];
        a.extend(extra);
        crate::common::photopose_json(&a)["mirror_average"].as_bool()
    };
    (predict(&[]), predict(&["--mirror-average", "off"]))
}

/// A crop network trained with half its inputs mirrored each way in its first 20 of 25
/// epochs (their translation targets mirrored, their rotation left out) still beats the
/// constant on every translation DOF and on the whole, its bundle records the shares, and
/// it averages each crop's translation with its mirror image's unless told not to.
#[test]
fn a_crop_network_trained_on_mirrored_inputs_beats_the_constant() {
    let t = trained();
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("mirrored");
    let loc = t.run.join("bundle");
    let locator = loc.to_str().unwrap();
    let extra = ["--head", "sixd", "--locator", locator, "--mirror", "0.5", "--flip", "0.5", "--mirror-epochs", "20"];
    let out = photopose(&as_strs(&train_args(&t.data, &run, "25", &extra)));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let p = Predictor::load(&run.join("bundle")).unwrap();
    let a = &p.meta().train.augment;
    assert!(a.mirror == 0.5 && a.flip == 0.5 && a.mirror_epochs == Some(20), "{a:?}");
    let data = photopose_net::eval::load_for(&p, &t.data).unwrap();
    let (rep, _) =
        photopose_net::eval::evaluate(&p, &data, &t.data, Some(photopose_dataset::store::Split::Val), None).unwrap();
    eprintln!("mirrored crop network: MAE {:?}, constant {:.4}", rep.mae_norm, rep.baseline_mae_norm_mean);
    assert!(rep.mae_norm_mean < 0.8 * rep.baseline_mae_norm_mean, "{rep:?}");
    assert!(rep.mae_norm[..3].iter().all(|&m| m < rep.baseline_mae_norm_mean), "{rep:?}");
    let opts = |on| photopose_net::PredictorOptions { mirror_average: Some(on), ..Default::default() };
    let single = Predictor::load_with(&run.join("bundle"), opts(false)).unwrap();
    assert!(p.mirror_average() && !single.mirror_average());
    let (one, _) =
        photopose_net::eval::evaluate(&single, &data, &t.data, Some(photopose_dataset::store::Split::Val), None)
            .unwrap();
    eprintln!("without the mirror average: MAE {:?}", one.mae_norm);
    assert!(one.mae_norm_mean < 0.8 * one.baseline_mae_norm_mean && one.mae_norm_mean != rep.mae_norm_mean);
    // The rotation read from the crop and four shifted crops: the translation is the
    // centred crop's to the digit, the rotation another reading that still beats the
    // constant; a shift outside (0, 0.25] and a whole-image bundle are refused by name.
    let shift = |d| photopose_net::PredictorOptions { rotation_shift: Some(d), ..Default::default() };
    let shifted = Predictor::load_with(&run.join("bundle"), shift(0.03)).unwrap();
    let (five, _) =
        photopose_net::eval::evaluate(&shifted, &data, &t.data, Some(photopose_dataset::store::Split::Val), None)
            .unwrap();
    eprintln!("rotation over five crops: MAE {:?}", five.mae_norm);
    assert_eq!(five.mae_norm[..3], rep.mae_norm[..3]);
    assert_ne!(five.mae_norm[3..], rep.mae_norm[3..]);
    assert!(five.mae_norm_mean < 0.8 * five.baseline_mae_norm_mean, "{five:?}");
    for d in [-0.01, 0.3, f64::NAN] {
        let e = Predictor::load_with(&run.join("bundle"), shift(d)).err().expect("a bad shift loads");
        assert!(e.to_string().contains("rotation_shift"), "{e}");
    }
    let off = Predictor::load_with(&run.join("bundle"), shift(0.0)).unwrap();
    assert_eq!(off.rotation_shift(), None, "0: the centred crop alone");
    let e = Predictor::load_with(&t.run.join("bundle"), shift(0.03)).err().expect("a whole-image network shifts");
    assert!(e.to_string().contains("rotation_shift") && e.to_string().contains("whole-image"), "{e}");
    // The Euler head's averaged normalised angles would straddle the yaw's wrap: refused.
    let euler = dir.path().join("euler");
    crate::common::copy_dir(&run.join("bundle"), &euler);
    let text = std::fs::read_to_string(euler.join("bundle.json")).unwrap();
    assert!(text.contains("\"head\": \"sixd\""), "{text}");
    std::fs::write(euler.join("bundle.json"), text.replace("\"head\": \"sixd\"", "\"head\": \"euler\"")).unwrap();
    let e = Predictor::load_with(&euler, shift(0.03)).err().expect("an Euler-head network shifts");
    assert!(e.to_string().contains("rotation_shift") && e.to_string().contains("6D"), "{e}");
    // `train --rotation-shift` records the shift as the bundle's default, which `predict`
    // reports and 0 turns off; a bundle.json with a bad one does not load.
    let recorded = dir.path().join("recorded");
    let extra = ["--head", "sixd", "--locator", locator, "--rotation-shift", "0.03", "--recrop", "1"];
    let out = photopose(&as_strs(&train_args(&t.data, &recorded, "1", &extra)));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let bundle = recorded.join("bundle");
    let by_default = Predictor::load(&bundle).unwrap();
    assert_eq!(by_default.rotation_shift(), Some(0.03));
    assert_eq!(Predictor::load_with(&bundle, shift(0.0)).unwrap().rotation_shift(), None);
    let image = t.data.join(&data.labels[0].image);
    let j = crate::common::photopose_json(&["predict", "--model", bundle.to_str().unwrap(), image.to_str().unwrap()]);
    assert_eq!(j["rotation_shift"].as_f64(), Some(0.03), "{j}");
    assert_eq!(j["recrop"].as_u64(), Some(1), "{j}");
    assert_eq!(by_default.recrop(), 1);
    let centred = crate::common::photopose_json(&[
        "predict",
        "--rotation-shift",
        "0",
        "--recrop",
        "0",
        "--model",
        bundle.to_str().unwrap(),
        image.to_str().unwrap(),
    ]);
    assert!(centred.get("rotation_shift").is_none() && centred.get("recrop").is_none(), "{centred}");
    assert_ne!(j["cam_from_model"]["t"], centred["cam_from_model"]["t"], "recropped");
    assert_ne!(j["cam_from_model"]["R"], centred["cam_from_model"]["R"]);
    let text = std::fs::read_to_string(bundle.join("bundle.json")).unwrap();
    std::fs::write(bundle.join("bundle.json"), text.replace("\"recrop\": 1", "\"recrop\": 9")).unwrap();
    let e = Predictor::load(&bundle).err().expect("a bundle with recrop 9 loads");
    assert!(e.to_string().contains("bundle.json") && e.to_string().contains("recrop"), "{e}");
    std::fs::write(bundle.join("bundle.json"), text.replace("\"rotation_shift\": 0.03", "\"rotation_shift\": 0.5"))
        .unwrap();
    let e = Predictor::load(&bundle).err().expect("a bundle with rotation_shift 0.5 loads");
    assert!(e.to_string().contains("bundle.json") && e.to_string().contains("rotation_shift"), "{e}");
    // A whole-image network trained without mirrors reads once unless told otherwise.
    assert!(!Predictor::load(&t.run.join("bundle")).unwrap().mirror_average());
    // `predict` says which it did, and `--mirror-average off` turns it off.
    let bundle = run.join("bundle");
    assert_eq!(predicted_mirror_average(&bundle, &image), (Some(true), Some(false)));
}

/// A whole-image network trained with half its images mirrored left-right beats the
/// constant, averages each image's translation with its mirror image's read back through
/// the off-centre lens by default (a wrong read-back would pull x towards the mirror of
/// the truth), and reads once when told to; `predict` says which.
#[test]
fn a_whole_image_network_trained_on_mirrored_images_averages_with_the_mirror() {
    let t = trained();
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("mirrored");
    let out = photopose(&as_strs(&train_args(&t.data, &run, "25", &["--head", "sixd", "--mirror", "0.5"])));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let bundle = run.join("bundle");
    let p = Predictor::load(&bundle).unwrap();
    assert!(p.mirror_average());
    let single = Predictor::load_with(
        &bundle,
        photopose_net::PredictorOptions { mirror_average: Some(false), ..Default::default() },
    )
    .unwrap();
    let data = CachedDataset::load(&t.data, p.meta().model.input).unwrap();
    let val = Some(photopose_dataset::store::Split::Val);
    let (rep, _) = photopose_net::eval::evaluate(&p, &data, &t.data, val, None).unwrap();
    let (one, _) = photopose_net::eval::evaluate(&single, &data, &t.data, val, None).unwrap();
    eprintln!("mirrored whole-image network: MAE {:?}, one read {:?}", rep.mae_norm, one.mae_norm);
    assert!(rep.mae_norm_mean < 0.8 * rep.baseline_mae_norm_mean, "{rep:?}");
    assert!(rep.mae_norm[..3].iter().zip(&one.mae_norm[..3]).all(|(a, b)| *a < 1.5 * b), "{rep:?} vs {one:?}");
    // The rotation is the single read's (to the last digits a batch's size moves).
    assert!(rep.mae_norm[3..].iter().zip(&one.mae_norm[3..]).all(|(a, b)| (a - b).abs() < 1e-4), "{rep:?} vs {one:?}");
    assert_ne!(rep.mae_norm[..3], one.mae_norm[..3]);
    let image = t.data.join(&data.labels[0].image);
    assert_eq!(predicted_mirror_average(&bundle, &image), (Some(true), Some(false)));
}

/// Bad crop flags are refused before any training: an extent that is not a positive length
/// names `--crop-extent`, a missing locator names its `bundle.json`, `--crop-extent`
/// alone is a usage error, and a `--mirror` or `--flip` share outside [0, 1] or
/// `--mirror-epochs 0` names its field.
#[test]
fn bad_crop_flags_are_named_errors() {
    let t = trained();
    let dir = tempfile::tempdir().unwrap();
    let (data, out) = (t.data.to_str().unwrap(), dir.path().join("run"));
    let loc = t.run.join("bundle");
    let run = |extra: &[&str]| {
        let mut args = vec!["train", "--data", data, "--out", out.to_str().unwrap(), "--input", "64x64"];
        args.extend_from_slice(extra);
        photopose(&args)
    };
    for bad in ["-5", "NaN", "0"] {
        let o = run(&["--locator", loc.to_str().unwrap(), &format!("--crop-extent={bad}")]);
        assert_eq!(o.status.code(), Some(1), "extent {bad}");
        assert!(String::from_utf8_lossy(&o.stderr).contains("--crop-extent"), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let missing = dir.path().join("nowhere");
    let o = run(&["--locator", missing.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("bundle.json"), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(run(&["--crop-extent", "50"]).status.code(), Some(2));
    // Mirror shares are shares.
    for (flag, bad, field) in [
        ("--mirror", "1.5", "train.augment.mirror"),
        ("--flip", "-0.1", "train.augment.flip"),
        ("--mirror-epochs", "0", "train.augment.mirror_epochs"),
    ] {
        let o = run(&["--locator", loc.to_str().unwrap(), &format!("{flag}={bad}")]);
        assert_eq!(o.status.code(), Some(1), "{flag} {bad}");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains(field), "{flag} {bad}: {e}");
    }
    assert!(!out.join("bundle").exists(), "a refused run wrote a bundle");
}
