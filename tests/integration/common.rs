//! Shared helpers: where the real test data lives, and running the built binary.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The shared data folder (`PHOTOPOSE_TEST_DATA` or `<repo>/../shared/data`).
pub fn data_dir() -> PathBuf {
    let dir = std::env::var_os("PHOTOPOSE_TEST_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"));
    assert!(
        dir.join("SOURCES.tsv").is_file(),
        "test data not found at {}; set PHOTOPOSE_TEST_DATA to the shared data folder",
        dir.display()
    );
    dir
}

/// A file of the shared data.
pub fn data(rel: &str) -> PathBuf {
    data_dir().join(rel)
}

/// The repository root.
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Run the `photopose` binary with arguments.
pub fn photopose(args: &[&str]) -> Output {
    photopose_env(args, &[])
}

/// Run the `photopose` binary with arguments and extra environment.
pub fn photopose_env(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_photopose"));
    cmd.args(args).env("NODEVICE_SELECT", "1");
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().expect("run photopose")
}

/// Stdout of a successful run parsed as JSON (panics with stderr otherwise).
pub fn photopose_json(args: &[&str]) -> serde_json::Value {
    let out = photopose(args);
    assert!(out.status.success(), "photopose {args:?} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("JSON output")
}

/// Every line of a JSON Lines file, parsed (panics naming the file otherwise).
pub fn jsonl<T: serde::de::DeserializeOwned>(path: &Path) -> Vec<T> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines().map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).collect()
}

/// Every file under `dir` (relative path -> SHA-256).
pub fn tree(dir: &Path) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().to_string_lossy().into_owned();
                out.insert(rel, photopose_dataset::store::sha256_hex(&std::fs::read(&p).unwrap()));
            }
        }
    }
    out
}

/// The bundled rig with `edit` applied, as TOML: tests change the typed rig, not its text.
pub fn rig_toml(edit: impl FnOnce(&mut photopose_dataset::rig::Rig)) -> String {
    let mut rig = photopose_dataset::rig::Rig::default_rig();
    edit(&mut rig);
    rig.to_toml()
}

/// A pinhole version of a rig's inline camera (BOP holds no distortion).
pub fn pinhole(rig: &mut photopose_dataset::rig::Rig) {
    let cam = rig.camera.inline.as_mut().expect("the bundled rig has an inline camera");
    cam.model = "pinhole".into();
    cam.distortion.clear();
}

/// Copy the folder `from` (recursively) to `to`.
pub fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &to.join(e.file_name()));
        } else {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}

/// A dataset of the bundled `pyramid` in `dir/d`, rendered on `rig` (TOML, written as
/// `dir/rig.toml`) with `dataset generate` and the extra `args` (count, seed, outputs).
pub fn pyramid_dataset(dir: &Path, rig: &str, args: &[&str]) -> PathBuf {
    let rig_path = dir.join("rig.toml");
    std::fs::write(&rig_path, rig).unwrap();
    let d = dir.join("d");
    let mut all = vec!["dataset", "generate", "--rig", rig_path.to_str().unwrap(), "--artefact", "pyramid"];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--json", "--out", d.to_str().unwrap()]);
    photopose_json(&all);
    d
}
