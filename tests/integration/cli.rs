//! The CLI end to end on real files.

use crate::common::{data, photopose, photopose_env, photopose_json};

#[test]
fn doctor_reports_lavapipe_and_libtorch() {
    let v = photopose_json(&["doctor", "--json"]);
    assert_eq!(v["gpu"]["Ok"]["backend"], "Vulkan", "{v}");
    assert_eq!(v["gpu"]["Ok"]["software"], true, "{v}");
    assert!(v["libtorch"]["Ok"]["version"].as_str().unwrap().starts_with("2.13.0"), "{v}");
    assert!(v["libtorch"]["Ok"]["threads"].as_i64().unwrap() >= 1);
}

#[test]
fn doctor_without_vulkan_says_what_to_install() {
    let out = photopose_env(
        &["doctor"],
        &[("VK_ICD_FILENAMES", "/nonexistent/icd.json"), ("VK_DRIVER_FILES", "/nonexistent/icd.json")],
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("apt-get install mesa-vulkan-drivers libvulkan1"), "{err}");
}

#[test]
fn mesh_info_json() {
    let v = photopose_json(&[
        "mesh",
        "info",
        data("meshes/oasis_nist/NIST_Test_Artifact_ver3b.stl").to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(v["triangles"], 7392);
    assert_eq!(v["closed"], true);
    assert!((v["volume"].as_f64().unwrap() - 100981.049).abs() < 0.01);
    let bad = photopose(&["mesh", "info", data("obj/tobj/invalid_index.obj").to_str().unwrap()]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("invalid_index.obj"));
}

#[test]
fn camera_info_convert_and_project() {
    let calib = data("calib/left_intrinsics.yml");
    let v = photopose_json(&["camera", "info", calib.to_str().unwrap(), "--json"]);
    assert_eq!(v["model"], "brown_conrady");
    assert_eq!(v["fx"], 535.915733961632);
    let dir = tempfile::tempdir().unwrap();
    let toml = dir.path().join("cam.toml");
    let out = photopose(&["camera", "convert", calib.to_str().unwrap(), toml.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v2 = photopose_json(&["camera", "info", toml.to_str().unwrap(), "--json"]);
    assert_eq!(v["parameters"], v2["parameters"]);
    // Project: the point on the optical axis lands on the principal point; rvec/tvec and
    // R/t give the same pixels.
    let pts = dir.path().join("pts.txt");
    std::fs::write(&pts, "0 0 0\n10, -5, 20\n0 0 -1000\n").unwrap();
    let a = photopose_json(&[
        "camera",
        "project",
        "--camera",
        calib.to_str().unwrap(),
        "--pose",
        r#"{"rvec":[0.1,-0.2,0.3],"tvec":[5,6,400]}"#,
        "--points",
        pts.to_str().unwrap(),
    ]);
    let r = "[0.9357548033, -0.3029327134, -0.1805400767, 0.2831649606, 0.9505806179, -0.1273345749, 0.210191706, 0.0680313164, 0.975290309]";
    let b = photopose_json(&[
        "camera",
        "project",
        "--camera",
        calib.to_str().unwrap(),
        "--pose",
        &format!(r#"{{"R":{r},"t":[5,6,400]}}"#),
        "--points",
        pts.to_str().unwrap(),
    ]);
    for i in 0..2 {
        for k in 0..2 {
            let (x, y) = (a[i]["pixel"][k].as_f64().unwrap(), b[i]["pixel"][k].as_f64().unwrap());
            assert!((x - y).abs() < 1e-6, "{x} vs {y}");
        }
    }
    assert!(a[2]["pixel"].is_null() && a[2]["inside"] == false);
    let on_axis = photopose_json(&[
        "camera",
        "project",
        "--camera",
        calib.to_str().unwrap(),
        "--pose",
        r#"{"rvec":[0,0,0],"tvec":[0,0,400]}"#,
        "--points",
        pts.to_str().unwrap(),
    ]);
    assert_eq!(on_axis[0]["pixel"][0], 342.28315473308373);
    assert_eq!(on_axis[0]["pixel"][1], 235.57082909788173);
    // A bad pose is an error naming the argument.
    let out = photopose(&[
        "camera",
        "project",
        "--camera",
        calib.to_str().unwrap(),
        "--pose",
        r#"{"R":[1,0,0,0,1,0,0,0,-1],"t":[0,0,1]}"#,
        "--points",
        pts.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--pose: field `R`"));
}

#[test]
fn bootstrap_check_names_missing_libtorch() {
    let out = std::process::Command::new("bash")
        .arg(crate::common::repo_root().join("scripts/bootstrap.sh"))
        .arg("--check")
        .env("PHOTOPOSE_VENV", "/nonexistent/venv")
        .env_remove("LIBTORCH")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("libtorch 2.13.0 missing") && err.contains("scripts/bootstrap.sh"), "{err}");
}

#[test]
fn render_writes_colour_depth_and_masks() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let mesh = data("meshes/oasis_nist/NIST_Test_Artifact_ver3b.stl");
    let calib = data("calib/left_intrinsics.yml");
    let (mesh, calib) = (mesh.to_str().unwrap(), calib.to_str().unwrap());
    let render = |extra: &[&str]| {
        let mut args = vec!["render", "--mesh", mesh, "--origin", "bbox", "--camera", calib];
        args.extend_from_slice(&["--pose", r#"{"rvec":[2.6,0,0.3],"tvec":[0,0,380]}"#]);
        args.extend_from_slice(extra);
        photopose(&args)
    };
    let (c, d, m, mf) = (p("c.png"), p("d.exr"), p("m.png"), p("mf.png"));
    let out = render(&["--out", &c, "--depth", &d, "--mask", &m, "--mask-full", &mf, "--noise", "--bit-depth", "16"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let c = image::open(p("c.png")).unwrap();
    assert_eq!((c.width(), c.height()), (640, 480));
    assert!(matches!(c, image::DynamicImage::ImageRgb16(_)));
    let (w, h, depth) = photopose_render::output::read_depth_exr(std::path::Path::new(&p("d.exr"))).unwrap();
    assert_eq!((w, h), (640, 480));
    let m = image::open(p("m.png")).unwrap().to_luma8();
    // Depth is set exactly where the visible mask is, at the part's distance.
    for (z, px) in depth.iter().zip(m.as_raw()) {
        assert_eq!(*z > 0.0, *px == 255);
        if *z > 0.0 {
            assert!((300.0..460.0).contains(z), "{z}");
        }
    }
    let mf = image::open(p("mf.png")).unwrap().to_luma8();
    assert_eq!(m, mf, "a single part hides nothing of itself");
    assert!(m.as_raw().iter().filter(|&&v| v == 255).count() > 5000);
    // A BOP 16-bit depth PNG with a depth scale.
    let (c2, d16) = (p("c2.png"), p("d.png"));
    let out = render(&["--out", &c2, "--depth", &d16, "--depth-scale", "0.1"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let d16 = image::open(p("d.png")).unwrap().into_luma16();
    for (a, b) in d16.as_raw().iter().zip(&depth) {
        assert!((*a as f64 * 0.1 - *b as f64).abs() <= 0.05 + 1e-3, "{a} vs {b}");
    }
    // --sample-shading shades every sample: the same picture but for edges and small features.
    let c3 = p("c3.png");
    let out = render(&["--out", &c3, "--sample-shading"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (a, b) = (image::open(&c2).unwrap().to_rgb8(), image::open(&c3).unwrap().to_rgb8());
    let diff: f64 = a.as_raw().iter().zip(b.as_raw()).map(|(x, y)| (*x as f64 - *y as f64).abs()).sum();
    let mean = diff / a.as_raw().len() as f64;
    assert!(a != b && mean < 0.5, "mean |diff| {mean} DN");
    // --ring-shadows: the ring's lamps shade the part's own creases, only ever darker.
    let c4 = p("c4.png");
    let out = render(&["--out", &c4, "--ring-shadows"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let d = image::open(&c4).unwrap().to_rgb8();
    let darker = a.as_raw().iter().zip(d.as_raw()).filter(|(x, y)| **y + 8 < **x).count();
    let brighter = a.as_raw().iter().zip(d.as_raw()).filter(|(x, y)| **y > **x + 1).count();
    assert!(darker > 100 && brighter == 0, "{darker} values darker, {brighter} brighter");
    let out = render(&["--out", &p("c5.png"), "--ring-shadows", "--ring", "20"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--ring-shadows"));
    // Behind the camera: a clear error, nothing written.
    let out = photopose(&[
        "render",
        "--mesh",
        mesh,
        "--camera",
        calib,
        "--pose",
        r#"{"rvec":[0,0,0],"tvec":[0,0,-100]}"#,
        "--out",
        &p("bad.png"),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("behind the camera"));
    assert!(!std::path::Path::new(&p("bad.png")).exists());
}

#[test]
fn texture_analyse_json_and_plot() {
    let dir = tempfile::tempdir().unwrap();
    let plot = dir.path().join("psd.png");
    let v = photopose_json(&[
        "texture",
        "analyse",
        data("surface/x3ptools/sample-land.x3p").to_str().unwrap(),
        "--json",
        "--plot",
        plot.to_str().unwrap(),
    ]);
    assert_eq!((v["nx"].as_u64(), v["ny"].as_u64()), (Some(918), Some(256)));
    // Plane removal: the numpy reference values of tests/integration/surfaces.rs.
    assert!((v["iso"]["sq"].as_f64().unwrap() - 33.64027570219823).abs() < 1e-6);
    assert!(!v["peaks"].as_array().unwrap().is_empty());
    let img = image::open(&plot).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (800, 500));
    // The curve is drawn: some blue pixels.
    assert!(img.pixels().filter(|p| p[2] > 200 && p[0] < 80 && p[1] < 80).count() > 300);
    let bad = photopose(&["texture", "analyse", data("calib/left_intrinsics.yml").to_str().unwrap()]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("unknown surface format"));
}

/// `texture synth --pbf` writes three skins of maps with a manifest, reports Sa rising from
/// up-skin to down-skin, and `render --maps` draws a part with them; `--from` a measured
/// SUR keeps its Sq; a broken surface is a named error with exit 1.
#[test]
fn texture_synth_and_render_with_maps() {
    let dir = tempfile::tempdir().unwrap();
    let maps = dir.path().join("maps");
    let v = photopose_json(&[
        "texture",
        "synth",
        "--pbf",
        "--size",
        "256",
        "--pitch",
        "0.004",
        "--texel",
        "0.008",
        "--out",
        maps.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!((v["maps_size"].as_u64(), v["texel_mm"].as_f64()), (Some(128), Some(0.008)));
    let sa: Vec<f64> = v["skins"].as_array().unwrap().iter().map(|k| k["iso"]["sa"].as_f64().unwrap()).collect();
    assert!(sa.len() == 3 && sa[0] < sa[1] && sa[1] < sa[2], "{sa:?}");
    for skin in ["up", "wall", "down"] {
        for m in ["normal.png", "albedo.png", "roughness.png", "height.png", "height.exr"] {
            assert!(maps.join(format!("{skin}_{m}")).is_file(), "{skin}_{m}");
        }
    }
    let img = dir.path().join("part.png");
    let out = photopose(&[
        "render",
        "--mesh",
        data("meshes/oasis_nist/NIST_Test_Artifact_ver3b.stl").to_str().unwrap(),
        "--origin",
        "bbox",
        "--camera",
        data("calib/left_intrinsics.yml").to_str().unwrap(),
        "--pose",
        r#"{"rvec": [2.4, 0, 0], "tvec": [0, 0, 450]}"#,
        "--maps",
        maps.to_str().unwrap(),
        "--out",
        img.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let lum = image::open(&img).unwrap().to_luma8();
    assert!(lum.pixels().filter(|p| p[0] > 40).count() > 5000);
    // Thin-lens defocus: focused in front of the lens is refused, naming the setting, and
    // leaves no image; a real focus distance renders.
    let (nist, calib) = (data("meshes/oasis_nist/NIST_Test_Artifact_ver3b.stl"), data("calib/left_intrinsics.yml"));
    let base = [
        "render",
        "--mesh",
        nist.to_str().unwrap(),
        "--origin",
        "bbox",
        "--camera",
        calib.to_str().unwrap(),
        "--pose",
        r#"{"rvec": [2.4, 0, 0], "tvec": [0, 0, 450]}"#,
        "--f-number",
        "2",
    ];
    let bad = dir.path().join("bad_focus.png");
    let out = photopose(&[&base[..], &["--focus", "0.5", "--out", bad.to_str().unwrap()]].concat());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("focus_mm"), "{err}");
    assert!(!bad.exists());
    let soft = dir.path().join("defocused.png");
    let out = photopose(&[&base[..], &["--focus", "300", "--out", soft.to_str().unwrap()]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(image::open(&soft).is_ok());

    let land = dir.path().join("sur");
    let v = photopose_json(&[
        "texture",
        "synth",
        "--from",
        data("surface/surfalize/test_uncompressed.sur").to_str().unwrap(),
        "--size",
        "256",
        "--out",
        land.to_str().unwrap(),
        "--json",
    ]);
    let sq = v["skins"][0]["iso"]["sq"].as_f64().unwrap();
    assert!((sq - 0.05574256381518751).abs() < 0.05 * 0.0557, "Sq {sq}");

    let broken = dir.path().join("broken.sur");
    std::fs::write(&broken, b"DIGITAL SURF but far too short").unwrap();
    let bad = photopose(&["texture", "synth", "--from", broken.to_str().unwrap(), "--out", land.to_str().unwrap()]);
    assert_eq!(bad.status.code(), Some(1));
    let e = String::from_utf8_lossy(&bad.stderr);
    assert!(e.contains("broken.sur") && e.contains("512-byte"), "{e}");
}
