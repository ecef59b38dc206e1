//! Training: LogCosh on the normalised targets, Adam or SGD with momentum, early stopping on
//! the validation loss, label-preserving augmentation, one log line per epoch (JSONL and
//! CSV), the best model kept as a bundle, and resume after an interruption.
//!
//! Output folder: `bundle/` (best weights so far, a [`crate::bundle`]), `last/` (the latest
//! epoch's weights and `state.json`, for resuming), `log.jsonl`, `log.csv`, `curves.png`.
//! Optimiser moments are not saved: a resumed run restarts them from zero.

use std::path::Path;
use std::sync::mpsc;

use photopose_dataset::loader::CachedDataset;
use photopose_dataset::sample::SixDof;
use photopose_dataset::store::{Split, write_atomic};
use serde::{Deserialize, Serialize};
use tch::nn::{self, ModuleT};
use tch::{Device, Kind, Tensor};

use crate::NetError;
use crate::bundle::{BundleMeta, FORMAT, decode, target};
use crate::model::{ModelConfig, PoseNet, log_cosh, parameter_count};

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
#[serde(deny_unknown_fields)]
pub struct Augment {
    /// Brightness factor uniform in [1 - b, 1 + b].
    pub brightness: f64,
    /// Contrast factor about the image mean, uniform in [1 - c, 1 + c].
    pub contrast: f64,
    /// Standard deviation of added Gaussian noise (images in [0, 1]).
    pub noise: f64,
}

impl Default for Augment {
    fn default() -> Self {
        Self { brightness: 0.2, contrast: 0.2, noise: 0.02 }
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

/// One epoch of the log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochLog {
    /// 1-based.
    pub epoch: usize,
    /// Mean training LogCosh.
    pub train_loss: f64,
    /// Validation LogCosh.
    pub val_loss: f64,
    /// Validation MAE per DOF, normalised (x, y, z, pitch, roll, yaw).
    pub mae_norm: [f64; 6],
    /// Mean of `mae_norm` (the paper's "prediction MAE").
    pub mae_norm_mean: f64,
    /// Validation MAE per DOF in mm and degrees (angles wrapped to +-180).
    pub mae_phys: [f64; 6],
    /// Seconds of the epoch (training and validation).
    pub seconds: f64,
    /// Training images per second.
    pub train_images_per_s: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct State {
    model: ModelConfig,
    train: TrainConfig,
    dataset_sha256: String,
    epochs: Vec<EpochLog>,
    best_epoch: usize,
    best_val: f64,
    /// The weights file of the last epoch in `last/` (written before this state, so a kill
    /// between the two leaves the previous state naming the previous, still present, file).
    #[serde(default = "legacy_weights")]
    weights: String,
    /// The optimiser state of the last epoch in `last/` (written with the weights).
    #[serde(default)]
    optimiser: String,
}

fn legacy_weights() -> String {
    "weights.safetensors".into()
}

/// What a training run ended with.
#[derive(Debug, Clone, Serialize)]
pub struct TrainReport {
    /// Trainable parameters.
    pub parameters: i64,
    /// Epochs in the log.
    pub epochs: usize,
    /// Best epoch (its weights are in `bundle/`).
    pub best_epoch: usize,
    /// Its log line.
    pub best: EpochLog,
    /// Whether early stopping ended it.
    pub early_stopped: bool,
    /// Epochs resumed from an earlier run.
    pub resumed_from: usize,
}

/// Progress of a run.
#[derive(Debug, Clone, Copy)]
pub enum Progress<'a> {
    /// A batch finished.
    Batch { epoch: usize, batch: usize, batches: usize, loss: f64 },
    /// An epoch finished.
    Epoch(&'a EpochLog),
}

/// Batches of (images, targets) for `idx` in order, built on a helper thread (so decoding
/// and augmentation-free conversion never stall a step) and handed over a small queue.
fn batches<'a>(
    scope: &'a std::thread::Scope<'a, '_>,
    data: &'a CachedDataset,
    idx: Vec<usize>,
    batch: usize,
    head: crate::model::Head,
) -> mpsc::Receiver<(Tensor, Tensor, Vec<usize>)> {
    let (tx, rx) = mpsc::sync_channel(2);
    scope.spawn(move || {
        let s = data.spec;
        for chunk in idx.chunks(batch) {
            let mut bytes = Vec::with_capacity(chunk.len() * s.len());
            let mut t = Vec::with_capacity(chunk.len() * head.outputs() as usize);
            for &i in chunk {
                bytes.extend_from_slice(data.image_bytes(i));
                let l = &data.labels[i];
                t.extend(target(head, &l.normalised, &l.six));
            }
            let x = crate::model::input_tensor(&bytes, chunk.len(), &s);
            let y = Tensor::from_slice(&t).view([chunk.len() as i64, head.outputs()]);
            if tx.send((x, y, chunk.to_vec())).is_err() {
                return;
            }
        }
    });
    rx
}

fn augment(x: &Tensor, a: &Augment) -> Tensor {
    let n = x.size()[0];
    let opts = (Kind::Float, x.device());
    let b = Tensor::rand([n, 1, 1, 1], opts) * (2.0 * a.brightness) + (1.0 - a.brightness);
    let c = Tensor::rand([n, 1, 1, 1], opts) * (2.0 * a.contrast) + (1.0 - a.contrast);
    let mean = x.mean_dim(Some([1i64, 2, 3].as_slice()), true, Kind::Float);
    let y = ((x - &mean) * c + &mean) * b;
    let y = if a.noise > 0.0 { &y + y.randn_like() * a.noise } else { y };
    y.clamp(0.0, 1.0)
}

/// Validation loss and per-DOF MAE of a network on `idx`.
pub fn evaluate(
    net: &PoseNet,
    data: &CachedDataset,
    idx: &[usize],
    model: &ModelConfig,
) -> Result<(f64, [f64; 6], [f64; 6]), NetError> {
    let norm = &data.manifest.normalisation;
    let (mut loss, mut n, mut mae, mut phys) = (0.0, 0.0, [0.0; 6], [0.0; 6]);
    std::thread::scope(|scope| -> Result<(), NetError> {
        for (x, y, ids) in batches(scope, data, idx.to_vec(), 64, model.head) {
            let dev = net.device();
            let out = tch::no_grad(|| net.forward_t(&x.to_device(dev), false));
            loss += log_cosh(&out, &y.to_device(dev)).double_value(&[]) * ids.len() as f64;
            let out = out.to_device(Device::Cpu);
            let rows: Vec<f32> = Vec::try_from(out.flatten(0, -1))?;
            for (k, &i) in ids.iter().enumerate() {
                let o = &rows[k * model.head.outputs() as usize..(k + 1) * model.head.outputs() as usize];
                let six = decode(model.head, o, norm);
                let (p, g) = (norm.apply(&six), data.labels[i].normalised);
                let (pp, gp) = (six.to_array(), data.labels[i].six.to_array());
                for d in 0..6 {
                    mae[d] += (p[d] - g[d]).abs();
                    let e = pp[d] - gp[d];
                    phys[d] += if d >= 3 {
                        photopose_render::pose::wrap_pi(e.to_radians()).to_degrees().abs()
                    } else {
                        e.abs()
                    };
                }
                n += 1.0;
            }
        }
        Ok(())
    })?;
    Ok((loss / n, mae.map(|v| v / n), phys.map(|v| v / n)))
}

/// Write every variable of `vs` to a safetensors file, in standard (NCHW) layout whatever
/// the layout the variables have in memory.
pub fn save_weights(vs: &nn::VarStore, path: &Path) -> Result<(), NetError> {
    let named: Vec<(String, Tensor)> = vs.variables().into_iter().map(|(k, v)| (k, v.contiguous())).collect();
    Tensor::write_safetensors(&named, path)?;
    Ok(())
}

/// Remove the checkpoint files in `last/` other than `keep` (earlier epochs).
fn remove_other_checkpoints(last: &Path, keep: &[&str]) {
    let Ok(rd) = std::fs::read_dir(last) else { return };
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if !keep.contains(&name.as_str()) && !name.starts_with('.') && name.ends_with(".safetensors") {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// [`save_weights`] through a temporary sibling and a rename.
fn save_weights_atomic(vs: &nn::VarStore, path: &Path) -> Result<(), NetError> {
    photopose_io::atomic::write_with(path, |tmp| save_weights(vs, tmp)).map_err(|e| NetError::file(path, e.to_string()))
}

/// Write a bundle of `vs` at `dir` (weights first, then the metadata, each atomically).
pub fn save_bundle(vs: &nn::VarStore, meta: &BundleMeta, dir: &Path) -> Result<(), NetError> {
    save_weights_atomic(vs, &dir.join("weights.safetensors"))?;
    write_atomic(&dir.join("bundle.json"), &serde_json::to_vec_pretty(meta).expect("serialisable"))
        .map_err(|e| NetError::file(dir, e.to_string()))
}

/// Train `model` on `data` into `out`, resuming a run found there with the same settings.
pub fn train(
    data: &CachedDataset,
    dataset_dir: &Path,
    dataset_sha256: &str,
    model: &ModelConfig,
    cfg: &TrainConfig,
    out: &Path,
    progress: &mut dyn FnMut(Progress),
) -> Result<TrainReport, NetError> {
    model.validate().map_err(|e| NetError::file(out, format!("model config: {e}")))?;
    if data.spec != model.input {
        return Err(NetError::file(out, "the dataset was loaded at another input size than the model's"));
    }
    if cfg.batch == 0 || !(cfg.lr > 0.0) || cfg.max_epochs == 0 {
        return Err(NetError::file(out, "batch, lr and max_epochs must be positive"));
    }
    if cfg.threads > 0 {
        tch::set_num_threads(cfg.threads);
    }
    let train_idx = data.split(Split::Train);
    let val_idx = data.split(Split::Val);
    if train_idx.is_empty() || val_idx.is_empty() {
        return Err(NetError::file(out, "the dataset needs training and validation samples"));
    }
    tch::manual_seed(cfg.seed as i64);
    // CUDA when the linked libtorch has it and a GPU is present, else the CPU.
    let device = Device::cuda_if_available();
    let mut vs = nn::VarStore::new(device);
    let net = PoseNet::new(&vs.root(), model);
    // Channels-last weights and batches: libtorch's oneDNN convolutions run without
    // layout conversions (loading a checkpoint copies into this layout).
    crate::model::vars_to_channels_last(&vs);
    let parameters = parameter_count(&vs);
    let state_path = out.join("last/state.json");
    // Temporaries an interrupted run left beside its checkpoints.
    photopose_io::atomic::remove_temporaries(&out.join("last"), false);
    photopose_io::atomic::remove_temporaries(&out.join("bundle"), false);
    let mut state = State {
        model: model.clone(),
        train: cfg.clone(),
        dataset_sha256: dataset_sha256.into(),
        epochs: vec![],
        best_epoch: 0,
        best_val: f64::INFINITY,
        weights: String::new(),
        optimiser: String::new(),
    };
    if let Ok(text) = std::fs::read_to_string(&state_path) {
        let old: State = serde_json::from_str(&text).map_err(|e| NetError::file(&state_path, e.to_string()))?;
        // Everything but the epoch budget must agree (a resumed run may be given more epochs).
        let same_train =
            TrainConfig { max_epochs: 0, ..old.train.clone() } == TrainConfig { max_epochs: 0, ..cfg.clone() };
        if old.model != state.model || !same_train || old.dataset_sha256 != state.dataset_sha256 {
            return Err(NetError::file(
                &state_path,
                "a run with other settings or another dataset is here; choose another --out or delete it",
            ));
        }
        let w = photopose_io::paths::join_inside(&out.join("last"), &old.weights)
            .map_err(|e| NetError::file(&state_path, format!("`weights`: {e}")))?;
        vs.load(&w).map_err(|e| NetError::file(&w, e.to_string()))?;
        state = State { train: cfg.clone(), ..old };
    }
    let resumed_from = state.epochs.len();
    let mut opt = crate::optim::Optim::new(&vs, cfg.optimiser, cfg.lr, cfg.weight_decay, cfg.momentum);
    if !state.optimiser.is_empty() {
        let p = photopose_io::paths::join_inside(&out.join("last"), &state.optimiser)
            .map_err(|e| NetError::file(&state_path, format!("`optimiser`: {e}")))?;
        opt.load(&p)?;
    }
    let camera = photopose_render::camera::CameraFile::from(&data.camera);
    let q = data.manifest.rig.cam_from_world_rotation();
    let meta = |epoch: usize, val_loss: f64| BundleMeta {
        format: FORMAT.into(),
        photopose_version: env!("CARGO_PKG_VERSION").into(),
        model: model.clone(),
        normalisation: data.manifest.normalisation,
        cam_from_world_rotation: [q.x, q.y, q.z, q.w],
        camera: camera.clone(),
        dataset_sha256: dataset_sha256.into(),
        artefacts: data.manifest.artefacts.iter().map(|a| a.info.name.clone()).collect(),
        artefact_files: data.manifest.artefacts.iter().map(|a| a.file.clone()).collect(),
        train: cfg.clone(),
        epoch,
        val_loss,
    };
    let mut early_stopped = false;
    while state.epochs.len() < cfg.max_epochs {
        let since_best = state.epochs.len() - state.best_epoch;
        if state.best_epoch > 0 && since_best >= cfg.patience {
            early_stopped = true;
            break;
        }
        let epoch = state.epochs.len() + 1;
        let t0 = std::time::Instant::now();
        tch::manual_seed((cfg.seed ^ (epoch as u64).wrapping_mul(0x9e37_79b9)) as i64);
        let mut order = train_idx.clone();
        {
            use rand::SeedableRng;
            use rand::seq::SliceRandom;
            order.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(cfg.seed.wrapping_add(epoch as u64)));
        }
        let batches_n = order.len().div_ceil(cfg.batch);
        let (mut sum, mut seen) = (0.0, 0usize);
        std::thread::scope(|scope| -> Result<(), NetError> {
            for (b, (x, y, ids)) in batches(scope, data, order.clone(), cfg.batch, model.head).into_iter().enumerate() {
                let (x, y) = (x.to_device(device), y.to_device(device));
                let x = augment(&x, &cfg.augment);
                let pred = net.forward_t(&x, true);
                let loss = log_cosh(&pred, &y);
                opt.backward_step(&loss);
                let l = loss.double_value(&[]);
                if !l.is_finite() {
                    return Err(NetError::file(
                        out,
                        format!("epoch {epoch}: the loss is {l} (lower the learning rate)"),
                    ));
                }
                sum += l * ids.len() as f64;
                seen += ids.len();
                progress(Progress::Batch { epoch, batch: b + 1, batches: batches_n, loss: l });
            }
            Ok(())
        })?;
        let train_secs = t0.elapsed().as_secs_f64();
        let (val_loss, mae_norm, mae_phys) = evaluate(&net, data, &val_idx, model)?;
        let log = EpochLog {
            epoch,
            train_loss: sum / seen as f64,
            val_loss,
            mae_norm,
            mae_norm_mean: mae_norm.iter().sum::<f64>() / 6.0,
            mae_phys,
            seconds: t0.elapsed().as_secs_f64(),
            train_images_per_s: seen as f64 / train_secs,
        };
        let improved = val_loss < state.best_val;
        state.epochs.push(log.clone());
        if improved {
            state.best_val = val_loss;
            state.best_epoch = epoch;
            save_bundle(&vs, &meta(epoch, val_loss), &out.join("bundle"))?;
            for a in &data.manifest.artefacts {
                let dst = out.join("bundle").join(&a.file);
                if !dst.is_file() {
                    let bytes = std::fs::read(dataset_dir.join(&a.file))
                        .map_err(|e| NetError::file(dataset_dir.join(&a.file), e.to_string()))?;
                    write_atomic(&dst, &bytes).map_err(|e| NetError::file(&dst, e.to_string()))?;
                }
            }
        }
        // The latest weights under a name of their own, then the state that names them (the
        // commit point), then the older weights: whenever a kill lands, the state on disk
        // names a complete weights file of its own epoch.
        state.weights = format!("weights-{epoch:05}.safetensors");
        state.optimiser = format!("optimiser-{epoch:05}.safetensors");
        save_weights_atomic(&vs, &out.join("last").join(&state.weights))?;
        let opt_path = out.join("last").join(&state.optimiser);
        photopose_io::atomic::write_with(&opt_path, |tmp| opt.save(tmp))
            .map_err(|e| NetError::file(&opt_path, e.to_string()))?;
        write_atomic(&state_path, &serde_json::to_vec_pretty(&state).expect("serialisable"))
            .map_err(|e| NetError::file(&state_path, e.to_string()))?;
        remove_other_checkpoints(&out.join("last"), &[&state.weights, &state.optimiser]);
        write_logs(out, &state.epochs)?;
        progress(Progress::Epoch(&log));
    }
    if state.epochs.len() - state.best_epoch >= cfg.patience {
        early_stopped = true;
    }
    crate::plot::curves(&out.join("curves.png"), &state.epochs)
        .map_err(|e| NetError::file(out.join("curves.png"), e))?;
    Ok(TrainReport {
        parameters,
        epochs: state.epochs.len(),
        best_epoch: state.best_epoch,
        best: state.epochs[state.best_epoch - 1].clone(),
        early_stopped,
        resumed_from,
    })
}

fn write_logs(out: &Path, epochs: &[EpochLog]) -> Result<(), NetError> {
    let mut jsonl = Vec::new();
    for e in epochs {
        serde_json::to_writer(&mut jsonl, e).expect("serialisable");
        jsonl.push(b'\n');
    }
    write_atomic(&out.join("log.jsonl"), &jsonl).map_err(|e| NetError::file(out, e.to_string()))?;
    let names = SixDof::NAMES;
    let mut csv = format!(
        "epoch,train_loss,val_loss,mae_norm_mean,{},{},seconds,train_images_per_s\n",
        names.map(|n| format!("mae_norm_{n}")).join(","),
        ["x_mm", "y_mm", "z_mm", "pitch_deg", "roll_deg", "yaw_deg"].map(|n| format!("mae_{n}")).join(",")
    );
    for e in epochs {
        csv += &format!(
            "{},{},{},{},{},{},{},{}\n",
            e.epoch,
            e.train_loss,
            e.val_loss,
            e.mae_norm_mean,
            e.mae_norm.map(|v| v.to_string()).join(","),
            e.mae_phys.map(|v| v.to_string()).join(","),
            e.seconds,
            e.train_images_per_s
        );
    }
    write_atomic(&out.join("log.csv"), csv.as_bytes()).map_err(|e| NetError::file(out, e.to_string()))
}
