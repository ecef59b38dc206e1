//! Training curves like the paper's Figure 7: LogCosh on the training and validation sets
//! per epoch, and the validation MAE of each degree of freedom (normalised).

use std::path::Path;

use plotters::prelude::*;

use crate::NetError;
use crate::log::EpochLog;

/// Write `curves.png` (1200 x 450: losses left, per-DOF MAE right).
pub fn curves(path: &Path, epochs: &[EpochLog]) -> Result<(), NetError> {
    if epochs.is_empty() {
        return Err(NetError::file(path, "no epochs to plot"));
    }
    photopose_io::atomic::write_with(path, |tmp| draw(tmp, epochs).map_err(|e| e.to_string()))
        .map_err(|e| NetError::file(path, e.to_string()))
}

fn draw(path: &Path, epochs: &[EpochLog]) -> Result<(), Box<dyn std::error::Error>> {
    let root = BitMapBackend::new(path, (1200, 450)).into_drawing_area();
    root.fill(&WHITE)?;
    let (left, right) = root.split_horizontally(600);
    let n = epochs.len() as f64;
    let losses: Vec<f64> = epochs.iter().flat_map(|e| [e.train_loss, e.val_loss]).filter(|v| *v > 0.0).collect();
    let (lo, hi) = losses.iter().fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
    let mut c = ChartBuilder::on(&left)
        .caption("LogCosh loss", ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(0.5..n + 0.5, (lo * 0.8..hi * 1.25).log_scale())?;
    c.configure_mesh().x_desc("epoch").draw()?;
    c.draw_series(LineSeries::new(epochs.iter().map(|e| (e.epoch as f64, e.train_loss)), &BLUE))?
        .label("training")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
    c.draw_series(LineSeries::new(epochs.iter().map(|e| (e.epoch as f64, e.val_loss)), &RED))?
        .label("validation")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
    c.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
    let top = epochs.iter().flat_map(|e| e.mae_norm).fold(0.0f64, f64::max) * 1.1;
    let mut c = ChartBuilder::on(&right)
        .caption("Validation MAE per DOF (normalised)", ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(0.5..n + 0.5, 0.0..top.max(1e-6))?;
    c.configure_mesh().x_desc("epoch").draw()?;
    let colours = [RED, GREEN, BLUE, MAGENTA, CYAN, BLACK];
    for (k, name) in photopose_dataset::sample::SixDof::NAMES.iter().enumerate() {
        let col = colours[k];
        c.draw_series(LineSeries::new(epochs.iter().map(|e| (e.epoch as f64, e.mae_norm[k])), &col))?
            .label(*name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col));
    }
    c.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
    root.present()?;
    Ok(())
}
