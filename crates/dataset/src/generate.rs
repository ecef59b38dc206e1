//! Generating a dataset (feature `gpu`): render on this thread while a writer thread
//! encodes and writes, resume where an earlier run stopped, split the work into shards.

use std::path::{Path, PathBuf};
use std::sync::mpsc;

use glam::DVec3;
use photopose_render::Camera;
use photopose_render::camera::CameraFile;
use photopose_render::mesh::Mesh;
use photopose_render::output;

use crate::DatasetError;
use crate::artefacts::ArtefactInfo;
use crate::rig::Rig;
use crate::sample::{Normalisation, SixDof, draw};
use crate::scene::{PART_ID, RigRenderer};
use crate::store::{
    ArtefactEntry, FORMAT, Label, Manifest, Outputs, Split, Store, finalise, sample_stem, sha256_hex, val_ids,
    write_atomic,
};

/// One artefact to render: its metadata, the mesh, and the mesh file's bytes (copied into
/// the dataset and hashed).
pub struct ArtefactSource {
    /// Metadata.
    pub info: ArtefactInfo,
    /// The mesh in mm.
    pub mesh: Mesh,
    /// The file's bytes; written as `artefacts/NAME.EXT`.
    pub bytes: Vec<u8>,
    /// Its extension (stl, obj, ply, glb...).
    pub ext: String,
}

/// What to generate.
pub struct GenerateSpec {
    /// The rig.
    pub rig: Rig,
    /// Folder relative paths in the rig resolve against.
    pub rig_dir: PathBuf,
    /// The camera (resolved and scaled by [`Rig::validate`]).
    pub camera: Camera,
    /// The artefacts.
    pub artefacts: Vec<ArtefactSource>,
    /// Samples per artefact.
    pub count: u64,
    /// Sampler seed.
    pub seed: u64,
    /// Extra outputs.
    pub outputs: Outputs,
    /// Percentage in the validation split.
    pub val_percent: u32,
    /// The output folder.
    pub out: PathBuf,
    /// This run renders the ids with `id % n == k` (k, n).
    pub shard: (u64, u64),
    /// Stop after this many new samples (a time-boxed run; the next run resumes).
    pub limit: Option<u64>,
}

/// What a run did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct GenerateReport {
    /// Samples of the whole dataset.
    pub total: u64,
    /// Samples this shard owns.
    pub shard_total: u64,
    /// Found complete from an earlier run.
    pub skipped: u64,
    /// Rendered now.
    pub rendered: u64,
    /// Whether the whole dataset is now complete (labels.jsonl written).
    pub complete: bool,
    /// Samples rendered now in which the part is not visible (each also logged as a warning).
    pub empty: u64,
    /// Seconds spent.
    pub seconds: f64,
}

struct Job {
    label: Label,
    frame: photopose_render::gpu::Frame,
    depth: bool,
    masks: bool,
}

fn write_job(store: &Store, mut job: Job) -> Result<(), DatasetError> {
    let f = &job.frame;
    let stem = sample_stem(job.label.id);
    let mut png = std::io::Cursor::new(Vec::new());
    f.color
        .write_to(&mut png, image::ImageFormat::Png)
        .map_err(|e| DatasetError::Io { path: store.dir.join(&job.label.image), message: e.to_string() })?;
    job.label.image_sha256 = sha256_hex(png.get_ref());
    write_atomic(&store.dir.join(&job.label.image), png.get_ref())?;
    let oerr = |e: output::OutputError| DatasetError::Io { path: e.path, message: e.message };
    if job.depth {
        let rel = format!("depth/{stem}.exr");
        output::write_depth_exr(&store.dir.join(&rel), f.width, f.height, &f.depth_mm).map_err(oerr)?;
        job.label.depth = Some(rel);
    }
    if job.masks {
        let full = f.instance_masks.iter().find(|(id, _)| *id == PART_ID).map(|m| m.1.clone()).unwrap_or_default();
        let rel = format!("mask/{stem}.png");
        output::write_mask_png(&store.dir.join(&rel), f.width, f.height, &full).map_err(oerr)?;
        job.label.mask = Some(rel);
        let rel = format!("mask_visib/{stem}.png");
        output::write_mask_png(&store.dir.join(&rel), f.width, f.height, &f.visible_mask(PART_ID)).map_err(oerr)?;
        job.label.mask_visib = Some(rel);
    }
    // The label last: its presence marks the sample complete.
    let json = serde_json::to_vec_pretty(&job.label).expect("serialisable");
    write_atomic(&store.label_path(job.label.id), &json)
}

fn bbox(mask: impl Iterator<Item = (usize, bool)>, width: usize) -> ([i64; 4], u64) {
    let (mut x0, mut y0, mut x1, mut y1, mut n) = (i64::MAX, i64::MAX, i64::MIN, i64::MIN, 0u64);
    for (i, m) in mask {
        if m {
            let (x, y) = ((i % width) as i64, (i / width) as i64);
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
            n += 1;
        }
    }
    if n == 0 { ([-1, -1, 0, 0], 0) } else { ([x0, y0, x1 - x0 + 1, y1 - y0 + 1], n) }
}

/// Checks that need the artefacts as well as the rig, before anything is written: the
/// number of samples, and that each part is large enough in the image to be seen (a mesh
/// drawn in metres but read as millimetres spans a fraction of a pixel).
fn preflight(spec: &GenerateSpec) -> Result<(), DatasetError> {
    let cfg = |message: String| DatasetError::Config { path: spec.out.clone(), message };
    if spec.artefacts.is_empty() {
        return Err(cfg("no artefacts to render".into()));
    }
    if spec.count == 0 {
        return Err(cfg("--count 0: nothing to render".into()));
    }
    let total = spec.count as u128 * spec.artefacts.len() as u128;
    photopose_io::check_limit(
        format!("samples (--count {} x {} artefacts)", spec.count, spec.artefacts.len()),
        total,
        "MAX_SAMPLES",
    )
    .map_err(|e| cfg(e.to_string()))?;
    let [t0, t1] = spec.rig.linear_stage.travel_mm;
    // The farthest camera position gives the smallest image of the part.
    let far =
        [t0, t1].iter().map(|&t| spec.rig.cam_from_world(t).transform_point(DVec3::ZERO).z).fold(0.0f64, f64::max);
    for a in &spec.artefacts {
        let d = a.mesh.properties().diameter;
        let px = spec.camera.fx * d / far.max(1e-9);
        if !(px >= 4.0) {
            return Err(DatasetError::Config {
                path: PathBuf::from(&a.info.description),
                message: format!(
                    "artefact `{}` is {d:.3} mm across and would span {px:.2} px at {far:.0} mm: is the mesh \
                     drawn in metres or inches? Datasets read meshes in their format's unit (millimetres; metres \
                     for glTF): export it in millimetres",
                    a.info.name
                ),
            });
        }
    }
    Ok(())
}

/// Generate (or resume) a dataset. `progress(done, total)` is called after every sample of
/// this shard (done counts samples found complete too).
pub fn generate(spec: &GenerateSpec, progress: &dyn Fn(u64, u64)) -> Result<GenerateReport, DatasetError> {
    let t0 = std::time::Instant::now();
    let (k, n) = spec.shard;
    if n == 0 || k >= n {
        return Err(DatasetError::Config { path: spec.out.clone(), message: format!("shard {k}/{n}: need k < n") });
    }
    preflight(spec)?;
    let store = Store::new(&spec.out);
    let mut artefacts = Vec::new();
    for a in &spec.artefacts {
        artefacts.push(ArtefactEntry {
            info: a.info.clone(),
            file: format!("artefacts/{}.{}", a.info.name, a.ext),
            sha256: sha256_hex(&a.bytes),
            diameter_mm: a.mesh.properties().diameter,
            resting: crate::sample::resting_poses(&spec.rig, &a.mesh)?,
        });
    }
    let rests: Vec<_> = artefacts.iter().flat_map(|a| a.resting.iter().map(|r| r.world_from_model)).collect();
    let manifest = Manifest {
        format: FORMAT.into(),
        photopose_version: env!("CARGO_PKG_VERSION").into(),
        rig: spec.rig.clone(),
        camera: CameraFile::from(&spec.camera),
        artefacts,
        seed: spec.seed,
        count_per_artefact: spec.count,
        val_percent: spec.val_percent,
        outputs: spec.outputs,
        normalisation: Normalisation::from_rig(&spec.rig, &rests),
        complete: false,
    };
    if store.manifest_path().is_file() {
        let old = store.manifest()?;
        if !old.same_job(&manifest) {
            return Err(DatasetError::Config {
                path: store.manifest_path(),
                message: "a dataset with other settings (rig, artefacts, seed, count or outputs) is here; \
                          choose another --out or delete it"
                    .into(),
            });
        }
        store.clean_temporaries();
    } else {
        std::fs::create_dir_all(&spec.out)
            .map_err(|e| DatasetError::Io { path: spec.out.clone(), message: e.to_string() })?;
        store.write_manifest(&manifest)?;
    }
    for (a, e) in spec.artefacts.iter().zip(&manifest.artefacts) {
        let p = store.dir.join(&e.file);
        if !p.is_file() {
            write_atomic(&p, &a.bytes)?;
        }
    }
    let val = val_ids(&manifest);
    let ids: Vec<u64> = (0..manifest.total()).filter(|id| id % n == k).collect();
    let todo: Vec<u64> = ids.iter().copied().filter(|&id| !store.label_path(id).is_file()).collect();
    let skipped = (ids.len() - todo.len()) as u64;
    let todo: Vec<u64> = match spec.limit {
        Some(l) => todo.into_iter().take(l as usize).collect(),
        None => todo,
    };
    let mut rendered = 0;
    let mut empty = 0;
    if !todo.is_empty() {
        let meshes: Vec<Mesh> = spec.artefacts.iter().map(|a| a.mesh.clone()).collect();
        let mut rr = RigRenderer::new(&spec.rig, spec.camera, &meshes, &spec.rig_dir, spec.outputs.masks)?;
        let rot = spec.rig.cam_from_world_rotation();
        let verts: Vec<Vec<DVec3>> =
            meshes.iter().map(|m| m.positions.iter().map(|p| p.as_dvec3()).collect()).collect();
        let (tx, rx) = mpsc::sync_channel::<Job>(3);
        let writer_store = store.clone();
        let writer = std::thread::spawn(move || -> Result<(), DatasetError> {
            for job in rx {
                write_job(&writer_store, job)?;
            }
            Ok(())
        });
        let mut result = Ok(());
        // One frame in flight: the renderer draws sample i + 1 while sample i is read back,
        // labelled and queued for writing.
        let mut in_flight = None;
        let mut ids_left = todo.iter().copied();
        loop {
            let next = ids_left.next();
            let submitted = match next {
                Some(id) => {
                    let (ai, _) = manifest.locate(id);
                    let s = draw(&spec.rig, spec.seed, id);
                    let a = rr.placed(ai, &s, &rr.appearance(spec.seed, id));
                    match rr.submit(ai, &s, &a) {
                        Ok((ticket, poses)) => Some((id, ai, s, a, ticket, poses)),
                        Err(e) => {
                            result = Err(e);
                            break;
                        }
                    }
                }
                None => None,
            };
            let Some((id, ai, s, appearance, ticket, poses)) = std::mem::replace(&mut in_flight, submitted) else {
                if next.is_none() {
                    break;
                }
                continue;
            };
            let frame = match rr.collect(ticket) {
                Ok(f) => f,
                Err(e) => {
                    result = Err(e);
                    break;
                }
            };
            let w = frame.width as usize;
            let (bbox_visib, px_visib) = bbox(frame.ids.iter().map(|&i| i == PART_ID).enumerate(), w);
            // The full silhouette is rendered with --masks; without, the visible one stands in
            // (the stage is below the part and hides it only along the contact line).
            let px_all = match frame.instance_masks.iter().find(|(i, _)| *i == PART_ID) {
                Some((_, m)) => bbox(m.iter().copied().enumerate(), w).1,
                None => px_visib,
            };
            // The projected model's box (distortion included), from its vertices, through the
            // camera that took the picture.
            let camera = appearance.camera(rr.camera());
            let (mut lo, mut hi) = (glam::DVec2::splat(f64::INFINITY), glam::DVec2::splat(f64::NEG_INFINITY));
            for v in &verts[ai] {
                if let Ok(uv) = camera.project(poses.cam_from_model.transform_point(*v)) {
                    (lo, hi) = (lo.min(uv), hi.max(uv));
                }
            }
            // Pixel centres are at integers: the box holds the centres the silhouette covers.
            let bbox_obj = if lo.x.is_finite() {
                let (x0, y0) = (lo.x.ceil() as i64, lo.y.ceil() as i64);
                [x0, y0, hi.x.floor() as i64 - x0 + 1, hi.y.floor() as i64 - y0 + 1]
            } else {
                [-1, -1, 0, 0]
            };
            let six = SixDof::from_pose(&poses.cam_from_model, rot);
            let label = Label {
                id,
                artefact: manifest.artefacts[ai].info.name.clone(),
                split: if val.contains(&id) { Split::Val } else { Split::Train },
                image: format!("images/{}.png", sample_stem(id)),
                image_sha256: String::new(),
                depth: None,
                mask: None,
                mask_visib: None,
                cam_from_model: poses.cam_from_model,
                six,
                normalised: manifest.normalisation.apply(&six),
                stage: s,
                rest: poses.rest,
                bbox_obj,
                bbox_visib,
                px_count_all: px_all,
                px_count_visib: px_visib,
                visib_fract: if px_all > 0 { px_visib as f64 / px_all as f64 } else { 0.0 },
                randomised: appearance,
            };
            if px_visib == 0 {
                empty += 1;
                tracing::warn!("sample {id}: the part is not visible in the image");
            }
            let job = Job { label, frame, depth: spec.outputs.depth, masks: spec.outputs.masks };
            if tx.send(job).is_err() {
                break; // the writer stopped on an error; it is reported below
            }
            rendered += 1;
            progress(skipped + rendered, ids.len() as u64);
        }
        drop(tx);
        let written = writer
            .join()
            .map_err(|_| DatasetError::Io { path: spec.out.clone(), message: "writer thread panicked".into() })?;
        result?;
        written?;
    }
    if rendered > 0 && empty == rendered {
        return Err(DatasetError::Config {
            path: spec.out.clone(),
            message: format!(
                "none of the {rendered} images rendered shows the part: the dataset is left unfinalised \
                 (check the rig's travel, placement and camera)"
            ),
        });
    }
    let complete = finalise(&store)?;
    Ok(GenerateReport {
        total: manifest.total(),
        shard_total: ids.len() as u64,
        skipped,
        rendered,
        complete,
        empty,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// The bundled artefacts as generation sources (STL bytes made by [`crate::artefacts`]).
pub fn bundled_sources(names: &[&str]) -> Result<Vec<ArtefactSource>, DatasetError> {
    let all = crate::artefacts::all();
    names.iter().map(|&n| bundled_source(&all, n)).collect()
}

/// Bundled artefact `n` out of `all` (from [`crate::artefacts::all`]).
fn bundled_source(all: &[(ArtefactInfo, Mesh)], n: &str) -> Result<ArtefactSource, DatasetError> {
    let (info, mesh) = all.iter().find(|(i, _)| i.name == n).cloned().ok_or_else(|| DatasetError::Config {
        path: PathBuf::from(n),
        message: format!(
            "no bundled artefact `{n}` (have: {})",
            all.iter().map(|(i, _)| i.name.as_str()).collect::<Vec<_>>().join(", ")
        ),
    })?;
    Ok(ArtefactSource { bytes: crate::artefacts::stl_bytes(&mesh), info, mesh, ext: "stl".into() })
}

/// The sources that `names` give: a bundled artefact's name (see [`crate::artefacts`]) or a
/// mesh file; every bundled artefact when `names` is empty. Refuses a name given twice.
pub fn resolve_sources(names: &[String]) -> Result<Vec<ArtefactSource>, DatasetError> {
    let all = crate::artefacts::all();
    let names: Vec<String> =
        if names.is_empty() { all.iter().map(|(i, _)| i.name.clone()).collect() } else { names.to_vec() };
    let mut sources = Vec::new();
    for n in &names {
        if all.iter().any(|(i, _)| i.name == *n) {
            sources.push(bundled_source(&all, n)?);
        } else {
            sources.push(file_source(Path::new(n))?);
        }
    }
    let mut seen = std::collections::HashSet::new();
    for s in &sources {
        if !seen.insert(s.info.name.clone()) {
            let message = format!("artefact `{}` given twice", s.info.name);
            return Err(DatasetError::Config { path: PathBuf::from(&s.info.name), message });
        }
    }
    Ok(sources)
}

/// A mesh file as a generation source (its name from the file stem).
pub fn file_source(path: &Path) -> Result<ArtefactSource, DatasetError> {
    let (mesh, _) = photopose_render::mesh::load_mesh(path, &Default::default())?;
    let bytes =
        std::fs::read(path).map_err(|e| DatasetError::Io { path: path.to_path_buf(), message: e.to_string() })?;
    let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "part".into());
    let ext = path.extension().map(|s| s.to_string_lossy().to_ascii_lowercase()).unwrap_or_else(|| "stl".into());
    if ext == "gltf" || ext == "obj" {
        return Err(DatasetError::Config {
            path: path.to_path_buf(),
            message: "give a single-file mesh (.stl, .ply, .glb) so the dataset can hold a copy".into(),
        });
    }
    Ok(ArtefactSource {
        info: ArtefactInfo { name, description: path.display().to_string(), symmetries_discrete: vec![] },
        mesh,
        bytes,
        ext,
    })
}
