//! `photopose dataset ...`: generate, verify, export to BOP, preview; the bundled artefacts
//! and rig.

use std::path::PathBuf;

use anyhow::{Context, bail};
use photopose_dataset::generate::{GenerateSpec, generate, resolve_sources};
use photopose_dataset::rig::Rig;
use photopose_dataset::store::{Outputs, Store, verify};

#[derive(clap::Subcommand)]
pub enum Command {
    /// Render labelled images of artefacts on the rig (resumable; shardable).
    ///
    /// Sample i is a pure function of (seed, i): rerunning resumes where a run stopped and
    /// ends identical to an uninterrupted run; `--shard k/n` renders ids with id % n == k,
    /// so n machines (a Slurm array or a Kubernetes indexed job) can share one folder.
    ///
    /// Example: photopose dataset generate --artefact pyramid --count 2250 --seed 1 --out data/pyramid
    Generate {
        /// Rig file (TOML); default: the bundled rig (`photopose dataset rig` prints it).
        #[arg(long)]
        rig: Option<PathBuf>,
        /// A bundled artefact (pyramid, am_artefact, freeform, thin_wall) or a mesh file;
        /// repeat for several. Default: all four bundled.
        #[arg(long)]
        artefact: Vec<String>,
        /// Samples per artefact.
        #[arg(long)]
        count: u64,
        /// Sampler seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Also write depth (EXR, mm).
        #[arg(long)]
        depth: bool,
        /// Also write full and visible masks.
        #[arg(long)]
        masks: bool,
        /// Percentage of each artefact's samples in the validation split.
        #[arg(long, default_value_t = 10)]
        val_percent: u32,
        /// Render only ids with id % n == k ("k/n").
        #[arg(long, default_value = "0/1")]
        shard: String,
        /// Stop after this many new samples (the next run resumes).
        #[arg(long)]
        limit: Option<u64>,
        /// Print a JSON summary.
        #[arg(long)]
        json: bool,
    },
    /// Check a dataset: counts, file hashes, label sanity. Exit 1 if anything is wrong.
    ///
    /// Example: photopose dataset verify data/pyramid
    Verify {
        /// The dataset folder.
        dir: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Export a complete dataset in the BOP format.
    ///
    /// Example: photopose dataset export-bop data/pyramid bop/pyramid
    ExportBop {
        /// The dataset folder.
        dir: PathBuf,
        /// The BOP folder to write.
        out: PathBuf,
        /// mm per unit of the 16-bit depth PNGs.
        #[arg(long, default_value_t = 0.1)]
        depth_scale: f64,
        /// Export K alone for a distorting camera.
        #[arg(long)]
        allow_distortion: bool,
    },
    /// A contact sheet PNG of samples with their labels.
    ///
    /// Example: photopose dataset preview data/pyramid --out preview.png
    Preview {
        /// The dataset folder.
        dir: PathBuf,
        /// The PNG to write.
        #[arg(long)]
        out: PathBuf,
        /// How many samples.
        #[arg(long, default_value_t = 12)]
        count: usize,
        /// Thumbnails per row.
        #[arg(long, default_value_t = 4)]
        columns: usize,
    },
    /// Describe every sample for another renderer (scripts/cycles-render): scene_ID.json
    /// with the camera's pinhole view, the part, the stage, the lights, ambient and
    /// background, all in the camera's OpenCV frame, and the meshes as STL.
    ///
    /// Example: photopose dataset describe data/test --out cycles/scenes
    Describe {
        /// The dataset folder.
        dir: PathBuf,
        /// The folder to write the descriptions to.
        #[arg(long)]
        out: PathBuf,
    },
    /// Make a copy of a dataset whose images come from another renderer: each sample's
    /// linear-light view (RENDERS/ID.exr, as `describe` asks for) passed through the rig's
    /// lens and sensor; labels and masks are kept.
    ///
    /// Example: photopose dataset import-render data/test --renders cycles/exr --out data/test_cycles
    ImportRender {
        /// The dataset folder the descriptions came from.
        dir: PathBuf,
        /// The folder of renders (ID.exr).
        #[arg(long)]
        renders: PathBuf,
        /// The dataset folder to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Print the bundled default rig (TOML) to start your own from.
    ///
    /// Example: photopose dataset rig --randomise > my_rig.toml
    Rig {
        /// Turn on the recommended domain randomisation (what `photopose demo --randomise` trains on).
        #[arg(long)]
        randomise: bool,
    },
    /// Write the bundled artefacts as STL with their metadata (how assets/artefacts is made).
    ///
    /// Example: photopose dataset artefacts --out assets/artefacts
    Artefacts {
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
}

fn parse_shard(s: &str) -> anyhow::Result<(u64, u64)> {
    let (k, n) = s.split_once('/').with_context(|| format!("--shard `{s}`: expected k/n, e.g. 3/16"))?;
    let (k, n): (u64, u64) = (k.trim().parse()?, n.trim().parse()?);
    if n == 0 || k >= n {
        bail!("--shard {k}/{n}: need 0 <= k < n");
    }
    Ok((k, n))
}

pub fn run(cmd: Command) -> anyhow::Result<()> {
    match cmd {
        Command::Generate { rig, artefact, count, seed, out, depth, masks, val_percent, shard, limit, json } => {
            anyhow::ensure!(count > 0, "--count must be at least 1");
            anyhow::ensure!(val_percent <= 50, "--val-percent {val_percent}: at most 50");
            let shard = parse_shard(&shard)?;
            let (rig, camera, rig_dir) = Rig::load_or_default(rig.as_deref())?;
            let sources = resolve_sources(&artefact)?;
            let spec = GenerateSpec {
                rig,
                rig_dir,
                camera,
                artefacts: sources,
                count,
                seed,
                outputs: Outputs { depth, masks },
                val_percent,
                out: out.clone(),
                shard,
                limit,
            };
            let bar = indicatif::ProgressBar::new(0);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} {per_sec} ETA {eta} {msg}",
                )
                .expect("template"),
            );
            if json {
                bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
            }
            let r = generate(&spec, &|done, total| {
                bar.set_length(total);
                bar.set_position(done);
            })?;
            bar.finish_and_clear();
            if json {
                return crate::print_json(&r);
            }
            println!(
                "{}: rendered {} samples in {:.1} s ({:.2} img/s), {} already there; shard {}/{} owns {} of {}; {}",
                out.display(),
                r.rendered,
                r.seconds,
                r.rendered as f64 / r.seconds.max(1e-9),
                r.skipped,
                shard.0,
                shard.1,
                r.shard_total,
                r.total,
                if r.complete {
                    "dataset complete"
                } else {
                    "dataset not complete yet (run the other shards or rerun)"
                }
            );
            Ok(())
        }
        Command::Verify { dir, json } => {
            let r = verify(&Store::new(&dir))?;
            if json {
                crate::print_json(&r)?;
            } else {
                println!(
                    "{}: {} of {} samples, {} train / {} val, {} problems",
                    dir.display(),
                    r.complete,
                    r.expected,
                    r.train,
                    r.val,
                    r.problems.len()
                );
                for p in r.problems.iter().take(50) {
                    println!("  {p}");
                }
            }
            if !r.problems.is_empty() {
                bail!("{}: {} problems", dir.display(), r.problems.len());
            }
            Ok(())
        }
        Command::ExportBop { dir, out, depth_scale, allow_distortion } => {
            let n = photopose_dataset::bop::export_bop(
                &Store::new(&dir),
                &out,
                &photopose_dataset::bop::BopOptions { depth_scale, allow_distortion },
            )?;
            println!("wrote {n} images in BOP format to {}", out.display());
            Ok(())
        }
        Command::Preview { dir, out, count, columns } => {
            let n = photopose_dataset::preview::contact_sheet(&Store::new(&dir), &out, count, columns, 320)?;
            println!("wrote {} ({n} samples)", out.display());
            Ok(())
        }
        Command::Describe { dir, out } => {
            let n = photopose_dataset::external::describe(&Store::new(&dir), &out)?;
            println!("described {n} samples in {}", out.display());
            Ok(())
        }
        Command::ImportRender { dir, renders, out } => {
            let n = photopose_dataset::external::import_renders(&Store::new(&dir), &renders, &out)?;
            println!("wrote {n} samples rendered elsewhere to {}", out.display());
            Ok(())
        }
        Command::Rig { randomise } => {
            if randomise {
                print!("{}", Rig::default_randomised_toml());
            } else {
                print!("{}", photopose_dataset::rig::DEFAULT_RIG);
            }
            Ok(())
        }
        Command::Artefacts { out } => {
            std::fs::create_dir_all(&out).with_context(|| format!("{}: cannot create", out.display()))?;
            let mut infos = Vec::new();
            for (info, mesh) in photopose_dataset::artefacts::all() {
                let p = out.join(format!("{}.stl", info.name));
                photopose_dataset::store::write_atomic(&p, &photopose_dataset::artefacts::stl_bytes(&mesh))?;
                infos.push(info);
            }
            let meta = serde_json::to_vec_pretty(&infos)?;
            photopose_dataset::store::write_atomic(&out.join("artefacts.json"), &meta)?;
            println!("wrote {} artefacts to {}", infos.len(), out.display());
            Ok(())
        }
    }
}
