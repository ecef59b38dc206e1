//! The hostile-input corpus (tests/hostile/cases.toml): every malformed or edge-case input
//! gives its stated outcome without a panic, a hang, a signal, more than 2 GB of memory or
//! a half-written output.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde::Deserialize;

use crate::common::repo_root;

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
    pub stderr: String,
    pub peak_rss_kb: u64,
    pub timed_out: bool,
}

/// Run `photopose args` with a timeout, sampling the child's peak resident memory (VmHWM).
pub fn run_bounded(args: &[String], timeout: Duration) -> Run {
    let stderr_file = tempfile::NamedTempFile::new().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_photopose"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(stderr_file.reopen().unwrap())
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
    let Ok(status) = Command::new("python3").arg(tests_dir.join("hostile/make_corpus.py")).status() else {
        eprintln!("python3 not found: skipping the generator check");
        return;
    };
    assert!(status.success());
    for e in std::fs::read_dir(root.join("tests/hostile/files")).unwrap() {
        let e = e.unwrap();
        let made = tests_dir.join("hostile/files").join(e.file_name());
        assert_eq!(std::fs::read(e.path()).unwrap(), std::fs::read(&made).unwrap_or_default(), "{:?}", e.file_name());
    }
}
