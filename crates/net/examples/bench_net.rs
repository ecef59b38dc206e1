//! Same-protocol counterpart of `crates/net/benches/pytorch_reference.py`, for
//! `scripts/bench-vs-pytorch`: batch-1 latency (median of timed calls after a warm-up) and
//! training throughput at batch 64 (Adam, LogCosh) of the default network at 256x256 RGB,
//! in the plain layout and photopose's optimised one (plus its bf16 inference). One JSON object per variant on stdout.
//!
//! `cargo run --release -p photopose-net --example bench_net -- [--threads N] [--iters N]`

use std::time::Instant;

use photopose_dataset::loader::InputSpec;
use photopose_net::model::{ModelConfig, PoseNet, channels_last, input_tensor, log_cosh, vars_to_channels_last};
use tch::nn::{self, ModuleT, OptimizerConfig};
use tch::{Device, Kind, Tensor};

/// Median milliseconds of `iters` timed calls of `f` after `warmup` untimed ones.
fn median_ms(warmup: usize, iters: usize, f: impl Fn() -> Tensor) -> f64 {
    for _ in 0..warmup {
        let _ = f();
    }
    let mut v: Vec<f64> = (0..iters)
        .map(|_| {
            let t = Instant::now();
            let _ = f();
            t.elapsed().as_secs_f64()
        })
        .collect();
    v.sort_by(f64::total_cmp);
    1e3 * v[v.len() / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let flag = |name: &str, default: usize| {
        args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).map_or(default, |v| v.parse().expect(name))
    };
    let (threads, warmup, iters, batch, steps, size) = (
        flag("--threads", 2),
        flag("--warmup", 10),
        flag("--iters", 50),
        flag("--batch", 64),
        flag("--train-steps", 6),
        flag("--size", 256) as u32,
    );
    tch::set_num_threads(threads as i32);
    let cfg = ModelConfig { input: InputSpec { width: size, height: size, channels: 3 }, ..ModelConfig::default() };
    for optimised in [false, true] {
        tch::manual_seed(0);
        let vs = nn::VarStore::new(Device::Cpu);
        let net = PoseNet::new(&vs.root(), &cfg);
        if optimised {
            vars_to_channels_last(&vs);
        }
        let layout = |x: Tensor| if optimised { channels_last(&x) } else { x.contiguous() };
        // Latency, both variants from the u8 input: the optimised one is what `Predictor`
        // runs (BatchNorm folded, channels-last), the plain one the unfused NCHW network.
        let bytes: Vec<u8> = (0..3 * size * size).map(|i| (i * 7 % 251) as u8).collect();
        let fused = net.fused();
        let call = || {
            tch::no_grad(|| {
                let x = input_tensor(&bytes, 1, &cfg.input);
                if optimised { fused.forward(&x) } else { net.forward_t(&x.contiguous(), false) }
            })
        };
        let latency_ms = median_ms(warmup, iters, call);
        let mut opt = nn::Adam::default().build(&vs, 1e-4).unwrap();
        let xb = layout(Tensor::rand([batch as i64, 3, size as i64, size as i64], (Kind::Float, Device::Cpu)));
        let yb = Tensor::rand([batch as i64, 6], (Kind::Float, Device::Cpu));
        let mut step = || {
            let loss = log_cosh(&net.forward_t(&xb, true), &yb);
            opt.backward_step(&loss);
            loss.double_value(&[])
        };
        for _ in 0..2 {
            step();
        }
        let t = Instant::now();
        for _ in 0..steps {
            step();
        }
        let train_ips = (batch * steps) as f64 / t.elapsed().as_secs_f64();
        println!(
            "{}",
            serde_json::json!({
                "impl": "photopose",
                "threads": tch::get_num_threads(),
                "variant": if optimised { "fused+channels_last" } else { "plain" },
                "latency_ms": latency_ms,
                "train_images_per_s": train_ips,
            })
        );
        if optimised {
            // What `Predictor` runs with `Precision::Bf16` (latency only; training is f32).
            let fb = fused.to_kind(Kind::BFloat16);
            let call = || {
                tch::no_grad(|| {
                    fb.forward(&input_tensor(&bytes, 1, &cfg.input).to_kind(Kind::BFloat16)).to_kind(Kind::Float)
                })
            };
            let bf16_ms = median_ms(warmup, iters, call);
            println!(
                "{}",
                serde_json::json!({
                    "impl": "photopose",
                    "threads": tch::get_num_threads(),
                    "variant": "fused+channels_last+bf16",
                    "latency_ms": bf16_ms,
                    "train_images_per_s": null,
                })
            );
        }
    }
}
