//! What every photopose reader and writer shares, so that each concern has one
//! implementation:
//!
//! - [`Invalid`]: the input-validation error, naming the field;
//! - [`limits`]: the input limits, defined and documented in one table, and the check that
//!   names the field and the limit;
//! - [`bounded`]: reading files and decompressing streams with a byte cap, so that a small
//!   hostile file cannot make a large allocation;
//! - [`paths`]: resolving a path a file names inside that file's own folder;
//! - [`xml`]: the one XML reader (depth, size and node limits, no DTD, no unknown entities);
//! - [`weights`]: a safetensors header checked in Rust before libtorch reads the file;
//! - [`atomic`]: writing a file through a temporary sibling and a rename, so that a killed
//!   process never leaves a half-written file under the final name.

pub mod atomic;
pub mod bounded;
mod invalid;
pub mod limits;
pub mod paths;
pub mod weights;
pub mod xml;

pub use invalid::Invalid;
pub use limits::{Exceeded, check_limit};
