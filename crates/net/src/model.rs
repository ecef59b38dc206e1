//! The paper's family of pose-regression CNNs, configurable (serde).
//!
//! Six convolutional blocks, each simple (3x3 conv, BatchNorm, ReLU, 2x max-pool) or
//! residual (the same, plus a skip connection projected by a 1x1 conv and BatchNorm, added
//! before the ReLU, so the pooling downsamples both), then one or two dense layers
//! regressing the pose.

use serde::{Deserialize, Serialize};
use tch::Tensor;
use tch::nn::{self, ModuleT};

use photopose_dataset::loader::InputSpec;

/// Convolutional block type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Block {
    /// Conv-BN-ReLU-pool.
    Simple,
    /// Conv-BN + downsampled skip, ReLU, pool.
    Residual,
}

/// What the network regresses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Head {
    /// The paper's six normalised values (x, y, z, pitch, roll, yaw).
    Euler,
    /// Normalised x, y, z and the 6D continuous rotation (first two columns of the
    /// stage-frame rotation, Zhou et al. 2019): no wrap-around at +-180 degrees.
    SixD,
}

impl Head {
    /// Outputs of the last layer.
    pub fn outputs(self) -> i64 {
        match self {
            Head::Euler => 6,
            Head::SixD => 9,
        }
    }
}

/// A network configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Input size and channels.
    pub input: InputSpec,
    /// Output channels of the six convolutional blocks.
    pub widths: Vec<i64>,
    /// Block type.
    pub block: Block,
    /// Dense layers: 1 (straight to the outputs) or 2 (a hidden layer of `hidden` units).
    pub dense_layers: u32,
    /// Units of the hidden dense layer.
    pub hidden: i64,
    /// Dropout before the dense layers (0 = none).
    pub dropout: f64,
    /// Rotation head.
    pub head: Head,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            input: InputSpec { width: 128, height: 128, channels: 3 },
            widths: vec![16, 32, 48, 64, 96, 128],
            block: Block::Simple,
            dense_layers: 1,
            hidden: 256,
            dropout: 0.0,
            head: Head::Euler,
        }
    }
}

impl ModelConfig {
    /// Check the configuration.
    pub fn validate(&self) -> Result<(), String> {
        if self.widths.len() != 6 || self.widths.iter().any(|&w| w < 1) {
            return Err(format!("widths: six positive channel counts, got {:?}", self.widths));
        }
        let min = 64;
        if self.input.width < min || self.input.height < min || ![1, 3].contains(&self.input.channels) {
            return Err(format!("input: at least {min} x {min} px (six 2x poolings) and 1 or 3 channels"));
        }
        if !(1..=2).contains(&self.dense_layers) || self.hidden < 1 || !(0.0..1.0).contains(&self.dropout) {
            return Err("dense_layers 1 or 2, hidden >= 1, dropout in [0, 1)".into());
        }
        Ok(())
    }
}

#[derive(Debug)]
struct ConvBlock {
    conv: nn::Conv2D,
    bn: nn::BatchNorm,
    skip: Option<(nn::Conv2D, nn::BatchNorm)>,
}

impl ConvBlock {
    fn new(p: nn::Path, cin: i64, cout: i64, block: Block) -> Self {
        let cfg = nn::ConvConfig { padding: 1, bias: false, ..Default::default() };
        let conv = nn::conv2d(&p / "conv", cin, cout, 3, cfg);
        let bn = nn::batch_norm2d(&p / "bn", cout, Default::default());
        let skip = (block == Block::Residual).then(|| {
            let c = nn::ConvConfig { stride: 1, bias: false, ..Default::default() };
            (nn::conv2d(&p / "skip", cin, cout, 1, c), nn::batch_norm2d(&p / "skip_bn", cout, Default::default()))
        });
        Self { conv, bn, skip }
    }

    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        let mut y = x.apply(&self.conv).apply_t(&self.bn, train);
        if let Some((c, b)) = &self.skip {
            y += x.apply(c).apply_t(b, train);
        }
        y.relu().max_pool2d([2, 2], [2, 2], [0, 0], [1, 1], false)
    }
}

/// The network.
#[derive(Debug)]
pub struct PoseNet {
    blocks: Vec<ConvBlock>,
    dense: Vec<nn::Linear>,
    dropout: f64,
    device: tch::Device,
}

impl PoseNet {
    /// Build the layers under `p`.
    pub fn new(p: &nn::Path, cfg: &ModelConfig) -> Self {
        let mut cin = cfg.input.channels as i64;
        let mut blocks = Vec::new();
        for (i, &w) in cfg.widths.iter().enumerate() {
            blocks.push(ConvBlock::new(p / format!("block{i}"), cin, w, cfg.block));
            cin = w;
        }
        let (fw, fh) = (cfg.input.width as i64 >> 6, cfg.input.height as i64 >> 6);
        let flat = cin * fw * fh;
        let out = cfg.head.outputs();
        let dense = if cfg.dense_layers == 2 {
            vec![
                nn::linear(p / "dense0", flat, cfg.hidden, Default::default()),
                nn::linear(p / "dense1", cfg.hidden, out, Default::default()),
            ]
        } else {
            vec![nn::linear(p / "dense0", flat, out, Default::default())]
        };
        Self { blocks, dense, dropout: cfg.dropout, device: p.device() }
    }
}

impl PoseNet {
    /// The device the weights live on.
    pub fn device(&self) -> tch::Device {
        self.device
    }
}

impl ModuleT for PoseNet {
    fn forward_t(&self, xs: &Tensor, train: bool) -> Tensor {
        let mut x = xs.shallow_clone();
        for b in &self.blocks {
            x = b.forward_t(&x, train);
        }
        let mut x = x.flatten(1, -1);
        if self.dropout > 0.0 {
            x = x.dropout(self.dropout, train);
        }
        for (i, d) in self.dense.iter().enumerate() {
            x = x.apply(d);
            if i + 1 < self.dense.len() {
                x = x.relu();
            }
        }
        x
    }
}

/// Number of trainable parameters of a variable store.
pub fn parameter_count(vs: &nn::VarStore) -> i64 {
    vs.trainable_variables().iter().map(|t| t.numel() as i64).sum()
}

/// Numerically stable LogCosh, averaged: log(cosh x) = |x| + log1p(exp(-2|x|)) - ln 2.
pub fn log_cosh(pred: &Tensor, target: &Tensor) -> Tensor {
    let a = (pred - target).abs();
    (&a + (a.neg() * 2.0).exp().log1p() - std::f64::consts::LN_2).mean(tch::Kind::Float)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn log_cosh_matches_the_definition_and_stays_finite() {
        let p = Tensor::from_slice(&[0.0f32, 0.5, -2.0, 100.0, -1000.0]);
        let t = Tensor::zeros([5], (Kind::Float, Device::Cpu));
        let got = log_cosh(&p, &t).double_value(&[]);
        let want: f64 = [0.0f64, 0.5, -2.0].iter().map(|x: &f64| x.cosh().ln()).sum::<f64>()
            + (100.0 - std::f64::consts::LN_2)
            + (1000.0 - std::f64::consts::LN_2);
        assert!((got - want / 5.0).abs() < 1e-4, "{got} vs {}", want / 5.0);
    }

    #[test]
    fn shapes_and_parameter_counts() {
        for (block, dense, head) in [(Block::Simple, 1, Head::Euler), (Block::Residual, 2, Head::SixD)] {
            let cfg = ModelConfig { block, dense_layers: dense, head, ..ModelConfig::default() };
            let vs = nn::VarStore::new(Device::Cpu);
            let net = PoseNet::new(&vs.root(), &cfg);
            let x = Tensor::rand([2, 3, 128, 128], (Kind::Float, Device::Cpu));
            let y = net.forward_t(&x, false);
            assert_eq!(y.size(), vec![2, head.outputs()]);
            // By hand: conv 3x3 (no bias) + BN (2 per channel) per block, the dense layers.
            let w = &cfg.widths;
            let mut n = 0i64;
            let mut cin = 3;
            for &c in w {
                n += cin * c * 9 + 2 * c;
                if block == Block::Residual {
                    n += cin * c + 2 * c;
                }
                cin = c;
            }
            let flat = 128 * 2 * 2;
            n += if dense == 2 { flat * 256 + 256 + 256 * 9 + 9 } else { flat * 6 + 6 };
            assert_eq!(parameter_count(&vs), n);
        }
    }
}
