//! The refiner's error type.

use thiserror::Error;

/// Why a refinement could not run. A refinement that runs but finds no support in the image
/// is not an error: it returns [`crate::Refined`] with `converged: false` and the reason.
#[derive(Debug, Error)]
pub enum RefineError {
    /// An input value is out of range; names the field.
    #[error("{field}: {message}")]
    Invalid {
        /// The field or argument at fault.
        field: String,
        /// What is wrong with it.
        message: String,
    },
    /// The image does not have the calibration's size.
    #[error("image is {got_w} x {got_h} px but the calibration describes {want_w} x {want_h} px")]
    ImageSize {
        /// Image width.
        got_w: u32,
        /// Image height.
        got_h: u32,
        /// Calibration width.
        want_w: u32,
        /// Calibration height.
        want_h: u32,
    },
    /// A BOP file could not be read or holds a bad value.
    #[error("{path}: {message}")]
    Bop {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        message: String,
    },
}

impl RefineError {
    /// An input-validation error for `field`.
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Invalid { field: field.into(), message: message.into() }
    }
}
