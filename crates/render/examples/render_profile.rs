//! Where the frame time goes: the bench scene (benches/support/scene.rs) with one feature
//! changed at a time, median of nine frames each.
//! Run: cargo run --release -p photopose-render --example render_profile [-- W H] [--save F.png]
//! [--passes] [--only ROW,ROW] (`--save` writes the full frame, to look at; `--passes` also
//! prints each stage's wall time, every stage submitted and waited for on its own; `--only`
//! keeps the rows whose names contain one of the words). scripts/ab-render-profile compares
//! two builds of it.
#[path = "../benches/support/scene.rs"]
mod scene;

use std::time::Instant;

use photopose_render::gpu::{MaterialDesc, RenderOptions, Renderer, Scene};
use photopose_render::sensor::SensorModel;

/// Median frame time of nine (after one warm-up), and with `passes` the median of each
/// stage over nine more frames timed stage by stage.
fn time(r: &mut Renderer, s: &Scene, o: &RenderOptions, passes: bool) -> (f64, String) {
    r.render(s, o).unwrap();
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let frame = median(
        (0..9)
            .map(|_| {
                let t = Instant::now();
                r.render(s, o).unwrap();
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect(),
    );
    if !passes {
        return (frame, String::new());
    }
    r.set_pass_timing(true);
    let runs: Vec<Vec<(&'static str, f64)>> = (0..9)
        .map(|_| {
            r.render(s, o).unwrap();
            r.last_pass_ms().to_vec()
        })
        .collect();
    r.set_pass_timing(false);
    let split = (0..runs[0].len())
        .map(|k| format!("{} {:.1}", runs[0][k].0, median(runs.iter().map(|m| m[k].1).collect())))
        .collect::<Vec<_>>()
        .join(", ");
    (frame, split)
}

fn main() {
    let a: Vec<u32> = std::env::args().skip(1).filter_map(|s| s.parse().ok()).collect();
    let (w, h) = if a.len() == 2 { (a[0], a[1]) } else { (640, 480) };
    let mut r = Renderer::new().unwrap();
    let big = r.upload(&scene::bumpy_sphere(250, 201)).unwrap();
    let tiny = r.upload(&scene::bumpy_sphere(8, 4)).unwrap();
    let ti = r.upload_material(&MaterialDesc { maps: Some(scene::maps()), ..MaterialDesc::ti64() }).unwrap();
    let plain = r.upload_material(&MaterialDesc::ti64()).unwrap();
    let sc = scene::Scenes::new(w, h, &big, &ti);
    let full_o = sc.full_opts;
    let passes = std::env::args().any(|a| a == "--passes");
    // `--only A,B`: only the rows whose names contain one of these.
    let only: Option<Vec<String>> =
        std::env::args().skip_while(|a| a != "--only").nth(1).map(|v| v.split(',').map(str::to_owned).collect());
    let run = |name: &str, r: &mut Renderer, s: &Scene, o: &RenderOptions| {
        if only.as_ref().is_some_and(|o| !o.iter().any(|k| name.contains(k.as_str()))) {
            return;
        }
        let (t, split) = time(r, s, o, passes);
        println!("{name:<48} {t:8.1} ms");
        if passes {
            println!("    {split}");
        }
    };
    run("full", &mut r, &sc.full, &full_o);
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--save") {
        r.render(&sc.full, &full_o).unwrap().color.save(&args[i + 1]).unwrap();
    }
    run(
        "full, sample shading (every sample shaded)",
        &mut r,
        &sc.full,
        &RenderOptions { sample_shading: true, ..full_o },
    );
    run("full, shadow map 512", &mut r, &sc.full, &RenderOptions { shadow_map_size: 512, ..full_o });
    run("full, no shadows", &mut r, &sc.full, &RenderOptions { shadows: false, ..full_o });
    run(
        "full, no anti-aliasing (msaa 1, supersample 1)",
        &mut r,
        &sc.full,
        &RenderOptions { supersample: 1.0, msaa: 1, ..full_o },
    );
    run("full, ideal sensor", &mut r, &sc.full, &RenderOptions { sensor: SensorModel::ideal(), ..full_o });
    let defocus = SensorModel { f_number: 2.8, focus_mm: 380.0, ..full_o.sensor };
    run("full, thin-lens defocus f/2.8", &mut r, &sc.full, &RenderOptions { sensor: defocus, ..full_o });
    let mut one_light = sc.full.clone();
    one_light.lights.truncate(1);
    run("full, one light", &mut r, &one_light, &full_o);
    let mut no_maps = sc.full.clone();
    no_maps.objects[0].material = Some(&plain);
    run("full, no surface maps", &mut r, &no_maps, &full_o);
    let mut tiny_full = sc.full.clone();
    tiny_full.objects[0].mesh = &tiny;
    run("full, 56-triangle mesh", &mut r, &tiny_full, &full_o);
    let mut empty = sc.full.clone();
    empty.objects.clear();
    run("full, no objects", &mut r, &empty, &full_o);
    run("bare", &mut r, &sc.bare, &RenderOptions::bare());
    let mut tiny_bare = sc.bare.clone();
    tiny_bare.objects[0].mesh = &tiny;
    run("bare, 56-triangle mesh", &mut r, &tiny_bare, &RenderOptions::bare());
    let mut far = sc.bare.clone();
    far.objects[0].world_from_model.translation.z = 4000.0;
    run("bare, 10x farther (few pixels)", &mut r, &far, &RenderOptions::bare());
}
