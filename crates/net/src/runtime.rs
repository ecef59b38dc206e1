//! The libtorch this process is linked against, found at run time.

use serde::Serialize;

/// The libtorch in use.
#[derive(Debug, Clone, Serialize)]
pub struct LibtorchInfo {
    /// Version string, e.g. "2.13.0" (from the installation's version file).
    pub version: Option<String>,
    /// Folder of the loaded `libtorch_cpu` shared library.
    pub library_dir: Option<String>,
    /// Intra-op threads libtorch will use.
    pub threads: i32,
    /// Whether CUDA devices are usable.
    pub cuda: bool,
    /// Whether oneDNN (MKL-DNN) is compiled in.
    pub mkldnn: bool,
    /// Whether OpenMP is compiled in.
    pub openmp: bool,
}

/// Describe the running libtorch. Runs a tiny tensor operation first, so a broken
/// installation fails here rather than in the middle of training.
pub fn libtorch_info() -> Result<LibtorchInfo, crate::NetError> {
    let t = tch::Tensor::f_ones([2, 2], (tch::Kind::Float, tch::Device::Cpu))?;
    let s = t.f_sum(tch::Kind::Float)?.f_double_value(&[])?;
    debug_assert_eq!(s, 4.0);
    let dir = loaded_library_dir();
    Ok(LibtorchInfo {
        version: dir.as_deref().and_then(read_version),
        library_dir: dir.map(|d| d.display().to_string()),
        threads: tch::get_num_threads(),
        cuda: tch::Cuda::is_available(),
        mkldnn: tch::utils::has_mkldnn(),
        openmp: tch::utils::has_openmp(),
    })
}

/// The folder holding the `libtorch_cpu` mapped into this process (Linux: /proc/self/maps).
fn loaded_library_dir() -> Option<std::path::PathBuf> {
    let maps = std::fs::read_to_string("/proc/self/maps").ok()?;
    maps.lines()
        .filter_map(|l| l.split_whitespace().nth(5))
        .find(|p| p.contains("libtorch_cpu."))
        .and_then(|p| std::path::Path::new(p).parent().map(|d| d.to_path_buf()))
}

/// Read the version of the installation whose `lib/` is `lib_dir`: a standalone libtorch
/// has `build-version`, a PyPI wheel has `version.py`.
fn read_version(lib_dir: &std::path::Path) -> Option<String> {
    let root = lib_dir.parent()?;
    if let Ok(v) = std::fs::read_to_string(root.join("build-version")) {
        return Some(v.trim().to_string());
    }
    let py = std::fs::read_to_string(root.join("version.py")).ok()?;
    py.lines()
        .find_map(|l| l.strip_prefix("__version__ = "))
        .map(|v| v.trim().trim_matches('\'').trim_matches('"').to_string())
}

#[cfg(test)]
mod tests {
    use tch::{Kind, Tensor};

    /// A 2x2 all-ones convolution over a 3x3 all-ones image, forward and backward, against
    /// values worked out by hand.
    #[test]
    fn conv_forward_backward_known_values() {
        let x = Tensor::ones([1, 1, 3, 3], (Kind::Float, tch::Device::Cpu)).set_requires_grad(true);
        let w = Tensor::ones([1, 1, 2, 2], (Kind::Float, tch::Device::Cpu)).set_requires_grad(true);
        let y = x.conv2d(&w, None::<Tensor>, [1, 1], [0, 0], [1, 1], 1);
        assert_eq!(y.size(), vec![1, 1, 2, 2]);
        assert_eq!(Vec::<f32>::try_from(y.flatten(0, -1)).unwrap(), vec![4.0; 4]);
        let loss = y.sum(Kind::Float);
        loss.backward();
        // Each weight sees 4 output positions of a ones image.
        assert_eq!(Vec::<f32>::try_from(w.grad().flatten(0, -1)).unwrap(), vec![4.0; 4]);
        // Each input pixel is covered by 1 (corner), 2 (edge) or 4 (centre) windows.
        assert_eq!(
            Vec::<f32>::try_from(x.grad().flatten(0, -1)).unwrap(),
            vec![1.0, 2.0, 1.0, 2.0, 4.0, 2.0, 1.0, 2.0, 1.0]
        );
    }

    #[test]
    fn reports_the_linked_libtorch() {
        let info = super::libtorch_info().unwrap();
        assert!(info.threads >= 1);
        assert_eq!(info.version.as_deref().map(|v| v.split('+').next().unwrap()), Some("2.13.0"), "{info:?}");
    }
}
