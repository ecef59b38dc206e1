//! Datasets end to end on a small, fast rig: generation, resume and shards give identical
//! files, verify catches tampering, the BOP export has BOP's layout and fields, labels agree
//! with the rendered masks, and the bundled artefacts in assets/ are what the code makes.

use std::path::Path;

use crate::common::{jsonl, photopose, photopose_json, pinhole, repo_root, rig_toml, tree};

/// The default rig at 160 x 120 with a pinhole camera (BOP holds no distortion).
fn small_rig(dir: &Path) -> std::path::PathBuf {
    let rig = rig_toml(|r| {
        r.camera.image_size = Some([160, 120]);
        pinhole(r);
        r.texture.size = 256;
    });
    let p = dir.join("rig.toml");
    std::fs::write(&p, rig).unwrap();
    p
}

/// The small rig without sensor noise written as `plain.toml`, and changed by `edit` as
/// `NAME.toml`; returns both paths, the changed rig and its camera.
fn plain_and_changed(
    dir: &Path,
    name: &str,
    edit: impl FnOnce(&mut photopose_dataset::rig::Rig),
) -> (std::path::PathBuf, std::path::PathBuf, photopose_dataset::rig::Rig, photopose_render::Camera) {
    let rig = small_rig(dir);
    let (mut r, camera) = photopose_dataset::rig::Rig::load(&rig).unwrap();
    r.sensor.noise = false;
    let plain = dir.join("plain.toml");
    std::fs::write(&plain, r.to_toml()).unwrap();
    edit(&mut r);
    let changed = dir.join(format!("{name}.toml"));
    std::fs::write(&changed, r.to_toml()).unwrap();
    (plain, changed, r, camera)
}

/// `photopose dataset describe DATA --out OUT`, which must refuse: its error output.
fn describe_refused(data: &Path, out: &Path) -> String {
    let r = photopose(&["dataset", "describe", data.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    let e = String::from_utf8_lossy(&r.stderr).into_owned();
    assert_eq!(r.status.code(), Some(1), "{e}");
    e
}

/// A dataset's labels, in id order.
fn labels_of(dir: &Path) -> Vec<photopose_dataset::store::Label> {
    jsonl(&dir.join("labels.jsonl"))
}

fn generate(rig: &Path, out: &Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec![
        "dataset",
        "generate",
        "--rig",
        rig.to_str().unwrap(),
        "--artefact",
        "pyramid",
        "--artefact",
        "thin_wall",
        "--count",
        "5",
        "--seed",
        "9",
        "--depth",
        "--masks",
        "--json",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    photopose_json(&args)
}

#[test]
fn generation_resumes_and_shards_identically_and_verifies() {
    let dir = tempfile::tempdir().unwrap();
    let rig = small_rig(dir.path());
    let full = dir.path().join("full");
    let r = generate(&rig, &full, &[]);
    assert_eq!(
        (r["total"].as_u64(), r["rendered"].as_u64(), r["complete"].as_bool()),
        (Some(10), Some(10), Some(true))
    );
    let want = tree(&full);
    assert_eq!(want.keys().filter(|k| k.starts_with("images/")).count(), 10);
    assert_eq!(want.keys().filter(|k| k.starts_with("mask_visib/")).count(), 10);

    // Interrupted after 4 samples (a left-over temporary file as a kill would leave), then resumed.
    let resumed = dir.path().join("resumed");
    let r = generate(&rig, &resumed, &["--limit", "4"]);
    assert_eq!((r["rendered"].as_u64(), r["complete"].as_bool()), (Some(4), Some(false)));
    std::fs::write(resumed.join("images/.000007.png.123.tmp"), b"half").unwrap();
    let r = generate(&rig, &resumed, &[]);
    assert_eq!(
        (r["rendered"].as_u64(), r["skipped"].as_u64(), r["complete"].as_bool()),
        (Some(6), Some(4), Some(true))
    );
    assert_eq!(tree(&resumed), want, "a resumed run must end identical to an uninterrupted one");

    // Two shards into one folder.
    let sharded = dir.path().join("sharded");
    let a = generate(&rig, &sharded, &["--shard", "1/2"]);
    assert_eq!((a["shard_total"].as_u64(), a["complete"].as_bool()), (Some(5), Some(false)));
    let b = generate(&rig, &sharded, &["--shard", "0/2"]);
    assert_eq!(b["complete"].as_bool(), Some(true));
    assert_eq!(tree(&sharded), want, "shards must add up to the same dataset");

    // Verify: sound, then catches a changed image and a missing label.
    let v = photopose_json(&["dataset", "verify", full.to_str().unwrap(), "--json"]);
    assert_eq!((v["complete"].as_u64(), v["train"].as_u64(), v["val"].as_u64()), (Some(10), Some(8), Some(2)));
    assert!(v["problems"].as_array().unwrap().is_empty(), "{v}");
    let img = full.join("images/000003.png");
    let mut b = std::fs::read(&img).unwrap();
    let n = b.len();
    b[n - 20] ^= 0xff;
    std::fs::write(&img, b).unwrap();
    std::fs::remove_file(full.join("labels/000006.json")).unwrap();
    let out = photopose(&["dataset", "verify", full.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(s.contains("sample 3: images/000003.png: hash differs") && s.contains("sample 6: missing"), "{s}");

    // Another seed into the same folder is refused, not mixed in.
    let out = photopose(&[
        "dataset",
        "generate",
        "--rig",
        rig.to_str().unwrap(),
        "--artefact",
        "pyramid",
        "--count",
        "5",
        "--seed",
        "10",
        "--out",
        resumed.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("other settings"));
}

/// The labels describe the images: the projected model box matches the visible mask's box
/// (the parts are fully in view), the pose puts the model origin inside it, and the six
/// values and normalisation are consistent with the manifest.
#[test]
fn labels_agree_with_the_rendered_masks() {
    let dir = tempfile::tempdir().unwrap();
    let rig = small_rig(dir.path());
    let d = dir.path().join("d");
    generate(&rig, &d, &[]);
    let store = photopose_dataset::store::Store::new(&d);
    let m = store.manifest().unwrap();
    for l in store.labels().unwrap() {
        assert!(l.visib_fract > 0.99, "{}: visible {}", l.id, l.visib_fract);
        // The projected model's box, clipped to the image, is the visible box (within the
        // rasteriser's tie rule at an edge through a pixel centre).
        let [x, y, w, h] = l.bbox_obj;
        let (cw, ch) = (m.camera.width as i64, m.camera.height as i64);
        let (x0, y0, x1, y1) = (x.max(0), y.max(0), (x + w).min(cw), (y + h).min(ch));
        let clipped = [x0, y0, x1 - x0, y1 - y0];
        for k in 0..4 {
            assert!((clipped[k] - l.bbox_visib[k]).abs() <= 1, "{}: {:?} vs {:?}", l.id, clipped, l.bbox_visib);
        }
        let mask = image::open(d.join(l.mask_visib.as_ref().unwrap())).unwrap().to_luma8();
        assert_eq!(mask.pixels().filter(|p| p[0] == 255).count() as u64, l.px_count_visib);
        let t = l.cam_from_model.translation;
        let (u, v) = (m.camera.fx * t.x / t.z + m.camera.cx, m.camera.fy * t.y / t.z + m.camera.cy);
        let [x, y, w, h] = l.bbox_visib;
        assert!(u > x as f64 && u < (x + w) as f64 && v > y as f64 && v < (y + h) as f64);
        let n = m.normalisation.apply(&l.six);
        assert!(n.iter().all(|v| (0.0..=1.0).contains(v)));
    }
}

#[test]
fn bop_export_has_the_bop_layout() {
    let dir = tempfile::tempdir().unwrap();
    let rig = small_rig(dir.path());
    let d = dir.path().join("d");
    generate(&rig, &d, &[]);
    let bop = dir.path().join("bop");
    let out = photopose(&["dataset", "export-bop", d.to_str().unwrap(), bop.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let read = |p: &str| -> serde_json::Value { serde_json::from_slice(&std::fs::read(bop.join(p)).unwrap()).unwrap() };
    let cam = read("camera.json");
    assert_eq!(
        (cam["width"].as_u64(), cam["height"].as_u64(), cam["depth_scale"].as_f64()),
        (Some(160), Some(120), Some(0.1))
    );
    let info = read("models/models_info.json");
    assert!(info["1"]["diameter"].as_f64().unwrap() > 64.0 && info["2"]["size_x"].as_f64().unwrap() > 50.0);
    for obj in ["obj_000001.ply", "obj_000002.ply"] {
        let (mesh, _) = photopose_render::mesh::load_mesh(&bop.join("models").join(obj), &Default::default()).unwrap();
        assert!(mesh.properties().closed);
    }
    // The pyramid is scene 000001; its train images 0..5 minus the validation ones.
    let mut images = 0;
    for split in ["train", "val"] {
        for scene in ["000001", "000002"] {
            let s = format!("{split}/{scene}");
            let gt = read(&format!("{s}/scene_gt.json"));
            let gi = read(&format!("{s}/scene_gt_info.json"));
            let sc = read(&format!("{s}/scene_camera.json"));
            for (im, v) in gt.as_object().unwrap() {
                images += 1;
                let g = &v[0];
                assert_eq!(g["cam_R_m2c"].as_array().unwrap().len(), 9);
                assert!(g["cam_t_m2c"][2].as_f64().unwrap() > 200.0);
                assert_eq!(g["obj_id"].as_u64().unwrap(), scene.parse::<u64>().unwrap());
                assert_eq!(sc[im]["cam_K"].as_array().unwrap().len(), 9);
                assert!(gi[im][0]["visib_fract"].as_f64().unwrap() > 0.99);
                let id: u64 = im.parse().unwrap();
                for f in
                    [format!("rgb/{id:06}.png"), format!("depth/{id:06}.png"), format!("mask_visib/{id:06}_000000.png")]
                {
                    assert!(bop.join(&s).join(&f).is_file(), "{s}/{f}");
                }
                let depth = image::open(bop.join(&s).join(format!("depth/{id:06}.png"))).unwrap();
                assert!(matches!(depth, image::DynamicImage::ImageLuma16(_)));
            }
        }
    }
    assert_eq!(images, 10);
    // A distorting camera is refused with a reason.
    let rig2 = rig_toml(|r| r.camera.image_size = Some([64, 48]));
    std::fs::write(dir.path().join("rig2.toml"), rig2).unwrap();
    let d2 = dir.path().join("d2");
    photopose_json(&[
        "dataset",
        "generate",
        "--rig",
        dir.path().join("rig2.toml").to_str().unwrap(),
        "--artefact",
        "pyramid",
        "--count",
        "1",
        "--json",
        "--out",
        d2.to_str().unwrap(),
    ]);
    let out = photopose(&["dataset", "export-bop", d2.to_str().unwrap(), dir.path().join("bop2").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("distorts"));
    // Preview: a contact sheet of the right size.
    let sheet = dir.path().join("sheet.png");
    let out = photopose(&[
        "dataset",
        "preview",
        d.to_str().unwrap(),
        "--out",
        sheet.to_str().unwrap(),
        "--count",
        "6",
        "--columns",
        "3",
    ]);
    assert!(out.status.success());
    let img = image::open(&sheet).unwrap();
    assert_eq!((img.width(), img.height()), (960, 2 * (240 + 46)));
}

#[test]
fn bundled_artefacts_in_assets_are_what_the_code_makes() {
    for (info, mesh) in photopose_dataset::artefacts::all() {
        let file = repo_root().join(format!("assets/artefacts/{}.stl", info.name));
        let bytes = std::fs::read(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        assert!(
            bytes == photopose_dataset::artefacts::stl_bytes(&mesh),
            "{} differs: run `photopose dataset artefacts --out assets/artefacts`",
            file.display()
        );
    }
    let meta: Vec<photopose_dataset::artefacts::ArtefactInfo> =
        serde_json::from_slice(&std::fs::read(repo_root().join("assets/artefacts/artefacts.json")).unwrap()).unwrap();
    assert_eq!(meta.len(), 4);
}

/// `dataset generate` of one sample on `rig`, which must fail with exit code 1; its stderr.
fn generate_refused(rig: &Path, out: &Path) -> String {
    let r = photopose(&[
        "dataset",
        "generate",
        "--rig",
        rig.to_str().unwrap(),
        "--count",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(1), "{}: {}", rig.display(), String::from_utf8_lossy(&r.stderr));
    String::from_utf8_lossy(&r.stderr).into_owned()
}

#[test]
fn broken_rigs_are_named_errors() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.toml");
    // A key the rig does not know, added to its parsed tree.
    let mut tree: toml::Table = toml::from_str(photopose_dataset::rig::DEFAULT_RIG).unwrap();
    tree["linear_stage"].as_table_mut().unwrap().insert("tilt".into(), toml::Value::Integer(3));
    std::fs::write(&p, toml::to_string(&tree).unwrap()).unwrap();
    let out = generate_refused(&p, &dir.path().join("o"));
    assert!(out.contains("bad.toml") && out.contains("tilt"), "{out}");
    std::fs::write(&p, rig_toml(|r| r.linear_stage.travel_mm = [200.0, 0.0])).unwrap();
    let out = generate_refused(&p, &dir.path().join("o"));
    assert!(out.contains("travel_mm"), "{out}");
    assert!(!dir.path().join("o").exists(), "nothing is written for a bad rig");
}

/// The training loader resizes once with scaled intrinsics and the normalised labels; the
/// on-the-fly source renders the same sample as the dataset for the same (seed, id).
#[test]
fn loader_and_on_the_fly_source() {
    use photopose_dataset::loader::{CachedDataset, InputSpec, OnTheFly, to_input_bytes};
    let dir = tempfile::tempdir().unwrap();
    let rig = small_rig(dir.path());
    let d = dir.path().join("d");
    generate(&rig, &d, &[]);
    let spec = InputSpec { width: 64, height: 64, channels: 3 };
    let ds = CachedDataset::load(&d, spec).unwrap();
    assert_eq!(ds.labels.len(), 10);
    assert_eq!(
        (ds.split(photopose_dataset::store::Split::Val).len(), ds.split(photopose_dataset::store::Split::Train).len()),
        (2, 8)
    );
    // 160 x 120 -> 64 x 64: fx scales by 0.4, fy by 64/120.
    let m = &ds.manifest.camera;
    assert!((ds.camera.fx - m.fx * 0.4).abs() < 1e-9 && (ds.camera.fy - m.fy * 64.0 / 120.0).abs() < 1e-9);
    assert!((ds.camera.cx - ((m.cx + 0.5) * 0.4 - 0.5)).abs() < 1e-9);
    let mut buf = Vec::new();
    ds.image_into(0, &mut buf);
    assert_eq!(buf.len(), 3 * 64 * 64);
    let (lo, hi) = buf.iter().fold((1f32, 0f32), |(a, b), &v| (a.min(v), b.max(v)));
    assert!(lo < 0.1 && hi > 0.4, "{lo}..{hi}");
    assert_eq!(ds.target(3), ds.labels[3].normalised.map(|v| v as f32));

    let (r, cam) = photopose_dataset::rig::Rig::load(&rig).unwrap();
    let (_, pyramid) = photopose_dataset::artefacts::all().remove(0);
    let mut src = OnTheFly::new(&r, cam, &[pyramid], dir.path(), ds.manifest.normalisation, 9, 0, spec).unwrap();
    let (img, target, pose) = src.next_sample().unwrap();
    assert_eq!(target, ds.target(0));
    assert!(pose.translation.distance(ds.labels[0].cam_from_model.translation) < 1e-9);
    let stored = image::open(d.join(&ds.labels[0].image)).unwrap();
    assert_eq!(img, to_input_bytes(&stored, &spec));
}

/// With `resting = "stable"` parts land on stable faces of their hull: labels carry tilted
/// poses, every pose rests on the stage (lowest point at z = 0), and the dataset verifies.
#[test]
fn stable_resting_poses() {
    let dir = tempfile::tempdir().unwrap();
    let rig = small_rig(dir.path());
    let (mut r, _) = photopose_dataset::rig::Rig::load(&rig).unwrap();
    r.placement.resting = photopose_dataset::resting::Resting::Stable;
    std::fs::write(&rig, r.to_toml()).unwrap();
    let d = dir.path().join("d");
    let out = photopose_json(&[
        "dataset",
        "generate",
        "--rig",
        rig.to_str().unwrap(),
        "--artefact",
        "pyramid",
        "--count",
        "12",
        "--json",
        "--out",
        d.to_str().unwrap(),
    ]);
    assert_eq!(out["complete"].as_bool(), Some(true));
    let store = photopose_dataset::store::Store::new(&d);
    let m = store.manifest().unwrap();
    let rests = &m.artefacts[0].resting;
    assert!(rests.len() >= 3, "{rests:?}");
    let labels = store.labels().unwrap();
    let tilted = labels.iter().filter(|l| l.six.pitch.abs() > 1.0 || l.six.roll.abs() > 1.0).count();
    assert!(tilted > 0 && tilted < labels.len(), "{tilted} of {} tilted", labels.len());
    let (_, mesh) = photopose_dataset::artefacts::all().remove(0);
    for l in &labels {
        let world_from_cam = m.rig.cam_from_world(l.stage.travel_mm).inverse();
        let low = mesh
            .positions
            .iter()
            .map(|p| (world_from_cam * l.cam_from_model).transform_point(p.as_dvec3()).z)
            .fold(f64::INFINITY, f64::min);
        assert!(low.abs() < 1e-6, "sample {}: lowest point at z = {low}", l.id);
        assert!(l.rest < rests.len());
    }
    let v = photopose_json(&["dataset", "verify", d.to_str().unwrap(), "--json"]);
    assert!(v["problems"].as_array().unwrap().is_empty(), "{v}");
}

/// `render.sample_shading` reaches the renderer and changes shading only: the same samples
/// shaded per sample have byte-identical depth and masks, and images that differ, by little.
#[test]
fn rig_sample_shading_changes_shading_only() {
    let dir = tempfile::tempdir().unwrap();
    let rig = small_rig(dir.path());
    let (mut r, _) = photopose_dataset::rig::Rig::load(&rig).unwrap();
    assert!(!r.render.sample_shading);
    r.render.sample_shading = true;
    let per_sample = dir.path().join("per_sample.toml");
    std::fs::write(&per_sample, r.to_toml()).unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    generate(&rig, &a, &[]);
    generate(&per_sample, &b, &[]);
    let (ta, tb) = (tree(&a), tree(&b));
    let labels: Vec<&String> =
        ta.keys().filter(|k| ["depth/", "mask/", "mask_visib/"].iter().any(|d| k.starts_with(d))).collect();
    assert_eq!(labels.len(), 30, "label files: {labels:?}");
    for k in labels {
        assert_eq!(ta.get(k), tb.get(k), "{k}");
    }
    let (mut differ, mut sum, mut n) = (0, 0.0, 0.0);
    for k in ta.keys().filter(|k| k.starts_with("images/")) {
        let ia = image::open(a.join(k)).unwrap().to_rgb8();
        let ib = image::open(b.join(k)).unwrap().to_rgb8();
        differ += (ia != ib) as usize;
        for (x, y) in ia.as_raw().iter().zip(ib.as_raw()) {
            sum += (*x as f64 - *y as f64).abs();
            n += 1.0;
        }
    }
    assert!(differ > 0, "per-sample shading changed no image");
    assert!(sum / n < 1.5, "mean |diff| {} DN", sum / n);
}

/// `[randomise]`: each sample's appearance is drawn and recorded in its label; the same seed
/// gives the same images and labels; geometry (depth, masks) is untouched; background
/// photographs from the rig's folder show; and bad folders or ranges are named errors
/// before anything is rendered.
#[test]
fn randomised_appearance_is_recorded_deterministic_and_leaves_geometry() {
    let dir = tempfile::tempdir().unwrap();
    let rig = small_rig(dir.path());
    let bg = dir.path().join("backgrounds");
    std::fs::create_dir_all(&bg).unwrap();
    // Two photographs nothing else in the scene looks like: saturated red and green noise.
    for (k, c) in [[220u8, 20, 20], [20, 220, 20]].iter().enumerate() {
        let img = image::RgbImage::from_fn(64, 48, |x, y| {
            let v = ((x * 7 + y * 13) % 5) as u8 * 6;
            image::Rgb([c[0].saturating_sub(v), c[1].saturating_sub(v), c[2]])
        });
        img.save(bg.join(format!("bg{k}.png"))).unwrap();
    }
    let (mut r, _) = photopose_dataset::rig::Rig::load(&rig).unwrap();
    r.randomise = photopose_dataset::randomise::Randomise {
        background_color: Some([[0.0; 3], [0.6; 3]]),
        background_images: Some("backgrounds".into()),
        background_image_probability: Some(0.5),
        stage_color: Some([[0.0; 3], [0.5; 3]]),
        ring_intensity_scale: Some([0.5, 1.5]),
        color_temperature_k: Some([3000.0, 8000.0]),
        exposure_scale: Some([0.8, 1.25]),
        read_noise: Some([2.0, 10.0]),
        blur_sigma: Some([0.0, 0.8]),
        ..Default::default()
    };
    let randomised = dir.path().join("randomised.toml");
    std::fs::write(&randomised, r.to_toml()).unwrap();
    let (plain, a, b) = (dir.path().join("plain"), dir.path().join("a"), dir.path().join("b"));
    generate(&rig, &plain, &[]);
    generate(&randomised, &a, &[]);
    generate(&randomised, &b, &[]);
    let (tp, ta) = (tree(&plain), tree(&a));
    assert_eq!(ta, tree(&b), "the same seed gives the same dataset");
    // Geometry is the plain rig's, appearance is not.
    for k in ta.keys().filter(|k| ["depth/", "mask/", "mask_visib/"].iter().any(|d| k.starts_with(d))) {
        assert_eq!(ta.get(k), tp.get(k), "{k}");
    }
    let labels: Vec<serde_json::Value> = jsonl(&a.join("labels.jsonl"));
    assert_eq!(labels.len(), 10);
    let mut photos = 0;
    for l in &labels {
        let d = &l["randomised"];
        let s = d["ring_intensity_scale"].as_f64().unwrap();
        assert!((0.5..=1.5).contains(&s), "{d}");
        assert!(d["blur_sigma"].as_f64().unwrap() <= 0.8 && d["read_noise"].as_f64().unwrap() >= 2.0);
        assert_ne!(ta.get(l["image"].as_str().unwrap()), tp.get(l["image"].as_str().unwrap()));
        if let Some(name) = d["background_image"].as_str() {
            photos += 1;
            // The image's top-left corner (above the stage) shows the photograph's colour.
            let img = image::open(a.join(l["image"].as_str().unwrap())).unwrap().to_rgb8();
            let p = img.get_pixel(2, 2).0.map(u32::from);
            let (red, green) = (p[0] > 2 * p[1].max(10), p[1] > 2 * p[0].max(10));
            assert!(if name == "bg0.png" { red } else { green }, "{name}: corner {p:?}");
        } else {
            assert!(d["background_color"].is_array(), "{d}");
        }
    }
    assert!((1..10).contains(&photos), "{photos} of 10 samples show a photograph");
    // The plain rig's labels hold no `randomised`.
    let plain_label = std::fs::read_to_string(plain.join("labels.jsonl")).unwrap();
    assert!(!plain_label.contains("randomised"));

    // Bad input: an empty folder, an unreadable image, a reversed range.
    let fail = |edit: &dyn Fn(&mut photopose_dataset::rig::Rig), name: &str| {
        let mut bad = r.clone();
        edit(&mut bad);
        let p = dir.path().join(name);
        std::fs::write(&p, bad.to_toml()).unwrap();
        let out_dir = dir.path().join(format!("{name}.out"));
        let e = generate_refused(&p, &out_dir);
        assert!(!out_dir.join("images").exists() || std::fs::read_dir(out_dir.join("images")).unwrap().count() == 0);
        e
    };
    std::fs::create_dir_all(dir.path().join("empty")).unwrap();
    let e = fail(&|r| r.randomise.background_images = Some("empty".into()), "empty.toml");
    assert!(e.contains("randomise.background_images") && e.contains("empty"), "{e}");
    std::fs::create_dir_all(dir.path().join("broken")).unwrap();
    std::fs::write(dir.path().join("broken/bad.png"), b"not a png").unwrap();
    let e = fail(&|r| r.randomise.background_images = Some("broken".into()), "broken.toml");
    assert!(e.contains("bad.png") && e.contains("randomise.background_images"), "{e}");
    let e = fail(&|r| r.randomise.exposure_scale = Some([1.5, 0.5]), "reversed.toml");
    assert!(e.contains("randomise.exposure_scale") && e.contains("reversed.toml"), "{e}");
    let e = fail(&|r| r.randomise.part_roughness_scale = Some([f32::NAN, 1.0]), "nan_roughness.toml");
    assert!(e.contains("randomise.part_roughness_scale") && e.contains("nan_roughness.toml"), "{e}");
    let e = fail(&|r| r.randomise.part_texel_scale = Some([0.1, 1.0]), "fine_texel.toml");
    assert!(e.contains("randomise.part_texel_scale") && e.contains("fine_texel.toml"), "{e}");
    let e = fail(&|r| r.randomise.part_texture_seeds = Some(0), "no_seeds.toml");
    assert!(e.contains("randomise.part_texture_seeds"), "{e}");
    let e = fail(
        &|r| {
            r.texture.kind = "none".into();
            r.randomise.part_texture_seeds = Some(2);
        },
        "plain_seeds.toml",
    );
    assert!(e.contains("randomise.part_texture_seeds") && e.contains("pbf"), "{e}");
    let e = fail(
        &|r| {
            r.texture.kind = "none".into();
            r.randomise.part_plain_probability = Some(0.5);
        },
        "plain_without_maps.toml",
    );
    assert!(e.contains("randomise.part_plain_probability") && e.contains("surface maps"), "{e}");
}

/// Another renderer's pinhole view comes back through the rig's lens and sensor: a spot
/// painted where the view sees a camera-frame direction lands where the distorting
/// calibration projects that direction, at the brightness the sensor gives its radiance;
/// missing or mis-sized renders are refused with the file named.
#[test]
fn renders_from_another_renderer_come_back_through_the_lens() {
    use glam::{DVec2, DVec3};
    use photopose_dataset::external::SceneDescription;
    let dir = tempfile::tempdir().unwrap();
    let rig = rig_toml(|r| {
        r.camera.image_size = Some([320, 240]);
        r.sensor.noise = false;
        r.sensor.blur_sigma = 0.0;
        r.sensor.vignetting = 0.0;
        r.camera.inline.as_mut().unwrap().distortion = vec![-0.3, 0.12, 0.0002, -0.0001, 0.0];
    });
    let data = crate::common::pyramid_dataset(dir.path(), &rig, &["--count", "2", "--masks"]);
    let scenes = dir.path().join("scenes");
    let out = photopose(&["dataset", "describe", data.to_str().unwrap(), "--out", scenes.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let store = photopose_dataset::store::Store::new(&data);
    let camera = store.manifest().unwrap().camera.into_camera().unwrap();
    assert!(!camera.distortion.is_identity(), "the test needs a distorting lens");
    let labels = store.labels().unwrap();
    // The spot: a direction well off the axis, where the lens moves it by pixels.
    let dir_cam = DVec3::new(0.13, -0.09, 1.0);
    let spot = camera.project(dir_cam * 300.0).unwrap();
    let straight = DVec2::new(camera.fx * dir_cam.x + camera.cx, camera.fy * dir_cam.y + camera.cy);
    assert!((spot - straight).length() > 1.0, "the lens moves the spot by {}", (spot - straight).length());
    let renders = dir.path().join("renders");
    std::fs::create_dir_all(&renders).unwrap();
    let radiance = 0.2f32;
    for l in &labels {
        let text = std::fs::read_to_string(scenes.join(format!("scene_{:06}.json", l.id))).unwrap();
        let d: SceneDescription = serde_json::from_str(&text).unwrap();
        assert_eq!(d.part.cam_from_model.translation, l.cam_from_model.translation);
        assert!(scenes.join(&d.part.mesh).is_file() && scenes.join(&d.stage.mesh).is_file());
        assert!(d.lights.len() > 1, "ring and key lights: {:?}", d.lights);
        let centre = d.view.pixel(DVec2::new(dir_cam.x, dir_cam.y));
        let (w, h) = (d.view.width as usize, d.view.height as usize);
        exr::prelude::write_rgb_file(renders.join(format!("{:06}.exr", l.id)), w, h, |x, y| {
            let inside = (DVec2::new(x as f64, y as f64) - centre).length() <= 3.0;
            let v = if inside { radiance } else { 0.0 };
            (v, v, v)
        })
        .unwrap();
    }
    let imported = dir.path().join("imported");
    let args = |r: &Path| {
        vec![
            "dataset".to_string(),
            "import-render".into(),
            data.to_str().unwrap().into(),
            "--renders".into(),
            r.to_str().unwrap().into(),
            "--out".into(),
            imported.to_str().unwrap().into(),
        ]
    };
    let run = |r: &Path| photopose(&args(r).iter().map(String::as_str).collect::<Vec<_>>());
    // One render missing: refused, the file named.
    let partial = dir.path().join("partial");
    std::fs::create_dir_all(&partial).unwrap();
    std::fs::copy(renders.join("000000.exr"), partial.join("000000.exr")).unwrap();
    let out = run(&partial);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("000001.exr") && err.contains("missing"), "{err}");
    // A render of the wrong size: refused with both sizes.
    exr::prelude::write_rgb_file(partial.join("000001.exr"), 10, 10, |_, _| (0.0f32, 0.0f32, 0.0f32)).unwrap();
    let out = run(&partial);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("000001.exr") && err.contains("10 x 10"), "{err}");
    std::fs::remove_dir_all(&imported).ok();
    let out = run(&renders);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v = photopose(&["dataset", "verify", imported.to_str().unwrap()]);
    assert!(v.status.success(), "{}", String::from_utf8_lossy(&v.stdout));
    for l in &labels {
        let img = image::open(imported.join(&l.image)).unwrap().to_rgb8();
        let (mut sum, mut at, mut peak) = (0.0, DVec2::ZERO, 0u8);
        for (x, y, p) in img.enumerate_pixels() {
            let g = f64::from(p[1]);
            sum += g;
            at += DVec2::new(f64::from(x), f64::from(y)) * g;
            peak = peak.max(p[1]);
        }
        let at = at / sum;
        assert!((at - spot).length() < 0.25, "sample {}: spot at {at}, the lens puts it at {spot}", l.id);
        // sRGB of 0.2 is 0.484: DN 124 (interpolation may soften the peak by a little).
        assert!((120..=125).contains(&peak), "peak DN {peak}");
        // The labels and masks are the original's; the image is new.
        let orig = labels.iter().find(|o| o.id == l.id).unwrap();
        assert_ne!(
            store.label(l.id).unwrap().unwrap().image_sha256,
            photopose_dataset::store::sha256_hex(&std::fs::read(imported.join(&l.image)).unwrap())
        );
        assert_eq!(orig.bbox_obj, l.bbox_obj);
    }
}

/// Rigs `edit` changes only in the part's look: outside the part's visible mask every pixel
/// is the plain rig's, and inside some differ on every sample for which `drew` (given its
/// label's `randomised`) says the look was changed; returns the folder (kept while it
/// lives), the changed dataset and the labels' `randomised`.
fn changes_only_the_part(
    name: &str,
    edit: impl FnOnce(&mut photopose_dataset::rig::Rig),
    drew: impl Fn(&serde_json::Value) -> bool,
) -> (tempfile::TempDir, std::path::PathBuf, Vec<serde_json::Value>) {
    let dir = tempfile::tempdir().unwrap();
    let (plain_rig, changed_rig, _, _) = plain_and_changed(dir.path(), name, edit);
    let (plain, changed_dir) = (dir.path().join("plain"), dir.path().join(name));
    generate(&plain_rig, &plain, &[]);
    generate(&changed_rig, &changed_dir, &[]);
    let labels: Vec<serde_json::Value> = jsonl(&changed_dir.join("labels.jsonl"));
    let mut changed = 0;
    for l in &labels {
        let image = l["image"].as_str().unwrap();
        let (a, b) = (
            image::open(plain.join(image)).unwrap().to_rgb8(),
            image::open(changed_dir.join(image)).unwrap().to_rgb8(),
        );
        let mask = image::open(changed_dir.join(l["mask_visib"].as_str().unwrap())).unwrap().to_luma8();
        let mut inside = 0;
        for ((pa, pb), m) in a.pixels().zip(b.pixels()).zip(mask.pixels()) {
            if m[0] == 0 {
                // Outside the part (a pixel's width from its edge, where the resolve mixes).
                continue;
            }
            inside += usize::from(pa != pb);
        }
        let outside_far = a
            .enumerate_pixels()
            .filter(|(x, y, _)| {
                let near = |dx: i64, dy: i64| {
                    let (u, v) = (*x as i64 + dx, *y as i64 + dy);
                    u >= 0
                        && v >= 0
                        && u < mask.width() as i64
                        && v < mask.height() as i64
                        && mask.get_pixel(u as u32, v as u32)[0] > 0
                };
                !(-3..=3).any(|dx| (-3..=3).any(|dy| near(dx, dy)))
            })
            .filter(|(x, y, p)| *p != b.get_pixel(*x, *y))
            .count();
        assert_eq!(outside_far, 0, "{name} {image}: pixels away from the part changed");
        if drew(&l["randomised"]) {
            assert!(inside > 20, "{name} {image}: {} changed {inside} part pixels", l["randomised"]);
            changed += 1;
        }
    }
    assert!(changed >= 3, "{name}: {changed} samples drew a changed look");
    (dir, changed_dir, labels.iter().map(|l| l["randomised"].clone()).collect())
}

/// `part_roughness_scale` changes the part and nothing else, and each label records one of
/// the prepared levels.
#[test]
fn randomised_roughness_changes_only_the_part() {
    let r = photopose_dataset::randomise::Randomise { part_roughness_scale: Some([0.3, 1.5]), ..Default::default() };
    let levels = r.roughness_levels();
    let (_dir, _, drawn) = changes_only_the_part(
        "rough",
        |rig| rig.randomise.part_roughness_scale = r.part_roughness_scale,
        |a| (a["part_roughness_scale"].as_f64().unwrap() - 1.0).abs() > 0.05,
    );
    for a in drawn {
        let k = a["part_roughness_scale"].as_f64().unwrap() as f32;
        assert!(levels.contains(&k), "{k} not one of {levels:?}");
    }
}

/// `part_texture_seeds` and `part_texel_scale` each change the part's surface maps and
/// nothing else; each label records which maps and which texel factor it drew.
#[test]
fn randomised_surface_maps_change_only_the_part() {
    let (dir, seeds, drawn) = changes_only_the_part(
        "seeds",
        |rig| rig.randomise.part_texture_seeds = Some(3),
        |a| a["part_texture"].as_u64().unwrap() != 0,
    );
    let seen: std::collections::BTreeSet<u64> = drawn.iter().map(|a| a["part_texture"].as_u64().unwrap()).collect();
    assert!(seen.iter().all(|k| *k < 3) && seen.len() >= 2, "{seen:?}");
    // The Cycles description gives each sample its own maps' mean surface: the same for the
    // same maps, another for other maps.
    let scenes = dir.path().join("scenes");
    let out = photopose(&["dataset", "describe", seeds.to_str().unwrap(), "--out", scenes.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut surface_of = std::collections::BTreeMap::new();
    for (l, a) in labels_of(&seeds).iter().zip(&drawn) {
        let text = std::fs::read_to_string(scenes.join(format!("scene_{:06}.json", l.id))).unwrap();
        let d: serde_json::Value = serde_json::from_str(&text).unwrap();
        let surface = d["part"]["surface"].to_string();
        let k = a["part_texture"].as_u64().unwrap();
        assert_eq!(surface_of.entry(k).or_insert_with(|| surface.clone()), &surface, "maps {k}");
    }
    let distinct: std::collections::BTreeSet<&String> = surface_of.values().collect();
    assert_eq!(distinct.len(), surface_of.len(), "{surface_of:?}");
    let r = photopose_dataset::randomise::Randomise { part_texel_scale: Some([0.5, 2.0]), ..Default::default() };
    let levels = r.texel_levels();
    let (_dir, _, drawn) = changes_only_the_part(
        "texels",
        |rig| rig.randomise.part_texel_scale = r.part_texel_scale,
        |a| a["part_texel_scale"].as_f64() != Some(1.0),
    );
    for a in &drawn {
        let k = a["part_texel_scale"].as_f64().unwrap() as f32;
        assert!(levels.contains(&k), "{k} not one of {levels:?}");
    }
}

/// `part_plain_probability` draws the part as one plain metal on some samples: only the
/// part changes, the plain ones lose the maps' texture (their part's pixel-to-pixel
/// variation falls below the textured rig's), and the Cycles description, which draws the
/// maps' mean anyway, is the same for plain and textured samples.
#[test]
fn randomised_plain_parts_change_only_the_part_and_lose_the_maps_texture() {
    // The maps' texels 4 times their size, so that their texture shows at this image size.
    let coarse = |rig: &mut photopose_dataset::rig::Rig| rig.randomise.part_texel_scale = Some([4.0, 4.0]);
    let (dir, plain_parts, drawn) = changes_only_the_part(
        "plain_parts",
        |rig| {
            coarse(rig);
            rig.randomise.part_plain_probability = Some(0.6);
        },
        |a| a["part_plain"].as_bool() == Some(true),
    );
    let (_, textured_rig, _, _) = plain_and_changed(dir.path(), "textured", coarse);
    let textured = dir.path().join("textured");
    generate(&textured_rig, &textured, &[]);
    // Mean absolute second difference along rows (texture, not the shading's gradient),
    // inside the part's mask shrunk by 2 px (away from its contour).
    let roughness_of = |data: &Path, l: &photopose_dataset::store::Label| {
        let img = image::open(data.join(&l.image)).unwrap().to_luma8();
        let mask = image::open(plain_parts.join(l.mask_visib.as_ref().unwrap())).unwrap().to_luma8();
        let inside = |x: u32, y: u32| {
            (x >= 2 && y >= 2 && x + 2 < mask.width() && y + 2 < mask.height())
                && (0..5).all(|d| mask.get_pixel(x + d - 2, y)[0] > 0 && mask.get_pixel(x, y + d - 2)[0] > 0)
        };
        let mut d = Vec::new();
        for y in 0..img.height() {
            for x in 1..img.width() - 1 {
                if inside(x - 1, y) && inside(x + 1, y) {
                    let v = |x: u32| f64::from(img.get_pixel(x, y)[0]);
                    d.push((v(x - 1) - 2.0 * v(x) + v(x + 1)).abs());
                }
            }
        }
        d.iter().sum::<f64>() / d.len() as f64
    };
    let labels = labels_of(&plain_parts);
    let mut plain_count = 0;
    for (l, a) in labels.iter().zip(&drawn) {
        if a["part_plain"].as_bool() == Some(true) {
            plain_count += 1;
            assert!(a.get("part_texel_scale").is_none(), "a plain part records no texel factor: {a}");
            let (p, t) = (roughness_of(&plain_parts, l), roughness_of(&textured, l));
            assert!(p < 0.7 * t, "sample {}: second difference {p:.3} plain against {t:.3} textured", l.id);
        }
    }
    assert!(plain_count < labels.len(), "every sample drew a plain part");
    let scenes = dir.path().join("scenes");
    let out = photopose(&["dataset", "describe", plain_parts.to_str().unwrap(), "--out", scenes.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let surfaces: std::collections::BTreeSet<String> = labels
        .iter()
        .map(|l| {
            let text = std::fs::read_to_string(scenes.join(format!("scene_{:06}.json", l.id))).unwrap();
            serde_json::from_str::<serde_json::Value>(&text).unwrap()["part"]["surface"].to_string()
        })
        .collect();
    assert_eq!(surfaces.len(), 1, "{surfaces:?}");
}

/// `ring_shadows_probability` renders some samples with the ring lamps' shadows: each
/// image is byte for byte the one of the rig that shadows every sample (`[render]
/// ring_shadows`) where its label records the draw, and the plain rig's where not.
#[test]
fn randomised_ring_shadows_render_as_the_shadowing_rig_where_drawn() {
    let dir = tempfile::tempdir().unwrap();
    let (plain_rig, some_rig, _, _) =
        plain_and_changed(dir.path(), "some", |r| r.randomise.ring_shadows_probability = Some(0.5));
    let (_, all_rig, _, _) = plain_and_changed(dir.path(), "all", |r| r.render.ring_shadows = true);
    let [plain, some, all] = ["plain", "some", "all"].map(|n| dir.path().join(n));
    for (rig, out) in [(&plain_rig, &plain), (&some_rig, &some), (&all_rig, &all)] {
        generate(rig, out, &[]);
    }
    let mut drawn = [0, 0];
    for l in jsonl::<serde_json::Value>(&some.join("labels.jsonl")) {
        let image = l["image"].as_str().unwrap();
        let shadowed = l["randomised"]["ring_shadows"].as_bool() == Some(true);
        let read = |d: &Path| std::fs::read(d.join(image)).unwrap();
        let (with, without) = (read(&all), read(&plain));
        assert_ne!(with, without, "{image}: the ring lamps' shadows change nothing");
        assert_eq!(read(&some), if shadowed { with } else { without }, "{image}: ring_shadows {shadowed}");
        drawn[usize::from(shadowed)] += 1;
    }
    assert!(drawn[0] >= 2 && drawn[1] >= 2, "{drawn:?} samples without and with the shadows");
}

/// Distractors, occluders and extra lamps: drawn, recorded in the label with where each
/// piece was drawn, deterministic; the part's pose and full silhouette are the plain rig's,
/// occluders hide what they cover (its visible mask and `visib_fract` count it), and the
/// Cycles description refuses what it cannot describe.
#[test]
fn clutter_and_lamps_are_recorded_deterministic_and_hide_the_part() {
    use photopose_dataset::randomise::ClutterRole;
    let dir = tempfile::tempdir().unwrap();
    let (plain_rig, clutter_rig, r, camera) = plain_and_changed(dir.path(), "clutter", |r| {
        r.randomise.distractors = Some([2, 2]);
        r.randomise.occluders = Some([1, 1]);
        r.randomise.extra_lamps = Some([1, 2]);
        r.randomise.key_elevation_deg = Some([30.0, 60.0]);
        r.randomise.ring_lamps = Some([3, 12]);
    });
    let (plain, a, b) = (dir.path().join("plain"), dir.path().join("a"), dir.path().join("b"));
    generate(&plain_rig, &plain, &[]);
    generate(&clutter_rig, &a, &[]);
    generate(&clutter_rig, &b, &[]);
    let (tp, ta) = (tree(&plain), tree(&a));
    assert_eq!(ta, tree(&b), "the same seed gives the same dataset");
    let (lp, la) = (labels_of(&plain), labels_of(&a));
    let count_on = |d: &Path, rel: &Option<String>| {
        image::open(d.join(rel.as_ref().unwrap())).unwrap().to_luma8().pixels().filter(|p| p[0] > 0).count() as u64
    };
    let (mut hidden, mut covered) = (0, 0);
    for (p, l) in lp.iter().zip(&la) {
        assert_eq!(p.cam_from_model, l.cam_from_model, "sample {}: the part's pose", l.id);
        assert_eq!(ta.get(l.mask.as_ref().unwrap()), tp.get(p.mask.as_ref().unwrap()), "sample {}: full mask", l.id);
        let d = &l.randomised;
        assert!((1..=2).contains(&d.extra_lamps.len()), "{d:?}");
        assert!((30.0..=60.0).contains(&d.key_elevation_deg.unwrap()));
        assert!((3..=12).contains(&d.ring_lamps.unwrap()));
        let roles: Vec<_> = d.clutter.iter().map(|c| c.role).collect();
        assert_eq!(roles, [ClutterRole::Distractor, ClutterRole::Distractor, ClutterRole::Occluder]);
        assert_eq!(count_on(&a, &l.mask_visib), l.px_count_visib, "sample {}", l.id);
        assert!(l.visib_fract <= 1.0 && l.px_count_all == p.px_count_all, "sample {}", l.id);
        hidden += usize::from(l.visib_fract < 0.98);
        // The occluder's centre, where it projects, shows the occluder, not the part.
        let occ = d.clutter[2].cam_from_model.unwrap();
        let uv = camera.project(occ.translation).unwrap();
        let (x, y) = (uv.x.round() as i64, uv.y.round() as i64);
        if (0..160).contains(&x) && (0..120).contains(&y) {
            let mask = |dd: &Path, lab: &photopose_dataset::store::Label| {
                image::open(dd.join(lab.mask_visib.as_ref().unwrap())).unwrap().to_luma8().get_pixel(x as u32, y as u32)
                    [0]
            };
            assert_eq!(mask(&a, l), 0, "sample {}: the part is visible at its occluder's centre", l.id);
            covered += usize::from(mask(&plain, p) > 0);
        }
        // Distractors stand on the stage top: their centre half their size above it.
        for c in &d.clutter[..2] {
            let world = r.cam_from_world(l.stage.travel_mm).inverse() * c.cam_from_model.unwrap();
            assert!((world.translation.z - c.size_mm as f64 * 0.5).abs() < 1e-6, "{c:?}");
        }
    }
    assert!(hidden >= 3, "{hidden} of 10 samples have an occluder hiding part of the part");
    assert!(covered >= 3, "{covered} occluder centres over the part");
    let e = describe_refused(&a, &dir.path().join("scenes"));
    assert!(e.contains("randomised.clutter") && e.contains("000000.json"), "{e}");
}

/// Procedural background textures show behind the part and stage, are recorded in the label
/// and make no difference to its geometry; the Cycles description refuses them by field.
#[test]
fn procedural_backgrounds_show_and_are_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let (rig, textured, _, _) = plain_and_changed(dir.path(), "textured", |r| {
        r.randomise.background_color = Some([[0.3; 3], [0.5; 3]]);
        r.randomise.background_textures = Some(3);
        r.randomise.background_texture_probability = Some(1.0);
    });
    let (plain, a) = (dir.path().join("plain"), dir.path().join("a"));
    generate(&rig, &plain, &[]);
    generate(&textured, &a, &[]);
    let (tp, ta) = (tree(&plain), tree(&a));
    for l in &labels_of(&a) {
        assert!(l.randomised.background_texture.is_some_and(|k| k < 3) && l.randomised.background_color.is_none());
        assert_eq!(ta.get(l.mask_visib.as_ref().unwrap()), tp.get(l.mask_visib.as_ref().unwrap()));
        // The top-left corner (background above the stage) is far brighter than the rig's
        // near-black background.
        let corner = |d: &Path| {
            let img = image::open(d.join(&l.image)).unwrap().to_rgb8();
            (0..4).flat_map(|x| (0..4).map(move |y| (x, y))).map(|(x, y)| img.get_pixel(x, y)[1] as f64).sum::<f64>()
                / 16.0
        };
        assert!(corner(&a) > corner(&plain) + 60.0, "{}: {} against {}", l.image, corner(&a), corner(&plain));
    }
    let e = describe_refused(&a, &dir.path().join("scenes"));
    assert!(e.contains("randomised.background_texture"), "{e}");
}

/// Calibration jitter: the camera that took each picture is the calibration moved as the
/// label records, so the part's visible mask is the plain rig's mapped through that change
/// (centroid within a fraction of a pixel); `bbox_obj` follows it; Cycles refuses it.
#[test]
fn calibration_jitter_moves_the_picture_as_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let (rig, jittered, _, camera) = plain_and_changed(dir.path(), "jittered", |r| {
        r.randomise.focal_jitter = Some(0.02);
        r.randomise.principal_point_jitter_px = Some(4.0);
    });
    let (plain, a) = (dir.path().join("plain"), dir.path().join("a"));
    generate(&rig, &plain, &[]);
    generate(&jittered, &a, &[]);
    let centroid = |d: &Path, l: &photopose_dataset::store::Label| {
        let m = image::open(d.join(l.mask_visib.as_ref().unwrap())).unwrap().to_luma8();
        let (mut sx, mut sy, mut n) = (0.0, 0.0, 0.0);
        for (x, y, p) in m.enumerate_pixels() {
            if p[0] > 0 {
                (sx, sy, n) = (sx + x as f64, sy + y as f64, n + 1.0);
            }
        }
        (sx / n, sy / n, n)
    };
    let mut checked = 0;
    for (p, l) in labels_of(&plain).iter().zip(&labels_of(&a)) {
        let [k, dx, dy] = l.randomised.calibration_offset.unwrap().map(f64::from);
        assert!((0.98..=1.02).contains(&k) && dx.abs() <= 4.0 && dy.abs() <= 4.0);
        assert_eq!(p.cam_from_model, l.cam_from_model);
        let b = p.bbox_obj;
        if b[0] < 3 || b[1] < 3 || b[0] + b[2] > 157 || b[1] + b[3] > 117 {
            continue; // cut by the image border: the two masks do not hold the same part
        }
        let ((px, py, pn), (jx, jy, jn)) = (centroid(&plain, p), centroid(&a, l));
        let (wx, wy) = (camera.cx + dx + k * (px - camera.cx), camera.cy + dy + k * (py - camera.cy));
        assert!((jx - wx).abs() < 0.15 && (jy - wy).abs() < 0.15, "sample {}: ({jx}, {jy}) against ({wx}, {wy})", l.id);
        assert!((jn / pn - k * k).abs() < 0.02, "sample {}: area ratio {} against {}", l.id, jn / pn, k * k);
        let moved = |v: i64, c: f64, d: f64| c + d + k * (v as f64 - c);
        assert!((l.bbox_obj[0] as f64 - moved(b[0], camera.cx, dx)).abs() <= 1.5, "{:?} {:?}", l.bbox_obj, b);
        checked += 1;
    }
    assert!(checked >= 5, "{checked} samples inside the image");
    let e = describe_refused(&a, &dir.path().join("scenes"));
    assert!(e.contains("randomised.calibration_offset"), "{e}");
}
