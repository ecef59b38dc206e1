//! The paper's Table 1: its ten network configurations, trained one after another on one
//! dataset, each into its own folder (a rerun resumes each), tabulated as `sweep.md` and
//! `sweep.csv` after every network.

use std::path::Path;

use photopose_dataset::loader::CachedDataset;
use photopose_dataset::store::write_atomic;
use serde::Serialize;

use crate::NetError;
use crate::config::{Optimiser, RunConfig};
use crate::log::TrainReport;
use crate::model::Block;
use crate::train::{Progress, train_run};

/// The ten networks of the paper's Table 1: (dense layers, learning rate, optimiser, block,
/// batch size).
pub const TABLE1: [(u32, f64, Optimiser, Block, usize); 10] = [
    (1, 1e-4, Optimiser::Adam, Block::Simple, 64),
    (2, 1e-4, Optimiser::Adam, Block::Simple, 64),
    (1, 1e-5, Optimiser::Adam, Block::Simple, 64),
    (2, 1e-5, Optimiser::Adam, Block::Simple, 64),
    (1, 1e-4, Optimiser::Adam, Block::Residual, 64),
    (2, 1e-4, Optimiser::Adam, Block::Residual, 64),
    (2, 1e-4, Optimiser::Sgd, Block::Simple, 64),
    (2, 1e-5, Optimiser::Sgd, Block::Simple, 64),
    (1, 1e-4, Optimiser::Sgd, Block::Residual, 64),
    (2, 1e-4, Optimiser::Sgd, Block::Simple, 32),
];

/// One network of a sweep and how it ended.
#[derive(Debug, Clone, Serialize)]
pub struct SweepRow {
    /// 1 to 10 (the row of [`TABLE1`]).
    pub network: usize,
    /// The configuration it trained with (the base with the table's columns).
    pub config: RunConfig,
    /// Its training report.
    pub report: TrainReport,
}

/// The configuration of network `n` (1 to 10): `base` with the table's columns.
pub fn network_config(base: &RunConfig, n: usize) -> Result<RunConfig, NetError> {
    if !(1..=10).contains(&n) {
        return Err(photopose_io::Invalid::new("network", format!("network {n}: Table 1 has networks 1 to 10")).into());
    }
    let (dense, lr, opt, block, batch) = TABLE1[n - 1];
    let mut c = base.clone();
    c.model.dense_layers = dense;
    c.model.block = block;
    c.train.lr = lr;
    c.train.optimiser = opt;
    c.train.batch = batch;
    Ok(c)
}

/// Train `networks` (numbers 1 to 10) of Table 1 on `data` (loaded from `data_dir`), each
/// into `out/netN`, and write `out/sweep.md` and `out/sweep.csv` after each. `progress`
/// gets the network's number with each training progress event.
pub fn sweep(
    data_dir: &Path,
    data: &CachedDataset,
    base: &RunConfig,
    networks: &[usize],
    out: &Path,
    progress: &mut dyn FnMut(usize, Progress),
) -> Result<Vec<SweepRow>, NetError> {
    let configs = networks.iter().map(|&n| network_config(base, n)).collect::<Result<Vec<_>, _>>()?;
    let mut rows = Vec::new();
    for (&n, config) in networks.iter().zip(configs) {
        let report = train_run(data_dir, data, &config, &out.join(format!("net{n}")), &mut |p| progress(n, p))?;
        rows.push(SweepRow { network: n, config, report });
        let (md, csv) = tables(&rows);
        write_atomic(&out.join("sweep.md"), md.as_bytes()).map_err(|e| NetError::file(out, e.to_string()))?;
        write_atomic(&out.join("sweep.csv"), csv.as_bytes()).map_err(|e| NetError::file(out, e.to_string()))?;
    }
    Ok(rows)
}

/// The sweep as a Markdown table (the paper's columns, learning rate in 1e-4) and as CSV.
pub fn tables(rows: &[SweepRow]) -> (String, String) {
    let mut md = String::from(
        "| Network | Dense layers | Learning rate (1e-4) | Optimiser | Block | Batch | Model loss | Prediction MAE | Epochs | s/epoch |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut csv = String::from(
        "network,dense_layers,learning_rate,optimiser,block,batch,model_loss,prediction_mae,epochs,seconds_per_epoch\n",
    );
    for r in rows {
        let (m, t) = (&r.config.model, &r.config.train);
        let (o, b) = (format!("{:?}", t.optimiser), format!("{:?}", m.block));
        let (n, dense, lr, batch, spe) = (r.network, m.dense_layers, t.lr, t.batch, r.report.seconds_per_epoch);
        md += &format!(
            "| {n} | {dense} | {} | {o} | {b} | {batch} | {:.4} | {:.3} | {} | {spe:.0} |\n",
            lr / 1e-4,
            r.report.best.val_loss,
            r.report.best.mae_norm_mean,
            r.report.epochs,
        );
        csv += &format!(
            "{n},{dense},{lr},{o},{b},{batch},{},{},{},{spe}\n",
            r.report.best.val_loss, r.report.best.mae_norm_mean, r.report.epochs
        );
    }
    (md, csv)
}
