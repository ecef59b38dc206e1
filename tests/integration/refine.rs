//! Pose refinement on rendered images (lavapipe) and on the real LM-O photographs.

use std::path::Path;

use glam::{DQuat, DVec3};
use photopose_refine::eval::{Perturbation, pose_diff};
use photopose_refine::{Options, RefineError, Refiner, bop};
use photopose_render::Camera;
use photopose_render::camera::load_camera;
use photopose_render::gpu::RenderOptions;
use photopose_render::mesh::Mesh;
use photopose_render::pose::{EulerAngles, Isometry3};
use rand::SeedableRng;

use crate::common::{data, jsonl, photopose};
use crate::render::{nist, one_object, ti64_part};

/// The NIST artefact under the ring light, as `cam` sees it at `cam_from_model`.
fn rendered(mesh: &Mesh, cam: Camera, cam_from_model: Isometry3) -> image::RgbImage {
    let (mut r, g, mat) = ti64_part(mesh);
    let f = r.render(&one_object(cam, &g, &mat, cam_from_model, 1.0e6), &RenderOptions::default()).unwrap();
    f.color.to_rgb8()
}

fn perturbed(gt: &Isometry3, seed: u64) -> Isometry3 {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    Perturbation { rotation_deg: 5.0, offset_mm: 5.0, los_mm: 10.0 }.apply(gt, DVec3::ZERO, &mut rng)
}

/// The real calibration's strong barrel distortion, the part off-centre where it is
/// largest: a start 5 degrees, 5 mm and 10 mm along the line of sight off is brought back
/// to a fraction of a degree and of a millimetre, converged, and a wrong lens model (the
/// same camera without distortion) does measurably worse.
#[test]
fn recovers_a_rendered_pose_through_strong_distortion() {
    let mesh = nist();
    let cam = load_camera(&data("calib/left_intrinsics.yml")).unwrap();
    let gt = Isometry3::new(EulerAngles::from_degrees(25.0, -150.0, 30.0).to_quat(), DVec3::new(-60.0, -35.0, 260.0));
    let img = rendered(&mesh, cam, gt);
    let refiner = Refiner::new(&mesh, cam, Options::default()).unwrap();
    let mut worst = (0.0f64, 0.0f64);
    for seed in 0..3 {
        let start = perturbed(&gt, seed);
        let r = refiner.refine(&img, &start).unwrap();
        let d = pose_diff(&r.cam_from_model, &gt);
        assert!(r.converged, "seed {seed}: {:?}", r.reason);
        assert!(r.support > 0.8, "support {}", r.support);
        assert!(r.edge_support > 0.5, "edge support {}", r.edge_support);
        worst = (worst.0.max(d.rotation_deg), worst.1.max(d.across_mm.hypot(d.along_mm)));
        // The reported 1-sigma is finite and smaller than the start's error.
        assert!(r.sigma.rotation_deg.iter().all(|s| s.is_finite() && *s < 1.0), "{:?}", r.sigma);
    }
    assert!(worst.0 < 0.3 && worst.1 < 1.0, "worst error {:.3} deg, {:.3} mm", worst.0, worst.1);
    let pinhole = Camera { distortion: Default::default(), ..cam };
    let wrong = Refiner::new(&mesh, pinhole, Options::default()).unwrap().refine(&img, &perturbed(&gt, 0)).unwrap();
    let d = pose_diff(&wrong.cam_from_model, &gt);
    assert!(d.across_mm.hypot(d.along_mm) > 2.0 * worst.1, "ignoring distortion: {d:?}");
}

/// Where the part is not, there is nothing to align with: the refiner says so.
#[test]
fn refuses_when_the_part_is_not_in_the_image() {
    let mesh = nist();
    let cam = Camera::pinhole(640, 480, 900.0, 900.0, 319.5, 239.5).unwrap();
    let gt = Isometry3::new(EulerAngles::from_degrees(20.0, -160.0, 10.0).to_quat(), DVec3::new(-70.0, 0.0, 420.0));
    let img = rendered(&mesh, cam, gt);
    let refiner = Refiner::new(&mesh, cam, Options::default()).unwrap();
    // Start on the empty right half of the image.
    let away = Isometry3::new(gt.rotation, DVec3::new(80.0, 10.0, 420.0));
    let r = refiner.refine(&img, &away).unwrap();
    assert!(!r.converged, "converged on nothing: {r:?}");
    assert!(r.reason.is_some());
    // Entirely outside the view, or behind the camera: not converged either, no error.
    for p in [DVec3::new(2000.0, 0.0, 420.0), DVec3::new(0.0, 0.0, -400.0)] {
        let r = refiner.refine(&img, &Isometry3::new(gt.rotation, p)).unwrap();
        assert!(!r.converged && r.reason.is_some());
    }
}

/// Same input, same output, bit for bit; the batch form gives what single calls give.
#[test]
fn identical_input_gives_identical_output() {
    let mesh = nist();
    let cam = Camera::pinhole(320, 240, 450.0, 450.0, 159.5, 119.5).unwrap();
    let gt = Isometry3::new(EulerAngles::from_degrees(15.0, -150.0, 40.0).to_quat(), DVec3::new(0.0, 0.0, 400.0));
    let img = rendered(&mesh, cam, gt);
    let refiner = Refiner::new(&mesh, cam, Options::default()).unwrap();
    let starts = [perturbed(&gt, 1), perturbed(&gt, 2)];
    let a: Vec<Isometry3> = starts.iter().map(|s| refiner.refine(&img, s).unwrap().cam_from_model).collect();
    let b: Vec<Isometry3> = refiner
        .refine_batch(&[(&img, starts[0]), (&img, starts[1])])
        .into_iter()
        .map(|r| r.unwrap().cam_from_model)
        .collect();
    assert_eq!(a, b);
    assert_ne!(a[0], a[1]);
}

/// Bad input is an error naming the field, not a panic or a silent result.
#[test]
fn bad_input_is_a_clear_error() {
    let mesh = nist();
    let cam = Camera::pinhole(320, 240, 450.0, 450.0, 159.5, 119.5).unwrap();
    let refiner = Refiner::new(&mesh, cam, Options::default()).unwrap();
    let pose = Isometry3::from_translation(DVec3::new(0.0, 0.0, 400.0));
    for img in [image::RgbImage::new(0, 0), image::RgbImage::new(640, 480)] {
        let e = refiner.refine(&img, &pose).unwrap_err();
        assert!(matches!(e, RefineError::ImageSize { .. }), "{e}");
        assert!(e.to_string().contains("320 x 240"), "{e}");
    }
    let img = image::RgbImage::new(320, 240);
    let nan = Isometry3 { rotation: DQuat::IDENTITY, translation: DVec3::new(f64::NAN, 0.0, 400.0) };
    assert!(refiner.refine(&img, &nan).unwrap_err().to_string().contains("initial pose"));
    let e = Refiner::new(&Mesh::default(), cam, Options::default()).unwrap_err().to_string();
    assert!(e.contains("mesh") && e.contains("no faces"), "{e}");
    let e = Refiner::new(&mesh, cam, Options { max_points: 0, ..Default::default() }).unwrap_err().to_string();
    assert!(e.contains("options.max_points"), "{e}");
}

/// The CLI names the file whose size does not match the calibration, and exits 1.
#[test]
fn cli_refuses_an_image_of_the_wrong_size() {
    let dir = tempfile::tempdir().unwrap();
    let img = dir.path().join("small.png");
    image::RgbImage::new(100, 80).save(&img).unwrap();
    let out = photopose(&[
        "refine",
        "--mesh",
        data("meshes/oasis_nist/NIST_Test_Artifact_ver3b.stl").to_str().unwrap(),
        "--camera",
        data("calib/left_intrinsics.yml").to_str().unwrap(),
        "--pose",
        r#"{"rvec": [2.6, 0, 0], "tvec": [0, 0, 400]}"#,
        img.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("small.png") && err.contains("640 x 480"), "{err}");
}

/// The LM-O scene reads as BOP lays it out: 50 images, 8 objects, rotations stored to
/// about 1e-4 re-orthonormalised, those further than the tolerance left out by field.
#[test]
fn reads_the_real_lmo_scene() {
    let root = data("real/lmo_test_000002");
    let scene = bop::read_scene(&root, "test", 2, bop::ORTHONORMAL_TOLERANCE).unwrap();
    assert_eq!(scene.images.len(), 50);
    let n: usize = scene.images.iter().map(|i| i.gt.len()).sum();
    assert_eq!(n + scene.refused.len(), 383);
    assert!(scene.refused.iter().all(|m| m.contains("scene_gt.json") && m.contains("cam_R_m2c")));
    let loose = bop::read_scene(&root, "test", 2, 0.02).unwrap();
    assert!(loose.refused.is_empty());
    let info = bop::read_models_info(&root).unwrap();
    assert!(info[&10].symmetric && info[&11].symmetric && !info[&1].symmetric);
    assert!(bop::read_scene(&root, "test", 3, 1e-3).unwrap_err().to_string().contains("000003"));
}

/// On a real photograph, the refined contour of a clearly visible object (the duck, obj 9,
/// in image 3) agrees with the photograph: most of its contour finds an edge, and the pose
/// stays near the ground truth (which itself is good to a few mm).
#[test]
fn refines_a_real_photograph() {
    let root = data("real/lmo_test_000002");
    let scene = bop::read_scene(&root, "test", 2, 0.02).unwrap();
    let img = &scene.images[0];
    let g = img.gt.iter().find(|g| g.obj_id == 9).unwrap();
    let photo = image::open(&img.rgb).unwrap().to_rgb8();
    let (mesh, _) = photopose_render::mesh::load_mesh(&bop::model_path(&root, 9), &Default::default()).unwrap();
    let refiner = Refiner::new(&mesh, img.camera(640, 480).unwrap(), Options::default()).unwrap();
    let r = refiner.refine(&photo, &g.cam_from_model).unwrap();
    assert!(r.support > 0.5, "support {}", r.support);
    let d = pose_diff(&r.cam_from_model, &g.cam_from_model);
    assert!(d.rotation_deg < 10.0 && d.across_mm < 10.0, "{d:?}");
}

/// `photopose refine --bop` on the real LM-O scene, one object: the table per object, the
/// per-instance results and a zoomed overlay for each instance left outside ADD 0.1 d.
#[test]
fn cli_evaluates_a_bop_scene() {
    let dir = tempfile::tempdir().unwrap();
    let out = photopose(&[
        "refine",
        "--bop",
        data("real/lmo_test_000002").to_str().unwrap(),
        "--scene",
        "2",
        "--obj",
        "10",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(table.contains("| 10 | "), "{table}");
    let lines: Vec<serde_json::Value> = jsonl(&dir.path().join("results.jsonl"));
    assert!(lines.len() >= 20 && lines.iter().all(|r| r["obj_id"] == 10 && r["symmetric"] == true));
    for r in lines.iter().filter(|r| r["add_after"].as_f64().unwrap() >= 0.1 * r["diameter"].as_f64().unwrap()) {
        let png = dir.path().join(format!("fail_{:06}_10.png", r["im_id"].as_u64().unwrap()));
        // Enlarged to 480 px on its longer side (the crop is clipped at the image border).
        let img = image::open(&png).unwrap();
        assert!(img.width().max(img.height()) >= 400, "{}", png.display());
    }
    assert!(dir.path().join("table.md").is_file());
}

/// A start upside down (180 degrees about the model's x axis) is beyond any local
/// refinement; with `flips` one of the extra starts undoes it and is chosen.
#[test]
fn flips_recover_an_upside_down_start() {
    let mesh = nist();
    let cam = Camera::pinhole(640, 480, 900.0, 900.0, 319.5, 239.5).unwrap();
    let gt = Isometry3::new(EulerAngles::from_degrees(25.0, -150.0, 30.0).to_quat(), DVec3::new(5.0, -3.0, 420.0));
    let img = rendered(&mesh, cam, gt);
    let c = photopose_refine::silhouette::PreparedMesh::new(&mesh).unwrap().centre();
    let flip = Isometry3::from_translation(c)
        * Isometry3::from_rotation(DQuat::from_rotation_x(std::f64::consts::PI))
        * Isometry3::from_translation(-c);
    let start = perturbed(&gt, 4) * flip;
    let plain = Refiner::new(&mesh, cam, Options::default()).unwrap().refine(&img, &start).unwrap();
    let d = pose_diff(&plain.cam_from_model, &gt);
    assert!(d.rotation_deg > 90.0, "a local refinement turned the part over: {d:?}");
    let flips = Refiner::new(&mesh, cam, Options { flips: true, ..Default::default() }).unwrap();
    let r = flips.refine(&img, &start).unwrap();
    let d = pose_diff(&r.cam_from_model, &gt);
    assert!(d.rotation_deg < 0.5 && d.across_mm.hypot(d.along_mm) < 1.0, "{d:?}");
    // Chosen by the refiner's own rule: support plus edge support (region support alone
    // ties here), and within 0.005 of each other the smaller residual.
    let (score, plain_score) = (r.support + r.edge_support, plain.support + plain.edge_support);
    assert!(
        score > plain_score + 0.005 || (score >= plain_score - 0.005 && r.residual_px < plain.residual_px),
        "{r:?} against {plain:?}"
    );
}

/// From a far start (20 degrees, 20 mm and 40 mm along the line of sight off), a run from
/// the automatic coarsest level can end far off and unconverged; the retry from a level
/// twice as coarse (on by default, only when nothing converged) recovers the pose.
#[test]
fn a_coarser_retry_recovers_a_far_start() {
    let mesh = nist();
    let cam = Camera::pinhole(640, 480, 900.0, 900.0, 319.5, 239.5).unwrap();
    let gt = Isometry3::new(EulerAngles::from_degrees(25.0, -150.0, 30.0).to_quat(), DVec3::new(5.0, -3.0, 420.0));
    let img = rendered(&mesh, cam, gt);
    // Without the rescue, which recovers some of these too (and its fallback).
    let no_rescue = Options { rescue: false, region_fallback: false, ..Default::default() };
    let once = Refiner::new(&mesh, cam, Options { retry_coarser: false, ..no_rescue.clone() }).unwrap();
    let retry = Refiner::new(&mesh, cam, no_rescue).unwrap();
    for seed in [28, 41] {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let start =
            Perturbation { rotation_deg: 20.0, offset_mm: 20.0, los_mm: 40.0 }.apply(&gt, DVec3::ZERO, &mut rng);
        let a = once.refine(&img, &start).unwrap();
        let d = pose_diff(&a.cam_from_model, &gt);
        assert!(!a.converged && d.rotation_deg > 5.0, "seed {seed}: one run already succeeds: {d:?}");
        let b = retry.refine(&img, &start).unwrap();
        let d = pose_diff(&b.cam_from_model, &gt);
        assert!(b.converged, "seed {seed}: {:?}", b.reason);
        assert!(d.rotation_deg < 0.2 && d.across_mm.hypot(d.along_mm) < 0.2, "seed {seed}: {d:?}");
        assert!(b.iterations > a.iterations, "the retry's iterations are counted");
    }
}

/// A held-out rig sample (seed 1001, id 140: the freeform plate) whose start, 5 degrees,
/// 5 mm and 10 mm along the line of sight off, ends with the near contour on the crease
/// above the plate's thin front face: converged, 5 degrees off, with few of its edges
/// explained (edge support 0.4). The rescue (on by default: four more starts turned 8
/// degrees about the camera's x and y axes, taken when edge support is below 0.7) finds
/// the pose; without it the result stays on the crease.
#[test]
fn a_rescue_frees_a_plate_whose_near_contour_settled_on_a_crease() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("d");
    let d = d.to_str().unwrap();
    let made =
        photopose(&["-q", "dataset", "generate", "--count", "50", "--seed", "1001", "--shard", "140/200", "--out", d]);
    assert!(made.status.success(), "{}", String::from_utf8_lossy(&made.stderr));
    let off = dir.path().join("off.json");
    std::fs::write(&off, r#"{"rescue": false, "region_fallback": false}"#).unwrap();
    let run = |name: &str, extra: &[&str]| {
        let out_dir = dir.path().join(name);
        let mut args = vec!["refine", "--data", d, "--split", "all", "--perturb-deg", "5", "--perturb-mm", "5"];
        args.extend_from_slice(&["--perturb-los-mm", "10", "--out", out_dir.to_str().unwrap()]);
        args.extend_from_slice(extra);
        let out = photopose(&args);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let text = std::fs::read_to_string(out_dir.join("results.jsonl")).unwrap();
        let r: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
        assert_eq!((r["im_id"].as_u64(), r["obj_id"].as_u64()), (Some(140), Some(3)));
        let a = &r["after"];
        let (deg, mm) = (
            a["rotation_deg"].as_f64().unwrap(),
            a["across_mm"].as_f64().unwrap().hypot(a["along_mm"].as_f64().unwrap()),
        );
        (deg, mm, r["edge_support"].as_f64().unwrap(), r["converged"].as_bool().unwrap())
    };
    let (deg, mm, edge, _) = run("off", &["--options", off.to_str().unwrap()]);
    assert!(deg > 2.0 && edge < 0.7, "without the rescue: {deg:.2} deg, {mm:.2} mm, edge support {edge:.2}");
    let (deg, mm, edge, converged) = run("on", &[]);
    assert!(converged && deg < 0.2 && mm < 0.5 && edge > 0.8, "{deg:.3} deg, {mm:.3} mm, edge support {edge:.2}");
}

/// `photopose refine --bop` on the LM-O scene for object `obj` from the default start
/// (rotations kept to 0.02 of orthonormal), its per-instance results from `out`.
fn refine_lmo(obj: &str, out: &Path, extra: &[&str]) -> Vec<serde_json::Value> {
    let root = data("real/lmo_test_000002");
    let mut args = vec!["refine", "--bop", root.to_str().unwrap(), "--scene", "2", "--obj", obj];
    args.extend_from_slice(&["--max-rotation-error", "0.02", "--out", out.to_str().unwrap()]);
    args.extend_from_slice(extra);
    let run = photopose(&args);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    jsonl(&out.join("results.jsonl"))
}

/// On the real LM-O photographs the image's edges confirm little of any contour, and the
/// edge stage drifts; where even the rescue leaves edge support below 0.7, the refiner
/// returns the full-resolution region alignment instead (not called converged, with the
/// reason). On the driller (obj 8, 47 instances) from 10 degrees, 10 mm and 20 mm off, that
/// puts more instances within ADD 0.1 d than the edge stage's results.
#[test]
fn on_cluttered_photographs_the_region_alignment_replaces_unconfirmed_edges() {
    let dir = tempfile::tempdir().unwrap();
    let off = dir.path().join("off.json");
    std::fs::write(&off, r#"{"region_fallback": false}"#).unwrap();
    let run = |name: &str, extra: &[&str]| refine_lmo("8", &dir.path().join(name), extra);
    let within = |rs: &[serde_json::Value]| {
        rs.iter().filter(|r| r["add_after"].as_f64().unwrap() < 0.1 * r["diameter"].as_f64().unwrap()).count()
    };
    let edges = run("off", &["--options", off.to_str().unwrap()]);
    let regions = run("on", &[]);
    assert_eq!(edges.len(), regions.len());
    let fallback: Vec<_> =
        regions.iter().filter(|r| r["reason"].as_str().is_some_and(|m| m.contains("region alignment"))).collect();
    assert!(fallback.len() * 2 > regions.len(), "{} of {} fell back", fallback.len(), regions.len());
    assert!(fallback.iter().all(|r| r["converged"] == false && r["edge_support"].as_f64().unwrap() < 0.7));
    assert!(within(&regions) > within(&edges) + 3, "{} against {}", within(&regions), within(&edges));
}

/// On the real LM-O photographs, a result whose contour the image's edges do not confirm
/// (edge support below `Options::confirmed_edge_support`) and whose depth its contour
/// leaves uncertain (`Options::unconfirmed_depth_sigma`) is not called converged, also
/// where the region alignment lost the part and the edge stage's result is kept: on the
/// duck (obj 9), from 10 degrees, 10 mm and 20 mm off, such results are called converged
/// while 0.1 to 0.7 diameters off when the depth bar is lifted (`unconfirmed_depth_sigma`
/// 1, the earlier verdict), at the same poses.
#[test]
fn on_real_photographs_only_results_their_edges_confirm_are_converged() {
    let dir = tempfile::tempdir().unwrap();
    let rs = refine_lmo("9", &dir.path().join("duck"), &[]);
    let edge = |r: &serde_json::Value| r["edge_support"].as_f64().unwrap();
    let unconfirmed: Vec<_> = rs.iter().filter(|r| edge(r) < 0.7).collect();
    let depth_sigma =
        |r: &serde_json::Value| r["sigma"]["translation_mm"][2].as_f64().unwrap() / r["diameter"].as_f64().unwrap();
    assert!(unconfirmed.iter().all(|r| r["converged"] == false || depth_sigma(r) <= 0.005), "{unconfirmed:?}");
    // Not every unconfirmed result is the region fallback: some keep the edge stage's pose,
    // settled and supported by the colour regions, and the reason says what is missing.
    let withheld =
        unconfirmed.iter().filter(|r| r["reason"].as_str().is_some_and(|m| m.contains("needed without them"))).count();
    assert!(withheld >= 5, "{withheld} of {} results", rs.len());
    // Without the depth bar the same poses come back, and unconfirmed ones are called
    // converged: the bar is what withholds them.
    let lifted = dir.path().join("lifted.json");
    std::fs::write(&lifted, r#"{"unconfirmed_depth_sigma": 1.0}"#).unwrap();
    let before = refine_lmo("9", &dir.path().join("before"), &["--options", lifted.to_str().unwrap()]);
    assert!(rs.iter().zip(&before).all(|(a, b)| a["result"] == b["result"]), "the verdict moved a pose");
    let called = before.iter().filter(|r| edge(r) < 0.7 && r["converged"] == true).count();
    assert!(called >= 5, "{called} unconfirmed results called converged without the bar");
}

/// A part in nearly its background's colour (both within one bin of the colour histograms,
/// as a grey part on a grey stage can be): the colour regions find almost no support,
/// while the image's edges confirm the whole contour. The edge verdict
/// (`Options::edge_verdict`) calls the result converged; with the verdict left to the
/// regions alone it is refused for want of support, at the same pose.
#[test]
fn a_part_the_colour_of_its_background_is_confirmed_by_its_edges() {
    let mesh = nist();
    let cam = Camera::pinhole(640, 480, 900.0, 900.0, 319.5, 239.5).unwrap();
    let gt = Isometry3::new(EulerAngles::from_degrees(20.0, -160.0, 10.0).to_quat(), DVec3::new(-10.0, 5.0, 420.0));
    // The exact silhouette at 4 x 4 samples a pixel, for antialiased edges.
    let prep = photopose_refine::silhouette::PreparedMesh::new(&mesh).unwrap();
    let fine = Camera::pinhole(2560, 1920, 3600.0, 3600.0, 1279.5, 959.5).unwrap();
    let mask = photopose_refine::overlay::silhouette_mask(&prep, &fine, &gt).unwrap();
    // Part 98 to 102, background 105 to 109 (8-bit sRGB): one histogram bin of 16 levels.
    let img = image::RgbImage::from_fn(640, 480, |x, y| {
        let cover = (0..16).filter(|k| mask[((4 * y + k / 4) * 2560 + 4 * x + k % 4) as usize]).count() as f64 / 16.0;
        let noise = f64::from((x * 7919 + y * 104_729) % 5);
        image::Rgb([(105.0 - 7.0 * cover + noise).round() as u8; 3])
    });
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let start = Perturbation { rotation_deg: 1.0, offset_mm: 1.0, los_mm: 2.0 }.apply(&gt, DVec3::ZERO, &mut rng);
    let r = Refiner::new(&mesh, cam, Options::default()).unwrap().refine(&img, &start).unwrap();
    let d = pose_diff(&r.cam_from_model, &gt);
    eprintln!("support {:.2}, edge support {:.2}, {d:?}", r.support, r.edge_support);
    assert!(r.support < 0.4 && r.edge_support >= 0.9, "support {}, edge support {}", r.support, r.edge_support);
    assert!(r.converged, "{:?}", r.reason);
    assert!(d.rotation_deg < 0.2 && d.across_mm.hypot(d.along_mm) < 0.5, "{d:?}");
    let regions_only = Options { edge_verdict: 1.0, ..Options::default() };
    let q = Refiner::new(&mesh, cam, regions_only).unwrap().refine(&img, &start).unwrap();
    assert_eq!(q.cam_from_model, r.cam_from_model);
    // An edge verdict of 1.0 needs every contour line confirmed, which this result is not.
    assert!(q.edge_support < 1.0, "edge support {}", q.edge_support);
    assert!(!q.converged && q.reason.as_deref().is_some_and(|m| m.contains("found support")), "{q:?}");
}
