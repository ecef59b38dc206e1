//! Configuration of a training run: the optimiser, augmentation and schedule
//! ([`TrainConfig`]), and the TOML file that pairs them with a network ([`RunConfig`]).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::NetError;
use crate::model::ModelConfig;

/// The optimiser.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Optimiser {
    /// Adam.
    Adam,
    /// Stochastic gradient descent with momentum.
    Sgd,
}

/// Label-preserving augmentation of the training images.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Augment {
    /// Brightness factor uniform in [1 - b, 1 + b].
    pub brightness: f64,
    /// Contrast factor about the image mean, uniform in [1 - c, 1 + c].
    pub contrast: f64,
    /// Standard deviation of added Gaussian noise (images in [0, 1]).
    pub noise: f64,
    /// Per-channel gain uniform in [1 - g, 1 + g] (white balance, lamp colour).
    pub channel_gain: f64,
    /// Tone curve: the image raised to a power whose logarithm is uniform in
    /// [-ln(1 + g), ln(1 + g)].
    pub gamma: f64,
    /// Amplitude of a smooth illumination field: a 3 x 3 grid of factors uniform in
    /// [1 - a, 1 + a], bilinearly spread over the image (light falling off across the view).
    pub illumination: f64,
}

impl Default for Augment {
    fn default() -> Self {
        Self { brightness: 0.2, contrast: 0.2, noise: 0.02, channel_gain: 0.0, gamma: 0.0, illumination: 0.0 }
    }
}

impl Augment {
    /// The default plus per-channel gain 0.15, tone curve 0.4 and illumination field 0.4:
    /// measured to lower the error under other lighting and on Cycles renders without
    /// costing the in-domain error (docs/robustness.md).
    pub fn photometric() -> Self {
        Self { channel_gain: 0.15, gamma: 0.4, illumination: 0.4, ..Self::default() }
    }

    /// Check every value; errors name the field.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v, max) in [
            ("brightness", self.brightness, 1.0),
            ("contrast", self.contrast, 1.0),
            ("noise", self.noise, 1.0),
            ("channel_gain", self.channel_gain, 1.0),
            ("gamma", self.gamma, 4.0),
            ("illumination", self.illumination, 1.0),
        ] {
            if !(0.0..=max).contains(&v) {
                return Err(format!("train.augment.{name} = {v}: must be 0 to {max}"));
            }
        }
        Ok(())
    }
}

/// Training settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Optimiser.
    pub optimiser: Optimiser,
    /// Learning rate.
    pub lr: f64,
    /// Momentum (SGD).
    pub momentum: f64,
    /// Batch size.
    pub batch: usize,
    /// L2 weight decay.
    pub weight_decay: f64,
    /// Stop after this many epochs without a better validation loss.
    pub patience: usize,
    /// At most this many epochs.
    pub max_epochs: usize,
    /// Seed of initialisation, shuffling, augmentation and dropout.
    pub seed: u64,
    /// Augmentation.
    pub augment: Augment,
    /// libtorch intra-op threads (0: libtorch's default).
    pub threads: i32,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            optimiser: Optimiser::Adam,
            lr: 1e-4,
            momentum: 0.9,
            batch: 64,
            weight_decay: 0.0,
            patience: 10,
            max_epochs: 100,
            seed: 1,
            augment: Augment::default(),
            threads: 0,
        }
    }
}

/// A training config file: `[model]` and `[train]` tables.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// The network.
    pub model: ModelConfig,
    /// The training.
    pub train: TrainConfig,
}

impl RunConfig {
    /// Read a config file (TOML) and check its model.
    pub fn load(path: &Path) -> Result<Self, NetError> {
        let text = photopose_io::bounded::read_text(path).map_err(|e| NetError::file(path, e.to_string()))?;
        let c: RunConfig =
            toml::from_str(&text).map_err(|e| NetError::file(path, format!("not a training config: {e}")))?;
        c.model.validate().map_err(|e| NetError::file(path, format!("[model] {e}")))?;
        c.train.augment.validate().map_err(|e| NetError::file(path, e))?;
        Ok(c)
    }
}
