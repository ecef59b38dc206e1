//! Training: LogCosh on the normalised targets, Adam or SGD with momentum, early stopping on
//! the validation loss, label-preserving augmentation, one log line per epoch (JSONL and
//! CSV), the best model kept as a bundle, and resume after an interruption.
//!
//! Output folder: `bundle/` (best weights so far, a [`crate::bundle`]), `last/` (the latest
//! epoch's weights and `state.json`, for resuming), `log.jsonl`, `log.csv`, `curves.png`.
//! A resumed run restores the optimiser state too, so it ends as an uninterrupted run does.

use std::path::Path;
use std::sync::mpsc;

use photopose_dataset::loader::{CachedDataset, Mirror as LoaderMirror};
use photopose_dataset::store::{Split, write_atomic};
use serde::{Deserialize, Serialize};
use tch::nn::{self, ModuleT};
use tch::{Device, Kind, Tensor};

use crate::NetError;
use crate::average::WeightAverage;
use crate::bundle::{BundleMeta, FORMAT, decode, decode_in_crop, save_bundle, save_weights_atomic, target};
use crate::config::{Augment, RunConfig, TrainConfig};
use crate::log::{EpochLog, TrainReport, write_logs};
use crate::model::{ModelConfig, PoseNet, log_cosh, log_cosh_weighted, parameter_count};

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
    /// The translation shift of the weights in `bundle/` (see
    /// [`TrainConfig::calibrate_translation`]).
    #[serde(default)]
    best_translation_shift: [f64; 3],
    /// The running sums of the weights' moving average of the last epoch in `last/`
    /// (written with the weights; empty without `ema_decay`).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    ema: String,
}

/// `f` with the moving average's weights in the network where there is one.
fn in_average<T>(average: &Option<WeightAverage>, f: impl FnOnce() -> Result<T, NetError>) -> Result<T, NetError> {
    match average {
        Some(a) => a.swapped_in(f),
        None => f(),
    }
}

fn legacy_weights() -> String {
    "weights.safetensors".into()
}

/// Progress of a run.
#[derive(Debug, Clone, Copy)]
pub enum Progress<'a> {
    /// A batch finished.
    Batch { epoch: usize, batch: usize, batches: usize, loss: f64 },
    /// An epoch finished.
    Epoch(&'a EpochLog),
}

/// Which training inputs of an epoch are mirrored: seeded draws per (epoch, sample id), so a
/// resumed run mirrors what an uninterrupted one does.
#[derive(Debug, Clone, Copy)]
struct Mirrors {
    left_right: f64,
    up_down: f64,
    seed: u64,
    epoch: usize,
}

impl Mirrors {
    /// The axes sample `id` is mirrored about this epoch.
    fn draw(&self, id: u64) -> impl Iterator<Item = LoaderMirror> {
        use rand::RngExt;
        let mut rng = photopose_dataset::seeded::stream(self.seed, id, b"mirrors\0", self.epoch as u64);
        let (lr, ud) = (rng.random_bool(self.left_right), rng.random_bool(self.up_down));
        [(lr, LoaderMirror::LeftRight), (ud, LoaderMirror::UpDown)].into_iter().filter_map(|(on, m)| on.then_some(m))
    }
}

/// A batch: images, targets, per-output loss weights (`None`: all 1) and the sample indices.
type Batch = (Tensor, Tensor, Option<Tensor>, Vec<usize>);

/// Batches of `idx` in order, built on a helper thread (so decoding and augmentation-free
/// conversion never stall a step) and handed over a small queue. With `mirrors`, the inputs
/// they pick are mirrored, their translation targets with them
/// ([`CachedDataset::mirrored_translation_targets`]; a sample whose mirrored origin leaves
/// the lens stays as it is), and their rotation outputs weigh 0 in the loss (a mirrored
/// part is another part: the pyramid has no mirror plane).
fn batches<'a>(
    scope: &'a std::thread::Scope<'a, '_>,
    data: &'a CachedDataset,
    idx: Vec<usize>,
    batch: usize,
    head: crate::model::Head,
    mirrors: Option<Mirrors>,
) -> mpsc::Receiver<Batch> {
    let (tx, rx) = mpsc::sync_channel(2);
    scope.spawn(move || {
        let s = data.spec;
        let outputs = head.outputs() as usize;
        for chunk in idx.chunks(batch) {
            let mut bytes = Vec::with_capacity(chunk.len() * s.len());
            let mut t = Vec::with_capacity(chunk.len() * outputs);
            let mut w = Vec::new();
            for &i in chunk {
                let start = bytes.len();
                bytes.extend_from_slice(data.image_bytes(i));
                let l = &data.labels[i];
                let mut n = l.normalised;
                let mut now = data.translation_targets(i);
                let mut mirrored = false;
                for axis in mirrors.iter().flat_map(|m| m.draw(l.id)) {
                    let Some(m) = data.mirrored_translation_targets(now, axis) else { continue };
                    photopose_dataset::loader::mirror_input(&mut bytes[start..], &s, axis);
                    now = m;
                    mirrored = true;
                }
                n[..3].copy_from_slice(&now);
                t.extend(target(head, &n, &l.six));
                if mirrors.is_some() {
                    w.extend((0..outputs).map(|k| if mirrored && k >= 3 { 0.0f32 } else { 1.0 }));
                }
            }
            let x = crate::model::input_tensor(&bytes, chunk.len(), &s);
            let y = Tensor::from_slice(&t).view([chunk.len() as i64, head.outputs()]);
            let w = (!w.is_empty()).then(|| Tensor::from_slice(&w).view([chunk.len() as i64, head.outputs()]));
            if tx.send((x, y, w, chunk.to_vec())).is_err() {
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
    let mut y = ((x - &mean) * c + &mean) * b;
    let size = x.size();
    if a.channel_gain > 0.0 {
        y *= Tensor::rand([n, size[1], 1, 1], opts) * (2.0 * a.channel_gain) + (1.0 - a.channel_gain);
    }
    if a.illumination > 0.0 {
        let grid = Tensor::rand([n, 1, 3, 3], opts) * (2.0 * a.illumination) + (1.0 - a.illumination);
        y *= grid.upsample_bilinear2d([size[2], size[3]], true, None, None);
    }
    if a.gamma > 0.0 {
        let l = (1.0 + a.gamma).ln();
        let e = (Tensor::rand([n, 1, 1, 1], opts) * (2.0 * l) - l).exp();
        y = y.clamp(1e-6, 1.0).pow(&e);
    }
    let y = if a.noise > 0.0 { &y + y.randn_like() * a.noise } else { y };
    y.clamp(0.0, 1.0)
}

/// A network's scores on some samples.
pub struct Scores {
    /// Mean loss.
    pub loss: f64,
    /// Per-DOF MAE, normalised.
    pub mae_norm: [f64; 6],
    /// Per-DOF MAE, mm and degrees.
    pub mae_phys: [f64; 6],
    /// Mean of output minus target of the three translation outputs (output units).
    pub translation_residual: [f64; 3],
}

/// Loss, per-DOF MAE and mean translation residual of a network on `idx`.
pub fn evaluate(net: &PoseNet, data: &CachedDataset, idx: &[usize], model: &ModelConfig) -> Result<Scores, NetError> {
    let norm = &data.manifest.normalisation;
    let (mut loss, mut n, mut mae, mut phys, mut resid) = (0.0, 0.0, [0.0; 6], [0.0; 6], [0.0; 3]);
    std::thread::scope(|scope| -> Result<(), NetError> {
        for (x, y, _, ids) in batches(scope, data, idx.to_vec(), 64, model.head, None) {
            let dev = net.device();
            let out = tch::no_grad(|| net.forward_t(&x.to_device(dev), false));
            loss += log_cosh(&out, &y.to_device(dev)).double_value(&[]) * ids.len() as f64;
            let out = out.to_device(Device::Cpu);
            let sums: Vec<f64> = Vec::try_from((&out - &y).narrow(1, 0, 3).sum_dim_intlist(0, false, Kind::Double))?;
            for (r, v) in resid.iter_mut().zip(sums) {
                *r += v;
            }
            let rows: Vec<f32> = Vec::try_from(out.flatten(0, -1))?;
            for (k, &i) in ids.iter().enumerate() {
                let o = &rows[k * model.head.outputs() as usize..(k + 1) * model.head.outputs() as usize];
                let six = match &data.crops {
                    Some(c) => decode_in_crop(model.head, o, norm, &c.boxes[i], &c.camera, &c.config),
                    None => decode(model.head, o, norm),
                };
                let e = norm.abs_errors(&six, &data.labels[i].six);
                for d in 0..6 {
                    mae[d] += e.normalised[d];
                    phys[d] += e.physical[d];
                }
                n += 1.0;
            }
        }
        Ok(())
    })?;
    Ok(Scores {
        loss: loss / n,
        mae_norm: mae.map(|v| v / n),
        mae_phys: phys.map(|v| v / n),
        translation_residual: resid.map(|v| v / n),
    })
}

/// Run `f` with `shift` added to the output layer's bias of the three translation outputs,
/// then put the bias back exactly as it was.
fn with_translation_shift<T>(
    vs: &nn::VarStore,
    model: &ModelConfig,
    shift: [f64; 3],
    f: impl FnOnce() -> Result<T, NetError>,
) -> Result<T, NetError> {
    let name = format!("dense{}.bias", if model.dense_layers == 2 { 1 } else { 0 });
    let vars = vs.variables();
    let bias = vars.get(&name).expect("the model's output layer has a bias");
    let kept = bias.copy();
    let add = Tensor::from_slice(&shift.map(|v| v as f32)).to_device(bias.device());
    let _shifted = tch::no_grad(|| bias.narrow(0, 0, 3).f_add_(&add))?;
    let r = f();
    tch::no_grad(|| bias.shallow_clone().f_copy_(&kept))?;
    r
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

/// [`train`] with the model and training settings of `cfg`, and the dataset's hash taken
/// from `dataset_dir/manifest.json`.
pub fn train_run(
    dataset_dir: &Path,
    data: &CachedDataset,
    cfg: &RunConfig,
    out: &Path,
    progress: &mut dyn FnMut(Progress),
) -> Result<TrainReport, NetError> {
    let manifest = dataset_dir.join("manifest.json");
    let text = photopose_io::bounded::read_text(&manifest).map_err(|e| NetError::file(&manifest, e.to_string()))?;
    let hash = photopose_dataset::store::sha256_hex(text.as_bytes());
    train(data, dataset_dir, &hash, &cfg.model, &cfg.train, out, progress)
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
    if data.crops.as_ref().map(|c| c.config) != model.crop {
        return Err(NetError::file(out, "the dataset was loaded with other crops than the model's `crop`"));
    }
    if cfg.batch == 0 || !(cfg.lr > 0.0) || cfg.max_epochs == 0 {
        return Err(NetError::file(out, "batch, lr and max_epochs must be positive"));
    }
    cfg.augment.validate().map_err(|e| NetError::file(out, e))?;
    if !(0.0..1.0).contains(&cfg.ema_decay) {
        let message = format!("train.ema_decay = {}: must be 0 (off) or in (0, 1)", cfg.ema_decay);
        return Err(NetError::file(out, message));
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
        best_translation_shift: [0.0; 3],
        ema: String::new(),
    };
    let mut average = (cfg.ema_decay > 0.0).then(|| WeightAverage::new(&vs, cfg.ema_decay));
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
    if let (Some(a), false) = (&mut average, state.epochs.is_empty()) {
        let p = photopose_io::paths::join_inside(&out.join("last"), &state.ema)
            .map_err(|e| NetError::file(&state_path, format!("`ema`: {e}")))?;
        // One step per batch of every logged epoch (a checkpoint ends an epoch).
        a.load(&p, (state.epochs.len() * train_idx.len().div_ceil(cfg.batch)) as u64)?;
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
        rotation_shift: None,
        recrop: None,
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
        let lr = cfg.lr_schedule.lr(cfg.lr, epoch, cfg.max_epochs);
        opt.set_lr(lr);
        let batches_n = order.len().div_ceil(cfg.batch);
        let (mut sum, mut seen) = (0.0, 0usize);
        std::thread::scope(|scope| -> Result<(), NetError> {
            let a = &cfg.augment;
            let mirrors_now = a.mirror_epochs.is_none_or(|n| epoch <= n);
            let mirrors = (mirrors_now && (a.mirror > 0.0 || a.flip > 0.0)).then_some(Mirrors {
                left_right: a.mirror,
                up_down: a.flip,
                seed: cfg.seed,
                epoch,
            });
            for (b, (x, y, w, ids)) in
                batches(scope, data, order.clone(), cfg.batch, model.head, mirrors).into_iter().enumerate()
            {
                let (x, y) = (x.to_device(device), y.to_device(device));
                let x = augment(&x, &cfg.augment);
                let pred = net.forward_t(&x, true);
                let loss = match w {
                    Some(w) => log_cosh_weighted(&pred, &y, &w.to_device(device)),
                    None => log_cosh(&pred, &y),
                };
                opt.backward_step(&loss);
                if let Some(a) = &mut average {
                    a.update();
                }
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
        // Validated, calibrated and kept: the moving average where there is one.
        let log = in_average(&average, || {
            let Scores { loss: val_loss, mae_norm, mae_phys, translation_residual } =
                evaluate(&net, data, &val_idx, model)?;
            let log = EpochLog {
                epoch,
                train_loss: sum / seen as f64,
                val_loss,
                mae_norm,
                mae_norm_mean: mae_norm.iter().sum::<f64>() / 6.0,
                mae_phys,
                seconds: t0.elapsed().as_secs_f64(),
                train_images_per_s: seen as f64 / train_secs,
                lr,
            };
            let improved = val_loss < state.best_val;
            state.epochs.push(log.clone());
            if improved {
                state.best_val = val_loss;
                state.best_epoch = epoch;
                let shift = if cfg.calibrate_translation { translation_residual.map(|r| -r) } else { [0.0; 3] };
                with_translation_shift(&vs, model, shift, || {
                    save_bundle(&vs, &meta(epoch, val_loss), &out.join("bundle"))
                })?;
                state.best_translation_shift = shift;
                for a in &data.manifest.artefacts {
                    let dst = out.join("bundle").join(&a.file);
                    if !dst.is_file() {
                        let bytes = std::fs::read(dataset_dir.join(&a.file))
                            .map_err(|e| NetError::file(dataset_dir.join(&a.file), e.to_string()))?;
                        write_atomic(&dst, &bytes).map_err(|e| NetError::file(&dst, e.to_string()))?;
                    }
                }
            }
            Ok(log)
        })?;
        // The latest weights under a name of their own, then the state that names them (the
        // commit point), then the older weights: whenever a kill lands, the state on disk
        // names a complete weights file of its own epoch.
        state.weights = format!("weights-{epoch:05}.safetensors");
        state.optimiser = format!("optimiser-{epoch:05}.safetensors");
        save_weights_atomic(&vs, &out.join("last").join(&state.weights))?;
        let opt_path = out.join("last").join(&state.optimiser);
        photopose_io::atomic::write_with(&opt_path, |tmp| opt.save(tmp))
            .map_err(|e| NetError::file(&opt_path, e.to_string()))?;
        if let Some(a) = &average {
            state.ema = format!("ema-{epoch:05}.safetensors");
            let p = out.join("last").join(&state.ema);
            photopose_io::atomic::write_with(&p, |tmp| a.save(tmp)).map_err(|e| NetError::file(&p, e.to_string()))?;
        }
        write_atomic(&state_path, &serde_json::to_vec_pretty(&state).expect("serialisable"))
            .map_err(|e| NetError::file(&state_path, e.to_string()))?;
        remove_other_checkpoints(&out.join("last"), &[&state.weights, &state.optimiser, &state.ema]);
        write_logs(out, &state.epochs)?;
        progress(Progress::Epoch(&log));
    }
    if state.epochs.len() - state.best_epoch >= cfg.patience {
        early_stopped = true;
    }
    crate::plot::curves(&out.join("curves.png"), &state.epochs)?;
    Ok(TrainReport {
        parameters,
        epochs: state.epochs.len(),
        best_epoch: state.best_epoch,
        best: state.epochs[state.best_epoch - 1].clone(),
        early_stopped,
        resumed_from,
        seconds_per_epoch: state.epochs.iter().map(|e| e.seconds).sum::<f64>() / state.epochs.len().max(1) as f64,
        translation_shift: state.best_translation_shift,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A mid-grey batch: each augmentation moves it in its own way, and all stay in [0, 1].
    #[test]
    fn augmentations_change_the_image_as_documented() {
        tch::manual_seed(3);
        let x = Tensor::full([8, 3, 16, 16], 0.5, (Kind::Float, Device::Cpu));
        let none = Augment { brightness: 0.0, contrast: 0.0, noise: 0.0, ..Augment::default() };
        assert!(augment(&x, &none).allclose(&x, 1e-6, 1e-6, false), "no augmentation changed the image");
        let spread = |y: &Tensor, dims: &[i64]| y.std_dim(Some(dims), true, false).max().double_value(&[]);
        // Channel gains: uniform within each channel, different between channels.
        let y = augment(&x, &Augment { channel_gain: 0.3, ..none });
        assert!(spread(&y, &[2, 3]) < 1e-6);
        assert!(spread(&y.mean_dim(Some([2i64, 3].as_slice()), false, Kind::Float), &[1]) > 0.01);
        // Illumination: varies across the image, smoothly (neighbours differ little).
        let y = augment(&x, &Augment { illumination: 0.4, ..none });
        assert!(spread(&y, &[2, 3]) > 0.01);
        let step = (y.narrow(3, 1, 15) - y.narrow(3, 0, 15)).abs().max().double_value(&[]);
        assert!(step < 0.4 * 0.5 * 2.0 / 7.0, "illumination step {step}");
        // The tone curve moves mid-grey, the same on every pixel of an image.
        let y = augment(&x, &Augment { gamma: 1.0, ..none });
        assert!(spread(&y, &[1, 2, 3]) < 1e-6);
        assert!((y - 0.5).abs().max().double_value(&[]) > 0.05);
        let all = Augment { channel_gain: 1.0, gamma: 4.0, illumination: 1.0, brightness: 1.0, ..Augment::default() };
        let y = augment(&x, &all);
        assert!(y.min().double_value(&[]) >= 0.0 && y.max().double_value(&[]) <= 1.0);
    }

    /// The mirror draws: about their shares of the samples, independently, the same ones
    /// for the same epoch (so a resumed run mirrors what an uninterrupted one does), other
    /// ones the next epoch.
    #[test]
    fn the_mirror_draws_are_seeded_per_epoch_and_sample() {
        let m = Mirrors { left_right: 0.3, up_down: 0.5, seed: 5, epoch: 2 };
        let drawn = |m: Mirrors| (0..4000).map(|i| m.draw(i).collect::<Vec<_>>()).collect::<Vec<_>>();
        let picked = drawn(m);
        let share = |axis| picked.iter().filter(|d| d.contains(&axis)).count() as f64 / 4000.0;
        let both = picked.iter().filter(|d| d.len() == 2).count() as f64 / 4000.0;
        assert!(
            (share(LoaderMirror::LeftRight) - 0.3).abs() < 0.03 && (share(LoaderMirror::UpDown) - 0.5).abs() < 0.03
        );
        assert!((both - 0.15).abs() < 0.03, "{both}");
        assert_eq!(picked, drawn(m));
        let next = drawn(Mirrors { epoch: 3, ..m });
        assert!(picked.iter().zip(&next).filter(|(a, b)| a != b).count() > 1000);
        assert!(drawn(Mirrors { left_right: 0.0, up_down: 0.0, ..m }).iter().all(Vec::is_empty));
    }

    #[test]
    fn augmentation_ranges_are_checked_by_field() {
        assert!(Augment::default().validate().is_ok());
        let e = Augment { illumination: 1.5, ..Augment::default() }.validate().unwrap_err();
        assert!(e.contains("train.augment.illumination"), "{e}");
        let e = Augment { gamma: f64::NAN, ..Augment::default() }.validate().unwrap_err();
        assert!(e.contains("train.augment.gamma"), "{e}");
        let e = Augment { mirror_epochs: Some(0), ..Augment::default() }.validate().unwrap_err();
        assert!(e.contains("train.augment.mirror_epochs"), "{e}");
        assert!(Augment { mirror_epochs: Some(3), ..Augment::default() }.validate().is_ok());
    }
}
