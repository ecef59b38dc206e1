//! Paths that one file names for another (an OBJ's `mtllib`, a material's texture, a
//! label's image, a glTF buffer): resolved inside the naming file's folder, or refused.

use std::path::{Component, Path, PathBuf};

/// A path that would leave its folder, or is absolute, or names a URL.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{0}` is not a relative path inside the folder")]
pub struct Outside(pub String);

/// Join `rel` to `dir`, refusing absolute paths, `..` that climbs out of `dir`, URLs and
/// percent-encoded climbs. Backslashes count as separators (Windows-written files).
pub fn join_inside(dir: &Path, rel: &str) -> Result<PathBuf, Outside> {
    let refuse = || Outside(rel.to_string());
    let lower = rel.to_ascii_lowercase();
    if rel.is_empty() || rel.contains('\0') || lower.contains("://") || lower.contains("%2e") || lower.contains("%2f") {
        return Err(refuse());
    }
    let rel_norm = rel.replace('\\', "/");
    let p = Path::new(&rel_norm);
    let mut depth = 0i32;
    let mut out = dir.to_path_buf();
    for c in p.components() {
        match c {
            Component::Normal(s) => {
                depth += 1;
                out.push(s);
            }
            Component::CurDir => {}
            Component::ParentDir => {
                depth -= 1;
                if depth < 0 {
                    return Err(refuse());
                }
                out.pop();
            }
            Component::RootDir | Component::Prefix(_) => return Err(refuse()),
        }
    }
    if depth == 0 || rel_norm.len() >= 2 && rel_norm.as_bytes()[1] == b':' {
        return Err(refuse());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn climbs_urls_and_absolute_paths_are_refused() {
        let d = Path::new("/data/parts");
        assert_eq!(join_inside(d, "tex/a.png").unwrap(), Path::new("/data/parts/tex/a.png"));
        assert_eq!(join_inside(d, "a/../b.mtl").unwrap(), Path::new("/data/parts/b.mtl"));
        for bad in [
            "../../../../etc/passwd",
            "/etc/passwd",
            "a/../../b",
            "file:///etc/passwd",
            "%2e%2e/x",
            "C:/x",
            "..\\x",
            "",
        ] {
            assert!(join_inside(d, bad).is_err(), "{bad}");
        }
    }
}
