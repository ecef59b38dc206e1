//! Predictor latency (batch 1, f32 and bf16) and throughput (batch 32), and training throughput (batch 64),
//! for the paper-sized network at 256 x 256 RGB with random weights.

use criterion::{Criterion, criterion_group, criterion_main};
use photopose_dataset::loader::InputSpec;
use photopose_dataset::sample::Normalisation;
use photopose_net::bundle::{BundleMeta, FORMAT, save_bundle};
use photopose_net::config::TrainConfig;
use photopose_net::model::{ModelConfig, PoseNet, channels_last, log_cosh, vars_to_channels_last};
use photopose_net::{Precision, Predictor, PredictorOptions};
use tch::nn::{self, ModuleT, OptimizerConfig};
use tch::{Device, Kind, Tensor};

fn bench(c: &mut Criterion) {
    let model = ModelConfig { input: InputSpec { width: 256, height: 256, channels: 3 }, ..ModelConfig::default() };
    let dir = tempfile::tempdir().unwrap();
    let vs = nn::VarStore::new(Device::Cpu);
    let net = PoseNet::new(&vs.root(), &model);
    let meta = BundleMeta {
        format: FORMAT.into(),
        photopose_version: "bench".into(),
        model: model.clone(),
        normalisation: Normalisation { min: [0.0; 6], max: [1.0; 6] },
        cam_from_world_rotation: [0.0, 0.0, 0.0, 1.0],
        camera: photopose_render::camera::CameraFile::from(
            &photopose_render::Camera::pinhole(256, 256, 300.0, 300.0, 127.5, 127.5).unwrap(),
        ),
        dataset_sha256: String::new(),
        artefacts: vec![],
        artefact_files: vec![],
        train: TrainConfig::default(),
        epoch: 0,
        val_loss: 0.0,
        rotation_shift: None,
        recrop: None,
    };
    save_bundle(&vs, &meta, dir.path()).unwrap();
    let p = Predictor::load(dir.path()).unwrap();
    let img =
        image::DynamicImage::ImageRgb8(image::RgbImage::from_fn(256, 256, |x, y| image::Rgb([x as u8, y as u8, 128])));
    let bytes = photopose_dataset::loader::to_input_bytes(&img, &model.input);
    let mut g = c.benchmark_group("net 256x256 RGB");
    g.sample_size(20);
    g.bench_function("predict batch 1", |b| b.iter(|| p.predict_inputs(&bytes, 1).unwrap()));
    let pb = Predictor::load_with(dir.path(), PredictorOptions { precision: Precision::Bf16, ..Default::default() })
        .unwrap();
    g.bench_function("predict batch 1 bf16", |b| b.iter(|| pb.predict_inputs(&bytes, 1).unwrap()));
    let batch: Vec<u8> = bytes.iter().copied().cycle().take(bytes.len() * 32).collect();
    g.bench_function("predict batch 32", |b| b.iter(|| p.predict_inputs(&batch, 32).unwrap()));
    let mut opt = nn::Adam::default().build(&vs, 1e-4).unwrap();
    // Training as `photopose train` runs it: channels-last weights and batches.
    vars_to_channels_last(&vs);
    let x = channels_last(&Tensor::rand([64, 3, 256, 256], (Kind::Float, Device::Cpu)));
    let y = Tensor::rand([64, 6], (Kind::Float, Device::Cpu));
    g.sample_size(10);
    g.bench_function("train step batch 64", |b| {
        b.iter(|| {
            let loss = log_cosh(&net.forward_t(&x, true), &y);
            opt.backward_step(&loss);
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
