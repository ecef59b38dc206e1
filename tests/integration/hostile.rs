//! The hostile-input corpus (tests/hostile/cases.toml): every malformed or edge-case input
//! gives its stated outcome without a panic, a hang, a signal, more than 2 GB of memory or
//! a half-written output.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use serde::Deserialize;

use crate::common::{jsonl, repo_root};

#[derive(Deserialize)]
struct Corpus {
    case: Vec<Case>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Case {
    name: String,
    args: Vec<String>,
    expect: String,
    #[serde(default)]
    stderr: Vec<String>,
    /// Exit status of a refusal: 1 (the default; clap's own refusals exit 2).
    #[serde(default = "one")]
    status: i32,
    #[serde(default)]
    absent: Vec<String>,
}

fn one() -> i32 {
    1
}

/// What one run did.
pub struct Run {
    pub status: Option<i32>,
    /// Standard output and error, interleaved.
    pub stderr: String,
    pub peak_rss_kb: u64,
    pub timed_out: bool,
}

/// Run `photopose args` with a timeout, sampling the child's peak resident memory (VmHWM).
pub fn run_bounded(args: &[String], timeout: Duration) -> Run {
    // Standard output and error into one file (one descriptor: no write overwrites another).
    let stderr_file = tempfile::NamedTempFile::new().unwrap();
    let out = stderr_file.reopen().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_photopose"))
        .args(args)
        .stdout(out.try_clone().unwrap())
        .stderr(out)
        .spawn()
        .expect("run photopose");
    let status_path = format!("/proc/{}/status", child.id());
    let t0 = Instant::now();
    let mut peak = 0u64;
    let (status, timed_out) = loop {
        if let Ok(s) = std::fs::read_to_string(&status_path)
            && let Some(kb) = s.lines().find_map(|l| l.strip_prefix("VmHWM:"))
        {
            peak = peak.max(kb.trim().trim_end_matches("kB").trim().parse().unwrap_or(0));
        }
        if let Some(s) = child.try_wait().unwrap() {
            break (s, false);
        }
        if t0.elapsed() > timeout {
            let _ = child.kill();
            break (child.wait().unwrap(), true);
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    Run {
        status: status.code(),
        stderr: std::fs::read_to_string(stderr_file.path()).unwrap_or_default(),
        peak_rss_kb: peak,
        timed_out,
    }
}

#[test]
fn hostile_corpus_gives_each_stated_outcome() {
    let root = repo_root();
    let files = root.join("tests/hostile/files");
    let text = std::fs::read_to_string(root.join("tests/hostile/cases.toml")).unwrap();
    let corpus: Corpus = toml::from_str(&text).expect("cases.toml parses");
    assert!(corpus.case.len() >= 60, "{} cases", corpus.case.len());
    let mut failures = Vec::new();
    for case in &corpus.case {
        let tmp = tempfile::tempdir().unwrap();
        let subst = |s: &str| {
            s.replace("{files}", &files.display().to_string()).replace("{tmp}", &tmp.path().display().to_string())
        };
        let args: Vec<String> = case.args.iter().map(|a| subst(a)).collect();
        let r = run_bounded(&args, Duration::from_secs(60));
        let mut why = Vec::new();
        if r.timed_out {
            why.push("did not finish within 60 s".to_string());
        }
        if r.stderr.contains("panicked") || r.status == Some(101) {
            why.push("panicked".into());
        }
        match (case.expect.as_str(), r.status) {
            ("refused", Some(s)) if s == case.status => {}
            ("accepted", Some(0)) => {}
            ("refused" | "accepted", s) => why.push(format!("exit status {s:?}, expected {}", case.expect)),
            (other, _) => why.push(format!("unknown expectation `{other}`")),
        }
        for want in &case.stderr {
            if !r.stderr.contains(&subst(want)) {
                why.push(format!("stderr lacks `{want}`"));
            }
        }
        if r.peak_rss_kb > 2 << 20 {
            why.push(format!("peak memory {} MB", r.peak_rss_kb >> 10));
        }
        for p in &case.absent {
            if Path::new(&subst(p)).exists() {
                why.push(format!("left {p} behind"));
            }
        }
        if !why.is_empty() {
            failures.push(format!("{}: {}\n    stderr: {}", case.name, why.join("; "), r.stderr.trim()));
        }
    }
    assert!(failures.is_empty(), "{} of {} cases failed:\n{}", failures.len(), corpus.case.len(), failures.join("\n"));
}

#[test]
fn the_corpus_generator_reproduces_the_committed_files() {
    // The files are committed so the suite needs no Python; the generator says how each was made.
    let root = repo_root();
    let out = tempfile::tempdir().unwrap();
    let script = root.join("tests/hostile/make_corpus.py");
    let copy: PathBuf = out.path().join("hostile");
    std::fs::create_dir_all(copy.join("files")).unwrap();
    std::fs::copy(&script, copy.join("make_corpus.py")).unwrap();
    // The generator reads the bundled rig relative to itself: mirror that layout.
    let assets = out.path().join("assets/rig");
    std::fs::create_dir_all(&assets).unwrap();
    std::fs::copy(root.join("assets/rig/default.toml"), assets.join("default.toml")).unwrap();
    let tests_dir = out.path().join("tests");
    std::fs::create_dir_all(&tests_dir).unwrap();
    std::fs::rename(&copy, tests_dir.join("hostile")).unwrap();
    let status = Command::new("python3")
        .arg(tests_dir.join("hostile/make_corpus.py"))
        .status()
        .expect("python3 (standard library only) runs the corpus generator");
    assert!(status.success());
    for e in std::fs::read_dir(root.join("tests/hostile/files")).unwrap() {
        let e = e.unwrap();
        if e.file_name().to_string_lossy().starts_with("fuzz_") {
            continue; // inputs the fuzzers found, committed as they were minimised
        }
        let made = tests_dir.join("hostile/files").join(e.file_name());
        assert_eq!(std::fs::read(e.path()).unwrap(), std::fs::read(&made).unwrap_or_default(), "{:?}", e.file_name());
    }
}

/// A finished dataset of 6 samples at 128 x 96 (pinhole, so that it exports to BOP), with masks.
fn tiny_dataset(dir: &Path) -> PathBuf {
    let rig = crate::common::rig_toml(|r| {
        r.camera.image_size = Some([128, 96]);
        crate::common::pinhole(r);
        r.texture.size = 64;
    });
    crate::common::pyramid_dataset(dir, &rig, &["--count", "6", "--masks"])
}

fn edit_json(path: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(path, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
}

/// Run and check a refusal: exit 1, no panic, stderr or stdout naming what is wrong.
fn refused(args: &[String], want: &[&str], case: &str) -> Option<String> {
    let r = run_bounded(args, Duration::from_secs(120));
    let mut why = Vec::new();
    if r.timed_out || r.status != Some(1) || r.stderr.contains("panicked") {
        why.push(format!("exit {:?} (timed out: {})", r.status, r.timed_out));
    }
    for w in want {
        if !r.stderr.contains(w) {
            why.push(format!("lacks `{w}`"));
        }
    }
    (!why.is_empty()).then(|| format!("{case}: {}\n    stderr: {}", why.join("; "), r.stderr.trim()))
}

#[test]
fn hostile_datasets_are_refused_by_verify_and_export() {
    let dir = tempfile::tempdir().unwrap();
    let good = tiny_dataset(dir.path());
    let s = |p: &Path| p.display().to_string();
    // Each case: a name, how the copy is damaged, what verify must say.
    type Damage = Box<dyn Fn(&Path)>;
    let cases: Vec<(&str, Damage, Vec<&str>)> = vec![
        (
            "manifest claiming 1e12 samples",
            Box::new(|d: &Path| {
                edit_json(&d.join("manifest.json"), |m| m["count_per_artefact"] = 1_000_000_000_000u64.into())
            }),
            vec!["manifest.json", "MAX_SAMPLES"],
        ),
        (
            "manifest listing no artefacts",
            Box::new(|d: &Path| edit_json(&d.join("manifest.json"), |m| m["artefacts"] = serde_json::json!([]))),
            vec!["manifest.json", "no artefact"],
        ),
        (
            "label image leaving the dataset",
            Box::new(|d: &Path| edit_json(&d.join("labels/000002.json"), |l| l["image"] = "../../etc/hostname".into())),
            vec!["000002.json", "`image`", "../../etc/hostname"],
        ),
        (
            "label that is not JSON",
            Box::new(|d: &Path| std::fs::write(d.join("labels/000001.json"), b"\x00garbage{").unwrap()),
            vec!["000001.json", "bad label"],
        ),
        (
            "garbage labels.jsonl",
            Box::new(|d: &Path| std::fs::write(d.join("labels.jsonl"), b"{\"id\": 0}\nnot json\n").unwrap()),
            vec!["labels.jsonl", "line 1"],
        ),
        (
            "labels.jsonl disagreeing with a label",
            Box::new(|d: &Path| {
                let text = std::fs::read_to_string(d.join("labels.jsonl")).unwrap();
                std::fs::write(
                    d.join("labels.jsonl"),
                    text.replacen("\"visib_fract\":", "\"visib_fract\":0.5,\"x\":", 1),
                )
                .unwrap();
            }),
            vec!["labels.jsonl"],
        ),
        (
            "unfinalised dataset",
            Box::new(|d: &Path| edit_json(&d.join("manifest.json"), |m| m["complete"] = false.into())),
            vec!["not finalised"],
        ),
        (
            "truncated image",
            Box::new(|d: &Path| {
                let p = d.join("images/000003.png");
                let b = std::fs::read(&p).unwrap();
                std::fs::write(&p, &b[..b.len() / 2]).unwrap();
            }),
            vec!["images/000003.png"],
        ),
        (
            "truncated mask",
            Box::new(|d: &Path| {
                let p = d.join("mask/000004.png");
                let b = std::fs::read(&p).unwrap();
                std::fs::write(&p, &b[..b.len() / 2]).unwrap();
            }),
            vec!["mask/000004.png"],
        ),
        (
            "stray labels the manifest does not list",
            Box::new(|d: &Path| {
                std::fs::copy(d.join("labels/000000.json"), d.join("labels/000099.json")).unwrap();
            }),
            vec!["labels/", "does not list"],
        ),
    ];
    let mut failures = Vec::new();
    assert!(
        crate::common::photopose(&["dataset", "verify", &s(&good)]).status.success(),
        "the undamaged copy verifies"
    );
    for (name, damage, want) in &cases {
        let d = dir.path().join(name.replace(' ', "_"));
        std::fs::create_dir_all(&d).unwrap();
        crate::common::copy_dir(&good, &d);
        damage(&d);
        let r = run_bounded(&["dataset".into(), "verify".into(), s(&d)], Duration::from_secs(120));
        let text = r.stderr.clone();
        let bad =
            r.timed_out || r.status != Some(1) || text.contains("panicked") || want.iter().any(|w| !text.contains(w));
        if bad {
            failures.push(format!("{name}: exit {:?}, output: {}", r.status, text.trim()));
        }
    }
    // The export refuses a truncated image and a truncated mask rather than copy them.
    for (name, file, want) in [
        ("export of a truncated image", "images/000003.png", "differs from the hash"),
        ("export of a truncated mask", "mask/000004.png", "does not decode"),
    ] {
        let d = dir.path().join(name.replace(' ', "_"));
        std::fs::create_dir_all(&d).unwrap();
        crate::common::copy_dir(&good, &d);
        let p = d.join(file);
        let b = std::fs::read(&p).unwrap();
        std::fs::write(&p, &b[..b.len() / 2]).unwrap();
        let args =
            vec!["dataset".into(), "export-bop".into(), s(&d), s(&dir.path().join(format!("bop_{}", name.len())))];
        failures.extend(refused(&args, &[file, want], name));
    }
    assert!(failures.is_empty(), "{} of {} cases failed:\n{}", failures.len(), cases.len() + 2, failures.join("\n"));
}

#[test]
fn hostile_bundles_are_refused_before_any_allocation() {
    let dir = tempfile::tempdir().unwrap();
    let d = tiny_dataset(dir.path());
    let run = dir.path().join("run");
    let s = |p: &Path| p.display().to_string();
    crate::common::photopose_json(&[
        "train",
        "--data",
        &s(&d),
        "--out",
        &s(&run),
        "--input",
        "64x64",
        "--epochs",
        "1",
        "--batch",
        "4",
        "--json",
    ]);
    let good = run.join("bundle");
    let image = d.join("images/000000.png");
    let predict = |bundle: &Path, img: &Path| vec!["predict".to_string(), s(img), "--model".into(), s(bundle)];
    assert!(
        crate::common::photopose(&predict(&good, &image).iter().map(|a| a.as_str()).collect::<Vec<_>>())
            .status
            .success()
    );
    type Damage = Box<dyn Fn(&Path)>;
    let cases: Vec<(&str, Damage, Vec<&str>)> = vec![
        (
            "fewer artefact files than artefacts",
            Box::new(|b: &Path| edit_json(&b.join("bundle.json"), |m| m["artefact_files"] = serde_json::json!([]))),
            vec!["bundle.json", "artefact_files"],
        ),
        (
            "artefact file outside the bundle",
            Box::new(|b: &Path| {
                edit_json(&b.join("bundle.json"), |m| m["artefact_files"] = serde_json::json!(["../../etc/passwd"]))
            }),
            vec!["bundle.json", "artefact_files[0]"],
        ),
        (
            "absurd layer widths",
            Box::new(|b: &Path| {
                edit_json(&b.join("bundle.json"), |m| {
                    m["model"]["widths"] = serde_json::json!([100000, 100000, 100000, 100000, 100000, 100000])
                })
            }),
            vec!["bundle.json", "MAX_NET_PARAMETERS"],
        ),
        (
            "normalisation with min = max",
            Box::new(|b: &Path| {
                edit_json(&b.join("bundle.json"), |m| m["normalisation"]["max"] = m["normalisation"]["min"].clone())
            }),
            vec!["bundle.json", "normalisation"],
        ),
        (
            "zero quaternion",
            Box::new(|b: &Path| {
                edit_json(&b.join("bundle.json"), |m| {
                    m["cam_from_world_rotation"] = serde_json::json!([0.0, 0.0, 0.0, 0.0])
                })
            }),
            vec!["bundle.json", "cam_from_world_rotation"],
        ),
        (
            "weights that are not safetensors",
            Box::new(|b: &Path| {
                std::fs::write(b.join("weights.safetensors"), b"\xff\xff\xff\xff\xff\xff\xff\x7fnot a header").unwrap()
            }),
            vec!["weights.safetensors"],
        ),
        (
            "weights of another model",
            Box::new(|b: &Path| {
                edit_json(&b.join("bundle.json"), |m| m["model"]["widths"] = serde_json::json!([8, 8, 8, 8, 8, 8]))
            }),
            vec!["weights.safetensors", "do not fit"],
        ),
    ];
    let mut failures = Vec::new();
    for (name, damage, want) in &cases {
        let b = dir.path().join(name.replace(' ', "_"));
        std::fs::create_dir_all(&b).unwrap();
        crate::common::copy_dir(&good, &b);
        damage(&b);
        failures.extend(refused(&predict(&b, &image), want, name));
    }
    // Images the network cannot take: 1 x 1, and another aspect.
    for (name, w, h, want) in
        [("a 1 x 1 image", 1, 1, "smaller than"), ("an image of another aspect", 200, 100, "aspect")]
    {
        let p = dir.path().join(format!("{w}x{h}.png"));
        image::RgbImage::new(w, h).save(&p).unwrap();
        failures.extend(refused(&predict(&good, &p), &[want], name));
    }
    assert!(failures.is_empty(), "{} of {} cases failed:\n{}", failures.len(), cases.len() + 2, failures.join("\n"));
}

/// Start `photopose args`, kill it with SIGKILL after each delay in turn (restarting it each
/// time), then let a last run finish. With `progress` (a count the command raises as it
/// commits work, such as the epochs a training run has logged), every run but the first
/// waits for the count to rise past its value at the run's start before its delay begins:
/// each killed run commits some work and its kill lands that long after a commit, however
/// fast the machine is at that moment. Returns how many runs were killed before finishing.
fn kill_and_resume(args: &[String], delays_ms: &[u64], progress: Option<&dyn Fn() -> usize>) -> usize {
    let mut killed = 0;
    for (k, &ms) in delays_ms.iter().enumerate() {
        let at_start = progress.map(|p| p());
        let mut child = Command::new(env!("CARGO_BIN_EXE_photopose"))
            .args(args)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        if let (Some(p), Some(n)) = (progress, at_start.filter(|_| k > 0)) {
            let t = Instant::now();
            while child.try_wait().unwrap().is_none() && p() == n && t.elapsed() < Duration::from_secs(300) {
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        std::thread::sleep(Duration::from_millis(ms));
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap(); // SIGKILL
            killed += 1;
        }
        child.wait().unwrap();
    }
    let last = crate::common::photopose(&args.iter().map(|a| a.as_str()).collect::<Vec<_>>());
    assert!(last.status.success(), "{args:?}: {}", String::from_utf8_lossy(&last.stderr));
    killed
}

#[test]
fn training_killed_at_any_moment_resumes_byte_identical() {
    let dir = tempfile::tempdir().unwrap();
    let d = tiny_dataset(dir.path());
    let s = |p: &Path| p.display().to_string();
    let args = |out: &Path| -> Vec<String> {
        ["train", "--data", &s(&d), "--out", &s(out), "--input", "64x64", "--epochs", "12", "--batch", "2"]
            .iter()
            .map(|a| a.to_string())
            .collect()
    };
    let reference = dir.path().join("reference");
    let t0 = Instant::now();
    let r = crate::common::photopose(&args(&reference).iter().map(|a| a.as_str()).collect::<Vec<_>>());
    assert!(r.status.success());
    let whole = t0.elapsed().as_secs_f64();
    // The reference's own epoch times (training and validation, without the checkpoint).
    let epochs: Vec<f64> = jsonl::<serde_json::Value>(&reference.join("log.jsonl"))
        .iter()
        .map(|l| l["seconds"].as_f64().unwrap())
        .collect();
    let epoch_ms = 1000.0 * epochs.iter().sum::<f64>() / epochs.len() as f64;
    let startup_ms = 1000.0 * (whole - epochs.iter().sum::<f64>()).max(0.1) / 2.0;
    let killed_dir = dir.path().join("killed");
    // The first kill lands in start-up; each later one a fraction of an epoch after the
    // run's first commit of its own: early in the next epoch, late in it, and around the
    // checkpoint writes that end it.
    let delays: Vec<u64> = std::iter::once(startup_ms)
        .chain([0.05, 0.3, 0.6, 0.9, 0.97, 1.02].map(|f| f * epoch_ms))
        .map(|ms| ms as u64)
        .collect();
    let logged = || std::fs::read_to_string(killed_dir.join("log.jsonl")).map_or(0, |s| s.lines().count());
    let killed = kill_and_resume(&args(&killed_dir), &delays, Some(&logged));
    eprintln!("{killed} of {} runs killed (delays {delays:?} ms)", delays.len());
    assert!(killed >= 3, "only {killed} runs were killed before finishing (delays {delays:?} ms)");
    for sub in ["last", "bundle"] {
        let (a, b) = (crate::common::tree(&reference.join(sub)), crate::common::tree(&killed_dir.join(sub)));
        let keep = |m: std::collections::BTreeMap<String, String>| -> std::collections::BTreeMap<String, String> {
            // state.json and bundle.json carry per-epoch timings; the weights and optimiser
            // state carry everything that training computes.
            m.into_iter().filter(|(k, _)| k.ends_with(".safetensors")).collect()
        };
        assert_eq!(keep(a), keep(b), "{sub}/ differs after {killed} kills");
    }
}

#[test]
fn export_and_texture_synthesis_killed_at_any_moment_end_byte_identical() {
    let dir = tempfile::tempdir().unwrap();
    let d = tiny_dataset(dir.path());
    let s = |p: &Path| p.display().to_string();
    type Args<'a> = Box<dyn Fn(&Path) -> Vec<String> + 'a>;
    let runs: Vec<(&str, Args)> = vec![
        ("export-bop", Box::new(|out: &Path| vec!["dataset".into(), "export-bop".into(), s(&d), s(out)])),
        (
            "texture synth",
            Box::new(|out: &Path| {
                ["texture", "synth", "--pbf", "--size", "256", "--texel", "0.008", "--out", &s(out)]
                    .iter()
                    .map(|a| a.to_string())
                    .collect()
            }),
        ),
    ];
    for (name, args) in &runs {
        let reference = dir.path().join(format!("{}-ref", name.replace(' ', "_")));
        let r = crate::common::photopose(&args(&reference).iter().map(|a| a.as_str()).collect::<Vec<_>>());
        assert!(r.status.success(), "{name}: {}", String::from_utf8_lossy(&r.stderr));
        let killed_dir = dir.path().join(format!("{}-killed", name.replace(' ', "_")));
        kill_and_resume(&args(&killed_dir), &[40, 80, 120, 160, 200, 240], None);
        // The rerun removes the temporaries a kill left: the trees are the same, file for file.
        let (a, b) = (crate::common::tree(&reference), crate::common::tree(&killed_dir));
        assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>(), "{name}: other files");
        assert!(a == b, "{name}: a file differs after kills");
    }
}
