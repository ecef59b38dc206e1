//! The paper's family of pose-regression CNNs, configurable (serde).
//!
//! Six convolutional blocks, each simple (3x3 conv, BatchNorm, ReLU, 2x max-pool) or
//! residual (the same, plus a skip connection projected by a 1x1 conv and BatchNorm, added
//! before the ReLU, so the pooling downsamples both), then one or two dense layers
//! regressing the pose.

use photopose_io::Invalid;
use serde::{Deserialize, Serialize};
use tch::nn::{self, ModuleT};
use tch::{Kind, Tensor};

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

/// A fixed (not learnt) transform of the input image before the first block.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InputTransform {
    /// The image as it is.
    #[default]
    None,
    /// One channel: the gradient magnitude (3 x 3 Sobel) of the log of the grey level, so
    /// that a gain on the light or the exposure leaves it unchanged and the network sees the
    /// part's edges rather than its shading.
    LogGradient,
}

impl InputTransform {
    /// Channels the first block sees for an input of `channels`.
    pub fn channels(self, channels: u32) -> i64 {
        match self {
            Self::None => i64::from(channels),
            Self::LogGradient => 1,
        }
    }
}

/// An [`InputTransform`] ready to run: its fixed kernels made once, on the network's device.
#[derive(Debug)]
pub struct InputStage {
    /// The x and y Sobel kernels as one 2-channel convolution (log gradient only).
    sobel: Option<Tensor>,
}

impl InputStage {
    /// The stage of `transform` on `device`.
    pub fn new(transform: InputTransform, device: tch::Device) -> Self {
        let sobel = (transform == InputTransform::LogGradient).then(|| {
            let x = [-1.0f32, 0.0, 1.0, -2.0, 0.0, 2.0, -1.0, 0.0, 1.0];
            let y = [-1.0f32, -2.0, -1.0, 0.0, 0.0, 0.0, 1.0, 2.0, 1.0];
            Tensor::from_slice(&[x, y].concat()).view([2, 1, 3, 3]).to_device(device)
        });
        Self { sobel }
    }

    /// Apply to a batch (N x C x H x W, values in [0, 1]); the output keeps the input's kind.
    pub fn apply(&self, x: &Tensor) -> Tensor {
        match &self.sobel {
            None => x.shallow_clone(),
            Some(k) => {
                // The offset keeps the dark background's noise from dominating the log.
                let l = (x.mean_dim([1i64].as_slice(), true, Kind::Float) + 0.05).log();
                let g = l.conv2d(k, None::<Tensor>, [1, 1], [1, 1], [1, 1], 1);
                let m = (g.square().sum_dim_intlist([1i64].as_slice(), true, Kind::Float) + 1e-6).sqrt();
                channels_last(&m.to_kind(x.kind()))
            }
        }
    }

    fn copy(&self) -> Self {
        Self { sobel: self.sobel.as_ref().map(Tensor::copy) }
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
    /// Object-centred input: the network sees a crop around the part and regresses the
    /// translation relative to it ([`photopose_dataset::crop`]); `None`: the whole image.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub crop: Option<photopose_dataset::crop::CropConfig>,
    /// A fixed transform of the input before the first block (default none).
    #[serde(default, skip_serializing_if = "is_default")]
    pub input_transform: InputTransform,
}

fn is_default(t: &InputTransform) -> bool {
    *t == InputTransform::None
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
            crop: None,
            input_transform: InputTransform::None,
        }
    }
}

impl ModelConfig {
    /// Check the configuration.
    pub fn validate(&self) -> Result<(), Invalid> {
        if self.widths.len() != 6 || self.widths.iter().any(|&w| w < 1) {
            return Err(Invalid::new("widths", format!("widths: six positive channel counts, got {:?}", self.widths)));
        }
        let min = 64;
        if self.input.width < min || self.input.height < min || ![1, 3].contains(&self.input.channels) {
            let message = format!("input: at least {min} x {min} px (six 2x poolings) and 1 or 3 channels");
            return Err(Invalid::new("input", message));
        }
        if !(1..=2).contains(&self.dense_layers) {
            return Err(Invalid::new("dense_layers", format!("dense_layers: 1 or 2, got {}", self.dense_layers)));
        }
        if self.hidden < 1 {
            return Err(Invalid::new("hidden", "hidden: at least 1"));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(Invalid::new("dropout", format!("dropout: in [0, 1), got {}", self.dropout)));
        }
        if let Some(c) = &self.crop {
            c.validate().map_err(|e| e.within("crop"))?;
            if self.input.width != self.input.height {
                let message =
                    format!("input: {} x {} px; a crop network's input is square", self.input.width, self.input.height);
                return Err(Invalid::new("input", message));
            }
        }
        if self.input.width > 4096 || self.input.height > 4096 {
            let message = format!("input: {} x {} px; at most 4096 x 4096", self.input.width, self.input.height);
            return Err(Invalid::new("input", message));
        }
        // Checked before any layer is allocated: a small bundle.json must not ask for gigabytes.
        photopose_io::check_limit(
            "parameters (upper bound from widths, hidden and input)",
            self.parameter_bound(),
            "MAX_NET_PARAMETERS",
        )
        .map_err(|e| Invalid::new("widths", e.to_string()))
    }

    /// An upper bound of the trainable parameters (every block counted with a skip
    /// convolution and batch norms), in u128 so that no configuration overflows it.
    pub fn parameter_bound(&self) -> u128 {
        let mut cin = self.input.channels as u128;
        let mut n = 0u128;
        for &w in &self.widths {
            let w = w.max(0) as u128;
            n += 10 * cin * w + 4 * w;
            cin = w;
        }
        let flat = cin * (self.input.width as u128 >> 6).max(1) * (self.input.height as u128 >> 6).max(1);
        let hidden = self.hidden.max(0) as u128;
        n + (flat + 1) * hidden.max(9) + (hidden + 1) * 9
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
        // Max-pooling and ReLU commute; pooling first runs the ReLU on a quarter of the data.
        y.max_pool2d([2, 2], [2, 2], [0, 0], [1, 1], false).relu()
    }

    /// The block as one convolution with bias: BatchNorm (eval statistics) folded into the
    /// 3x3 weights, and a residual block's 1x1 skip (folded too) added to their centre tap,
    /// which is exact because both convolutions see the same input and are summed.
    fn fused(&self) -> (Tensor, Tensor) {
        let (mut w, mut b) = fold_bn(&self.conv.ws, &self.bn);
        if let Some((c, bn)) = &self.skip {
            let (ws, bs) = fold_bn(&c.ws, bn);
            w += ws.constant_pad_nd([1, 1, 1, 1]);
            b += bs;
        }
        (w, b)
    }
}

/// BatchNorm epsilon (tch's default, used by every block).
const BN_EPS: f64 = 1e-5;

/// Fold an eval-mode BatchNorm into the bias-free convolution weights before it.
fn fold_bn(w: &Tensor, bn: &nn::BatchNorm) -> (Tensor, Tensor) {
    let scale = match &bn.ws {
        Some(g) => g / (&bn.running_var + BN_EPS).sqrt(),
        None => (&bn.running_var + BN_EPS).sqrt().reciprocal(),
    };
    let shift = match &bn.bs {
        Some(beta) => beta - &bn.running_mean * &scale,
        None => -(&bn.running_mean * &scale),
    };
    (w * scale.view([-1, 1, 1, 1]), shift)
}

/// Give a 4-D tensor channels-last (NHWC) strides, keeping its NCHW shape: libtorch's
/// oneDNN convolutions then run without layout conversions, as PyTorch's
/// `memory_format=torch.channels_last` does.
///
/// The strides are set explicitly: with one channel, NCHW and NHWC are the same bytes, and
/// a permuted copy would keep the NCHW strides, so that the first convolution after a
/// one-channel input, its batch norm and its pooling ran on libtorch's slower NCHW
/// kernels.
pub fn channels_last(x: &Tensor) -> Tensor {
    if x.dim() != 4 || is_channels_last(x) {
        return x.shallow_clone();
    }
    let nhwc = x.permute([0, 2, 3, 1]).contiguous();
    let [n, h, w, c] = nhwc.size()[..] else { unreachable!("a 4-D tensor") };
    nhwc.as_strided([n, c, h, w], [h * w * c, 1, w * c, c], None)
}

/// `n` cached images (C x H x W bytes each, as [`photopose_dataset::loader`] keeps them) as
/// the network's input: floats in [0, 1], channels-last.
pub fn input_tensor(bytes: &[u8], n: usize, spec: &InputSpec) -> Tensor {
    let shape = [n as i64, spec.channels as i64, spec.height as i64, spec.width as i64];
    channels_last(&(Tensor::from_slice(bytes).view(shape).to_kind(Kind::Float) / 255.0))
}

/// Whether a 4-D tensor has channels-last strides.
pub fn is_channels_last(x: &Tensor) -> bool {
    let (s, z) = (x.stride(), x.size());
    x.dim() == 4 && s[1] == 1 && s[3] == z[1] && s[2] == z[1] * z[3]
}

/// Re-lay every 4-D variable (the convolution weights) of a store channels-last, in place:
/// gradients and optimiser state then follow that layout.
pub fn vars_to_channels_last(vs: &nn::VarStore) {
    tch::no_grad(|| {
        for (_, mut v) in vs.variables() {
            if v.dim() == 4 {
                let cl = channels_last(&v);
                v.set_data(&cl);
            }
        }
    });
}

/// The network.
#[derive(Debug)]
pub struct PoseNet {
    input: InputStage,
    blocks: Vec<ConvBlock>,
    dense: Vec<nn::Linear>,
    dropout: f64,
    device: tch::Device,
}

impl PoseNet {
    /// Build the layers under `p`.
    pub fn new(p: &nn::Path, cfg: &ModelConfig) -> Self {
        let mut cin = cfg.input_transform.channels(cfg.input.channels);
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
        let input = InputStage::new(cfg.input_transform, p.device());
        Self { input, blocks, dense, dropout: cfg.dropout, device: p.device() }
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
        let mut x = self.input.apply(xs);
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

impl PoseNet {
    /// An inference-only copy with BatchNorm folded into the convolutions (see
    /// [`FusedPoseNet`]). The running statistics are read now: fuse after loading weights.
    pub fn fused(&self) -> FusedPoseNet {
        tch::no_grad(|| FusedPoseNet {
            input: self.input.copy(),
            convs: self
                .blocks
                .iter()
                .map(|b| {
                    let (w, bias) = b.fused();
                    (channels_last(&w), bias)
                })
                .collect(),
            dense: self.dense.iter().map(|d| (d.ws.copy(), d.bs.as_ref().map(|b| b.copy()))).collect(),
        })
    }
}

/// The network for inference: six (conv with bias, 2x max-pool, ReLU) steps with
/// channels-last weights, then the dense layers. Equal to [`PoseNet`] in eval mode up to
/// float rounding, without the BatchNorm (and residual skip) work.
#[derive(Debug)]
pub struct FusedPoseNet {
    input: InputStage,
    convs: Vec<(Tensor, Tensor)>,
    dense: Vec<(Tensor, Option<Tensor>)>,
}

impl FusedPoseNet {
    /// Forward pass (no autograd is recorded when called under `tch::no_grad`).
    pub fn forward(&self, xs: &Tensor) -> Tensor {
        let mut x = channels_last(&self.input.apply(xs));
        for (w, b) in &self.convs {
            x = x
                .conv2d(w, Some(b), [1, 1], [1, 1], [1, 1], 1)
                .max_pool2d([2, 2], [2, 2], [0, 0], [1, 1], false)
                .relu_();
        }
        // Flatten in NCHW order, as the dense weights were trained.
        let mut x = x.contiguous().flatten(1, -1);
        for (i, (w, b)) in self.dense.iter().enumerate() {
            x = x.linear(w, b.as_ref());
            if i + 1 < self.dense.len() {
                x = x.relu_();
            }
        }
        x
    }

    /// The same network with weights cast to `kind` (inputs must then be of that kind):
    /// `Kind::BFloat16` runs on the AMX/AVX-512-BF16 units of CPUs that have them. The
    /// cast keeps the channels-last layout.
    pub fn to_kind(&self, kind: Kind) -> Self {
        Self {
            input: self.input.copy(),
            convs: self.convs.iter().map(|(w, b)| (w.to_kind(kind), b.to_kind(kind))).collect(),
            dense: self.dense.iter().map(|(w, b)| (w.to_kind(kind), b.as_ref().map(|b| b.to_kind(kind)))).collect(),
        }
    }
}

/// Number of trainable parameters of a variable store.
pub fn parameter_count(vs: &nn::VarStore) -> i64 {
    vs.trainable_variables().iter().map(|t| t.numel() as i64).sum()
}

/// Numerically stable LogCosh, averaged: log(cosh x) = |x| + log1p(exp(-2|x|)) - ln 2.
pub fn log_cosh(pred: &Tensor, target: &Tensor) -> Tensor {
    log_cosh_each(pred, target).mean(tch::Kind::Float)
}

/// [`log_cosh`] with a weight per element: the weighted mean over all elements, so that an
/// element of weight 0 (an output left out of one sample's loss) counts for nothing.
pub fn log_cosh_weighted(pred: &Tensor, target: &Tensor, weight: &Tensor) -> Tensor {
    (log_cosh_each(pred, target) * weight).sum(tch::Kind::Float) / weight.sum(tch::Kind::Float).clamp_min(1e-12)
}

fn log_cosh_each(pred: &Tensor, target: &Tensor) -> Tensor {
    let a = (pred - target).abs();
    &a + (a.neg() * 2.0).exp().log1p() - std::f64::consts::LN_2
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

    /// Weights of 1 give the plain mean; a weight of 0 leaves its element out.
    #[test]
    fn weighted_log_cosh_leaves_out_what_weighs_nothing() {
        // Rows (0.3, -1.2), (2.0, 0.7), (-0.4, 1.5).
        let p = Tensor::from_slice(&[0.3f32, -1.2, 2.0, 0.7, -0.4, 1.5]).view([3, 2]);
        let t = Tensor::zeros([3, 2], (Kind::Float, Device::Cpu));
        let ones = Tensor::ones([3, 2], (Kind::Float, Device::Cpu));
        let plain = log_cosh(&p, &t).double_value(&[]);
        assert!((log_cosh_weighted(&p, &t, &ones).double_value(&[]) - plain).abs() < 1e-6);
        // The second column counted in the first row only.
        let w = Tensor::from_slice(&[1.0f32, 1.0, 1.0, 0.0, 1.0, 0.0]).view([3, 2]);
        let lc = |x: f64| x.cosh().ln();
        let want = (lc(0.3) + lc(-1.2) + lc(2.0) + lc(-0.4)) / 4.0;
        assert!((log_cosh_weighted(&p, &t, &w).double_value(&[]) - want).abs() < 1e-5);
    }

    /// The fused network equals the eval-mode network, for both block types, once the
    /// BatchNorm statistics are far from their initial values.
    #[test]
    fn fused_network_matches_eval_mode() {
        tch::manual_seed(3);
        for block in [Block::Simple, Block::Residual] {
            let cfg = ModelConfig { block, dense_layers: 2, ..ModelConfig::default() };
            let vs = nn::VarStore::new(Device::Cpu);
            let net = PoseNet::new(&vs.root(), &cfg);
            // Train-mode passes on shifted, scaled data move the running statistics.
            for _ in 0..5 {
                let x = Tensor::rand([4, 3, 128, 128], (Kind::Float, Device::Cpu)) * 3.0 + 0.5;
                let _ = net.forward_t(&x, true);
            }
            let x = Tensor::rand([3, 3, 128, 128], (Kind::Float, Device::Cpu)) * 3.0 + 0.5;
            let want = tch::no_grad(|| net.forward_t(&x, false));
            let got = tch::no_grad(|| net.fused().forward(&x));
            let scale = want.abs().max().double_value(&[]).max(1e-3);
            let err = (&got - &want).abs().max().double_value(&[]) / scale;
            assert!(err < 1e-4, "{block:?}: relative error {err}");
            // And a fused net of a different block type would not match (the test can fail).
            let plain = PoseNet::new(&nn::VarStore::new(Device::Cpu).root(), &cfg);
            let other = tch::no_grad(|| plain.fused().forward(&x));
            assert!((&other - &want).abs().max().double_value(&[]) / scale > 1e-2);
        }
    }

    /// The log-gradient input: one channel, high at a step and zero on flat ground, nearly
    /// unmoved by halving the light (where the plain gradient halves), and the fused
    /// network applies it as the trained one does.
    #[test]
    fn the_log_gradient_input_sees_edges_and_hardly_the_light() {
        let t = InputTransform::LogGradient;
        assert_eq!((t.channels(3), InputTransform::None.channels(3)), (1, 3));
        let stage = InputStage::new(t, Device::Cpu);
        // A vertical step at column 16 (grey 0.2 left, 0.8 right), three channels.
        let col = Tensor::arange(32, (Kind::Float, Device::Cpu)).ge(16).to_kind(Kind::Float) * 0.6 + 0.2;
        let x = col.view([1, 1, 1, 32]).expand([2, 3, 32, 32], false).contiguous();
        let y = stage.apply(&x);
        assert_eq!(y.size(), vec![2, 1, 32, 32]);
        let at = |y: &Tensor, c: i64| y.double_value(&[0, 0, 16, c]);
        assert!(at(&y, 15) > 2.0 && at(&y, 16) > 2.0 && at(&y, 8) < 0.01 && at(&y, 24) < 0.01, "{y}");
        let dim = stage.apply(&(&x * 0.5));
        let ratio = at(&dim, 16) / at(&y, 16);
        assert!(ratio > 0.85 && ratio < 1.0, "halved light: {ratio}");
        let cfg = ModelConfig {
            input: InputSpec { width: 64, height: 64, channels: 3 },
            input_transform: t,
            ..ModelConfig::default()
        };
        let vs = nn::VarStore::new(Device::Cpu);
        let net = PoseNet::new(&vs.root(), &cfg);
        let x = Tensor::rand([2, 3, 64, 64], (Kind::Float, Device::Cpu));
        let want = tch::no_grad(|| net.forward_t(&x, false));
        let got = tch::no_grad(|| net.fused().forward(&x));
        assert!((&got - &want).abs().max().double_value(&[]) < 1e-4 * want.abs().max().double_value(&[]).max(1e-3));
        // The configuration round-trips, and the default stays out of old bundles' files.
        let back: ModelConfig = serde_json::from_value(serde_json::to_value(&cfg).unwrap()).unwrap();
        assert_eq!(back.input_transform, t);
        assert!(!serde_json::to_string(&ModelConfig::default()).unwrap().contains("input_transform"));
    }

    #[test]
    fn channels_last_keeps_values_and_changes_strides() {
        let x = Tensor::rand([2, 3, 5, 7], (Kind::Float, Device::Cpu));
        let y = channels_last(&x);
        assert!(!is_channels_last(&x) && is_channels_last(&y));
        assert_eq!(y.size(), x.size());
        assert_eq!((&y - &x).abs().max().double_value(&[]), 0.0);
        let vs = nn::VarStore::new(Device::Cpu);
        let net = PoseNet::new(&vs.root(), &ModelConfig::default());
        let before = tch::no_grad(|| net.forward_t(&Tensor::ones([1, 3, 128, 128], (Kind::Float, Device::Cpu)), false));
        vars_to_channels_last(&vs);
        assert!(vs.variables().values().filter(|v| v.dim() == 4).all(is_channels_last));
        let after = tch::no_grad(|| net.forward_t(&Tensor::ones([1, 3, 128, 128], (Kind::Float, Device::Cpu)), false));
        assert!((&after - &before).abs().max().double_value(&[]) < 1e-5);
    }

    /// A one-channel input (the log-gradient stage's output) laid channels-last keeps the
    /// layout through the first convolution, so that its batch norm and pooling run on the
    /// channels-last kernels; a permuted copy alone leaves it NCHW.
    #[test]
    fn a_one_channel_input_stays_channels_last_through_the_first_convolution() {
        let x = Tensor::rand([4, 1, 12, 10], (Kind::Float, Device::Cpu));
        let permuted = x.permute([0, 2, 3, 1]).contiguous().permute([0, 3, 1, 2]);
        let y = channels_last(&x);
        assert!(!is_channels_last(&permuted) && is_channels_last(&y));
        assert_eq!((&y - &x).abs().max().double_value(&[]), 0.0);
        let vs = nn::VarStore::new(Device::Cpu);
        let conv = nn::conv2d(vs.root(), 1, 8, 3, nn::ConvConfig { padding: 1, ..Default::default() });
        vars_to_channels_last(&vs);
        assert!(is_channels_last(&y.apply(&conv)), "the convolution's output left channels-last");
        let cfg = ModelConfig {
            input: InputSpec { width: 64, height: 64, channels: 3 },
            input_transform: InputTransform::LogGradient,
            ..ModelConfig::default()
        };
        let stage = InputStage::new(cfg.input_transform, Device::Cpu);
        let g = stage.apply(&channels_last(&Tensor::rand([2, 3, 64, 64], (Kind::Float, Device::Cpu))));
        assert!(g.size() == [2, 1, 64, 64] && is_channels_last(&g));
    }

    /// Output shapes, and trainable-parameter counts equal to libtorch's own count of the
    /// same networks built from torch::nn modules (tests/reference/net_reference.cpp, run
    /// by scripts/net-reference).
    #[test]
    fn shapes_and_parameter_counts_match_the_libtorch_reference() {
        let reference: serde_json::Value =
            serde_json::from_str(include_str!("../../../tests/reference/parameter_counts.json")).unwrap();
        let networks = reference["networks"].as_array().unwrap();
        assert_eq!(networks.len(), 4);
        for r in networks {
            let cfg = ModelConfig {
                block: if r["block"] == "residual" { Block::Residual } else { Block::Simple },
                dense_layers: r["dense_layers"].as_u64().unwrap() as u32,
                head: if r["head"] == "sixd" { Head::SixD } else { Head::Euler },
                input: InputSpec {
                    width: r["width"].as_u64().unwrap() as u32,
                    height: r["height"].as_u64().unwrap() as u32,
                    channels: r["channels"].as_u64().unwrap() as u32,
                },
                ..ModelConfig::default()
            };
            let vs = nn::VarStore::new(Device::Cpu);
            let net = PoseNet::new(&vs.root(), &cfg);
            let (w, h, c) = (cfg.input.width as i64, cfg.input.height as i64, cfg.input.channels as i64);
            let y = net.forward_t(&Tensor::rand([2, c, h, w], (Kind::Float, Device::Cpu)), false);
            assert_eq!(y.size(), vec![2, cfg.head.outputs()], "{r}");
            assert_eq!(parameter_count(&vs), r["parameters"].as_i64().unwrap(), "{r}");
            assert!(cfg.parameter_bound() >= parameter_count(&vs) as u128, "{r}");
        }
    }
}
