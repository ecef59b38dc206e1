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

/// How the learning rate changes over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LrSchedule {
    /// `lr` throughout.
    #[default]
    Constant,
    /// Cosine annealing over `max_epochs`: epoch e (from 1) trains at
    /// `lr * (1 + cos(pi * (e - 1) / max_epochs)) / 2`, from `lr` down to nearly 0. A resumed
    /// run given more epochs follows the schedule of its new `max_epochs`.
    Cosine,
}

impl LrSchedule {
    /// The learning rate of `epoch` (from 1) of a run of `max_epochs` at base rate `lr`.
    pub fn lr(self, lr: f64, epoch: usize, max_epochs: usize) -> f64 {
        match self {
            Self::Constant => lr,
            Self::Cosine => {
                let progress = (epoch.saturating_sub(1) as f64 / max_epochs.max(1) as f64).min(1.0);
                lr * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos())
            }
        }
    }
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
    /// Share of the training inputs mirrored left-right. Their translation targets are
    /// mirrored with them (the model origin's pixel mirrored about the centre line, at the
    /// same depth) and their rotation is left out of the loss (a mirrored part is another
    /// part), so the translation learns the part's outline on either side and not which
    /// side the light comes from.
    pub mirror: f64,
    /// Share mirrored upside down, in the same way (drawn independently of `mirror`).
    pub flip: f64,
    /// Mirror (`mirror`, `flip`) in the first this many epochs only, so that the later ones
    /// train the rotation on every input; absent: in every epoch.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mirror_epochs: Option<usize>,
}

impl Default for Augment {
    fn default() -> Self {
        Self {
            brightness: 0.2,
            contrast: 0.2,
            noise: 0.02,
            channel_gain: 0.0,
            gamma: 0.0,
            illumination: 0.0,
            mirror: 0.0,
            flip: 0.0,
            mirror_epochs: None,
        }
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
            ("mirror", self.mirror, 1.0),
            ("flip", self.flip, 1.0),
        ] {
            if !(0.0..=max).contains(&v) {
                return Err(format!("train.augment.{name} = {v}: must be 0 to {max}"));
            }
        }
        if self.mirror_epochs == Some(0) {
            return Err(
                "train.augment.mirror_epochs = 0: must be at least 1 (leave it out to mirror in every epoch)".into()
            );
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
    /// Learning rate (the base rate of `lr_schedule`).
    pub lr: f64,
    /// How the learning rate changes over the epochs.
    pub lr_schedule: LrSchedule,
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
    /// Before the best weights are saved, remove their mean error on the (un-augmented)
    /// validation images from the output layer's bias of the three translation outputs: a
    /// network trained on augmented batches otherwise keeps an offset, mostly in depth, that
    /// differs from run to run (docs/robustness.md).
    pub calibrate_translation: bool,
    /// Decay per optimiser step of an exponential moving average of the weights (0: off):
    /// the average, over about the last `1 / (1 - decay)` steps, is what each epoch is
    /// validated on and what the bundle keeps (module [`crate::average`]).
    #[serde(skip_serializing_if = "is_zero")]
    pub ema_decay: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            optimiser: Optimiser::Adam,
            lr: 1e-4,
            lr_schedule: LrSchedule::Constant,
            momentum: 0.9,
            batch: 64,
            weight_decay: 0.0,
            patience: 10,
            max_epochs: 100,
            seed: 1,
            augment: Augment::default(),
            threads: 0,
            calibrate_translation: true,
            ema_decay: 0.0,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cosine_anneals_from_the_base_rate_to_nearly_zero() {
        let s = LrSchedule::Cosine;
        assert_eq!(s.lr(1e-3, 1, 60), 1e-3);
        assert!((s.lr(1e-3, 31, 60) - 0.5e-3).abs() < 1e-12, "half way: half the rate");
        let last = s.lr(1e-3, 60, 60);
        assert!(last > 0.0 && last < 1e-5, "{last}");
        // Falls every epoch, and stays at 0 past the end (a run given fewer epochs on resume).
        assert!((1..60).all(|e| s.lr(1e-3, e + 1, 60) < s.lr(1e-3, e, 60)));
        assert_eq!(s.lr(1e-3, 90, 60), 0.0);
        assert_eq!(LrSchedule::Constant.lr(1e-3, 60, 60), 1e-3);
    }

    #[test]
    fn configs_without_a_schedule_keep_a_constant_rate() {
        let c: RunConfig = toml::from_str("[train]\nlr = 0.001\n").unwrap();
        assert_eq!(c.train.lr_schedule, LrSchedule::Constant);
        let c: RunConfig = toml::from_str("[train]\nlr_schedule = \"cosine\"\n").unwrap();
        assert_eq!(c.train.lr_schedule, LrSchedule::Cosine);
        assert!(toml::from_str::<RunConfig>("[train]\nlr_schedule = \"linear\"\n").is_err());
    }
}
