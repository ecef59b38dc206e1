//! Checking a safetensors weights file in Rust before a C++ library (libtorch) reads it.

use crate::limits::{Exceeded, check_limit};

/// Why a weights file was refused.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    /// The header or the tensor offsets are malformed.
    #[error("not a safetensors file: {0}")]
    Format(String),
    /// More values than [`crate::limits::MAX_NET_PARAMETERS`].
    #[error(transparent)]
    TooLarge(#[from] Exceeded),
}

/// The number of values in a safetensors file's tensors, after checking that its header
/// parses and every tensor lies inside the data (the safetensors crate's own checks), and
/// that the total is within [`crate::limits::MAX_NET_PARAMETERS`].
pub fn check_safetensors(bytes: &[u8]) -> Result<u128, WeightsError> {
    let st = safetensors::SafeTensors::deserialize(bytes).map_err(|e| WeightsError::Format(e.to_string()))?;
    let values: u128 = st
        .tensors()
        .iter()
        .map(|(_, t)| t.shape().iter().fold(1u128, |n, &d| n.saturating_mul(d as u128)))
        .fold(0u128, u128::saturating_add);
    check_limit("values in the weights", values, "MAX_NET_PARAMETERS")?;
    Ok(values)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn headers_that_lie_are_refused() {
        // An 8-byte length far beyond the file.
        let mut b = u64::MAX.to_le_bytes().to_vec();
        b.extend_from_slice(b"{}");
        assert!(matches!(check_safetensors(&b), Err(WeightsError::Format(_))));
        // A tensor whose offsets leave the data.
        let header = br#"{"w":{"dtype":"F32","shape":[1000000],"data_offsets":[0,4000000]}}"#;
        let mut b = (header.len() as u64).to_le_bytes().to_vec();
        b.extend_from_slice(header);
        b.extend_from_slice(&[0u8; 16]);
        assert!(matches!(check_safetensors(&b), Err(WeightsError::Format(_))));
        // A consistent file.
        let header = br#"{"w":{"dtype":"F32","shape":[2,2],"data_offsets":[0,16]}}"#;
        let mut b = (header.len() as u64).to_le_bytes().to_vec();
        b.extend_from_slice(header);
        b.extend_from_slice(&[0u8; 16]);
        assert_eq!(check_safetensors(&b).unwrap(), 4);
    }
}
