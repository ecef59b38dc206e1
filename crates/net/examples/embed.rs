//! How another Rust tool embeds the predictor: load a bundle once, predict from images (or
//! from several threads), use the pose. No Vulkan driver is needed.
//!
//! `cargo run --release -p photopose-net --example embed -- runs/net3/bundle photo.png [...]`

use photopose_net::Predictor;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let bundle = args.next().ok_or("usage: embed BUNDLE IMAGE...")?;
    let predictor = Predictor::load(std::path::Path::new(&bundle))?;
    println!(
        "model: {:?} head, input {:?}, trained on {:?}",
        predictor.meta().model.head,
        predictor.meta().model.input,
        predictor.meta().artefacts
    );
    let images: Vec<image::DynamicImage> = args.map(image::open).collect::<Result<_, _>>()?;
    // One batch; Predictor is Sync, so threads may share it as well.
    for p in predictor.predict_batch(&images)? {
        let t = p.cam_from_model.translation;
        println!(
            "part at ({:.1}, {:.1}, {:.1}) mm in the camera frame, yaw {:.1} deg on the stage ({:.1} ms)",
            t.x,
            t.y,
            t.z,
            p.six.yaw,
            p.seconds * 1e3
        );
    }
    Ok(())
}
