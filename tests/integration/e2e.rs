//! The demo's quick path at tiny size, end to end: every output exists and decodes, metrics
//! are finite, overlays differ from their inputs, the model beats predicting the training
//! mean, and a rerun resumes instead of starting over.

use crate::common::photopose;

#[test]
fn demo_quick_path_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    // The default rig's look: at 120 images the quick demo's randomised look is not learnt yet.
    let run = || {
        photopose(&[
            "demo",
            "--quick",
            "--look",
            "default",
            "--count",
            "120",
            "--epochs",
            "20",
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let r = run();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    for f in ["dataset_preview.png", "loss_curves.png", "overlays/test_0.png", "overlays/test_5.png"] {
        image::open(out.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("Held-out test set") && md.contains("ADD-S"));
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("<table>") && html.matches("data:image/png;base64,").count() >= 8, "html lacks images");
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("metrics.json")).unwrap()).unwrap();
    let t = &m["test"];
    for k in ["mae_norm_mean", "baseline_mae_norm_mean", "ms_per_image"] {
        assert!(t[k].as_f64().unwrap().is_finite(), "{k}");
    }
    assert!(
        t["mae_norm_mean"].as_f64().unwrap() < t["baseline_mae_norm_mean"].as_f64().unwrap(),
        "the model does not beat the mean: {t}"
    );
    // Overlay k is drawn on test image k (the test set is evaluated in id order).
    let store = photopose_dataset::store::Store::new(out.join("test"));
    let labels = store.labels().unwrap();
    for (k, label) in labels.iter().enumerate().take(6) {
        let ov = image::open(out.join(format!("overlays/test_{k}.png"))).unwrap().to_rgb8();
        let img = image::open(out.join("test").join(&label.image)).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), ov.dimensions());
        let changed = ov.pixels().zip(img.pixels()).filter(|(a, b)| a != b).count();
        assert!(changed > 100, "overlay {k} changed {changed} pixels");
    }
    // A rerun resumes: nothing is rendered again and training continues from its state.
    let r = run();
    assert!(r.status.success());
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("0 rendered, 120 already there"), "{err}");

    // The quick demo's own look (background, stage and lights) and --randomise (the
    // recommended ranges): the training images draw them, the test set does not.
    use photopose_dataset::randomise::Randomise;
    for (name, flag, want) in [
        ("quick", None, Randomise::background_and_lights()),
        ("randomised", Some("--randomise"), Randomise::recommended()),
    ] {
        let out = dir.path().join(name);
        let mut args = vec!["demo", "--quick", "--count", "20", "--epochs", "1", "--out", out.to_str().unwrap()];
        args.extend(flag);
        let r = photopose(&args);
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        let rig: photopose_dataset::rig::Rig =
            toml::from_str(&std::fs::read_to_string(out.join("rig.toml")).unwrap()).unwrap();
        assert_eq!(rig.randomise, want, "{name}");
        let train = photopose_dataset::store::Store::new(out.join("dataset")).labels().unwrap();
        assert!(train.iter().filter(|l| !l.randomised.is_empty()).count() >= 8, "{name}: most samples randomised");
        let test = photopose_dataset::store::Store::new(out.join("test")).labels().unwrap();
        assert!(test.iter().all(|l| l.randomised.is_empty()));
    }
}
