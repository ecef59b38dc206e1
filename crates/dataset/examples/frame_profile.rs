//! Time rig frames: `cargo run --release -p photopose-dataset --example frame_profile [N [RIG]]`,
//! then print where one frame's time goes (median of each stage over N frames, every stage
//! submitted and waited for on its own).
use photopose_dataset::rig::Rig;
use photopose_dataset::sample::draw;
use photopose_dataset::scene::RigRenderer;

fn main() {
    let n: u64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(30);
    let rig_path = std::env::args().nth(2);
    let (rig, cam) = match rig_path {
        Some(p) => Rig::load(std::path::Path::new(&p)).unwrap(),
        None => {
            let r = Rig::default_rig();
            let c = r.validate(std::path::Path::new("default.toml")).unwrap();
            (r, c)
        }
    };
    let (_, mesh) = photopose_dataset::artefacts::all().remove(0);
    let mut rr = RigRenderer::new(&rig, cam, &[mesh], std::path::Path::new("."), false).unwrap();
    rr.render(0, &draw(&rig, 1, 0), &Default::default()).unwrap();
    let t = std::time::Instant::now();
    for i in 0..n {
        rr.render(0, &draw(&rig, 1, i), &Default::default()).unwrap();
    }
    println!("{:.1} ms/frame", t.elapsed().as_secs_f64() * 1000.0 / n as f64);
    rr.renderer_mut().set_pass_timing(true);
    let runs: Vec<Vec<(&'static str, f64)>> = (0..n)
        .map(|i| {
            rr.render(0, &draw(&rig, 1, i), &Default::default()).unwrap();
            rr.renderer_mut().last_pass_ms().to_vec()
        })
        .collect();
    let split: Vec<String> = (0..runs[0].len())
        .map(|k| {
            let mut v: Vec<f64> = runs.iter().map(|r| r[k].1).collect();
            v.sort_by(f64::total_cmp);
            format!("{} {:.1}", runs[0][k].0, v[v.len() / 2])
        })
        .collect();
    println!("    {}", split.join(", "));
}
