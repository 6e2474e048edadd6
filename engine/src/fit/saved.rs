//! Saving and loading a fitted scene: one versioned binary file holding everything needed to
//! render or continue fitting (configuration, normalisation, cameras, parameters, Adam
//! moments, optimiser state). Saving replaces the file atomically. Loading reads the file
//! and checks magic, checksum (FNV-1a), version and every length before using a byte, then
//! every field (sizes, cameras, normalisation, finite parameters): a corrupt, truncated or
//! forged file is an error, never a crash.
//!
//! Layout (little endian): b"SNFSCENE", u32 version, u64 header length, the header (JSON),
//! u64 float count P, P params, P adam_m, P adam_v, u64 state length, state bytes,
//! u64 FNV-1a of everything before it.

use super::gpu_scene::{Normalization, Snapshot};
use super::FitConfig;
use crate::data::camera::{check_intrinsics, check_pose, Intrinsics, Pose, MAX_TRANSLATION};
use crate::data::files;
use crate::data::scene::check_depth_unit_scale;
use crate::error::{Error, Result};
use crate::kernels::optim_schedule::STATE_BYTES;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// File format version.
pub const VERSION: u32 = 3;
const MAGIC: &[u8; 8] = b"SNFSCENE";

/// A camera of the fitted scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SavedCamera {
    /// Frame stem.
    pub stem: String,
    /// Intrinsics.
    pub intrinsics: Intrinsics,
    /// Camera-to-world.
    pub pose: Pose,
    /// The camera as the caller gave it, when the fit saw its frame shrunk by the header's
    /// `input_downscale`: the size its outputs come back at.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input: Option<Intrinsics>,
}

/// Everything but the arrays.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SavedHeader {
    /// Engine version that wrote it.
    pub engine: String,
    /// The fit configuration.
    pub config: FitConfig,
    /// Sampler normalisation.
    pub norm: Normalization,
    /// Airlight prior c_p0 in the compositing space.
    pub airlight_prior: [f64; 3],
    /// Depth unit of the input (for writing depth PNGs).
    pub depth_unit_scale: f64,
    /// The fitted cameras.
    pub cameras: Vec<SavedCamera>,
    /// The integer factor the frames were shrunk by for the fit (1: fitted as given).
    #[serde(default = "one")]
    pub input_downscale: u32,
}

fn one() -> u32 {
    1
}

/// The largest input downscale a saved scene may hold.
const MAX_INPUT_DOWNSCALE: u32 = 4096;

/// A fitted scene in memory.
#[derive(Debug, Clone, PartialEq)]
pub struct SavedScene {
    /// Header.
    pub header: SavedHeader,
    /// Trainable state.
    pub snapshot: Snapshot,
}

fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

impl SavedScene {
    /// The file bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let header = serde_json::to_vec(&self.header).map_err(|e| Error::Config(format!("header: {e}")))?;
        let s = &self.snapshot;
        let mut out = Vec::with_capacity(64 + header.len() + 12 * s.params.len() + s.state.len());
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&VERSION.to_le_bytes());
        out.extend_from_slice(&(header.len() as u64).to_le_bytes());
        out.extend_from_slice(&header);
        out.extend_from_slice(&(s.params.len() as u64).to_le_bytes());
        for v in [&s.params, &s.adam_m, &s.adam_v] {
            for x in v.iter() {
                out.extend_from_slice(&x.to_le_bytes());
            }
        }
        out.extend_from_slice(&(s.state.len() as u64).to_le_bytes());
        out.extend_from_slice(&s.state);
        out.extend_from_slice(&(s.occupancy.len() as u64).to_le_bytes());
        for x in &s.occupancy {
            out.extend_from_slice(&x.to_le_bytes());
        }
        let sum = fnv1a(&out);
        out.extend_from_slice(&sum.to_le_bytes());
        Ok(out)
    }

    /// Parses file bytes, checking every length and the checksum first.
    pub fn from_bytes(b: &[u8], name: &str) -> Result<SavedScene> {
        let bad = |msg: String| Error::Data { file: name.to_string(), field: "(saved scene)".into(), msg };
        if b.len() < 8 + 4 + 8 + 8 || &b[..8] != MAGIC {
            return Err(bad("not a scatternerf scene file (bad magic or too short)".into()));
        }
        let (body, tail) = b.split_at(b.len() - 8);
        let sum = u64::from_le_bytes(tail.try_into().map_err(|_| bad("truncated".into()))?);
        // The checksum first: a flipped version byte is corruption, not a version from the future.
        if fnv1a(body) != sum {
            return Err(bad("checksum mismatch: the file is corrupt or truncated".into()));
        }
        let version = u32::from_le_bytes(b[8..12].try_into().map_err(|_| bad("truncated".into()))?);
        if version != VERSION {
            return Err(bad(format!("format version {version}, this engine reads {VERSION}")));
        }
        let mut at = 12usize;
        let mut take = |n: usize| -> Result<&[u8]> {
            let end = at.checked_add(n).filter(|&e| e <= body.len()).ok_or_else(|| bad("truncated".into()))?;
            let s = &body[at..end];
            at = end;
            Ok(s)
        };
        let u64_at = |s: &[u8]| u64::from_le_bytes(s.try_into().unwrap_or([0; 8]));
        let hlen = usize::try_from(u64_at(take(8)?)).map_err(|_| bad("header length".into()))?;
        let mut header: SavedHeader = serde_json::from_slice(take(hlen)?).map_err(|e| bad(format!("header: {e}")))?;
        // Camera names become file names: sanitised here too, whoever wrote the file.
        for c in &mut header.cameras {
            c.stem = files::safe_stem(&c.stem);
        }
        let p = usize::try_from(u64_at(take(8)?)).map_err(|_| bad("parameter count".into()))?;
        let mut arrays = Vec::with_capacity(3);
        for _ in 0..3 {
            let bytes = take(p.checked_mul(4).ok_or_else(|| bad("parameter count".into()))?)?;
            arrays.push(
                bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect::<Vec<f32>>(),
            );
        }
        let slen = usize::try_from(u64_at(take(8)?)).map_err(|_| bad("state length".into()))?;
        let state = take(slen)?.to_vec();
        let olen = usize::try_from(u64_at(take(8)?)).map_err(|_| bad("occupancy length".into()))?;
        let occupancy = take(olen.checked_mul(4).ok_or_else(|| bad("occupancy length".into()))?)?
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        if at != body.len() {
            return Err(bad("trailing bytes".into()));
        }
        let adam_v = arrays.pop().unwrap_or_default();
        let adam_m = arrays.pop().unwrap_or_default();
        let params = arrays.pop().unwrap_or_default();
        let snapshot = Snapshot { params, adam_m, adam_v, state, occupancy };
        validate(&header, &snapshot).map_err(bad)?;
        Ok(SavedScene { header, snapshot })
    }

    /// Writes the file atomically ([`files::write_atomic`]): a crash or a kill during the
    /// write leaves the previous file whole.
    pub fn save(&self, path: &Path) -> Result<()> {
        files::write_atomic(path, &self.to_bytes()?)
    }

    /// Reads and parses a file (a regular file of at most [`MAX_FILE_BYTES`]). The file is read
    /// into memory rather than mapped: a mapped file that another process truncates faults
    /// (SIGBUS) on the next read, and parsing reads every byte for the checksum anyway.
    pub fn load(path: &Path) -> Result<SavedScene> {
        let bytes = files::read_regular(path, MAX_FILE_BYTES, "(saved scene)")?;
        Self::from_bytes(&bytes, &path.display().to_string())
    }
}

/// The largest saved scene read: 4 GiB.
pub const MAX_FILE_BYTES: u64 = 4 << 30;

/// The most pixels all cameras of a saved scene together may have (as for a loaded scene).
pub const MAX_SCENE_PIXELS: u64 = 1 << 28;

/// The most cameras a saved scene may hold.
pub const MAX_CAMERAS: usize = 100_000;

/// Checks every field of a parsed file as strictly as a transforms.json is checked, so that a
/// forged file whose checksum was recomputed is an error, not an abort or a flat image.
fn validate(h: &SavedHeader, s: &Snapshot) -> std::result::Result<(), String> {
    h.config.validate().map_err(|e| format!("config: {e}"))?;
    let layout = h.config.field.layout().map_err(|e| format!("config.field: {e}"))?;
    let n = &h.norm;
    if !(n.centre.iter().all(|c| c.is_finite() && c.abs() <= MAX_TRANSLATION)
        && n.radius.is_finite()
        && n.radius > 0.0
        && n.near.is_finite()
        && n.near > 0.0
        && n.far.is_finite()
        && n.far > n.near)
    {
        return Err(format!("norm {n:?}: needs a finite centre, radius > 0 and 0 < near < far"));
    }
    if !h.airlight_prior.iter().all(|a| (0.0..=1.0).contains(a)) {
        return Err(format!("airlight_prior {:?} must lie in [0, 1]", h.airlight_prior));
    }
    check_depth_unit_scale(h.depth_unit_scale).map_err(|e| format!("depth_unit_scale: {e}"))?;
    if h.cameras.is_empty() || h.cameras.len() > MAX_CAMERAS {
        return Err(format!("{} cameras: needs 1..={MAX_CAMERAS}", h.cameras.len()));
    }
    if !(1..=MAX_INPUT_DOWNSCALE).contains(&h.input_downscale) {
        return Err(format!("input_downscale {} must be 1..={MAX_INPUT_DOWNSCALE}", h.input_downscale));
    }
    let mut pixels = 0u64;
    for (i, c) in h.cameras.iter().enumerate() {
        check_intrinsics(&c.intrinsics).map_err(|e| format!("cameras[{i}].intrinsics: {e}"))?;
        check_pose(&c.pose).map_err(|e| format!("cameras[{i}].pose: {e}"))?;
        pixels += u64::from(c.intrinsics.width) * u64::from(c.intrinsics.height);
        let k = h.input_downscale;
        match &c.input {
            None if k > 1 => return Err(format!("cameras[{i}]: no input camera with input_downscale {k}")),
            Some(_) if k == 1 => return Err(format!("cameras[{i}]: an input camera with input_downscale 1")),
            Some(inp) => {
                check_intrinsics(inp).map_err(|e| format!("cameras[{i}].input: {e}"))?;
                if inp.downscaled(k) != c.intrinsics {
                    return Err(format!("cameras[{i}]: the input camera shrunk by {k} is not the fitted one"));
                }
            }
            None => {}
        }
    }
    if pixels > MAX_SCENE_PIXELS {
        return Err(format!("the cameras hold {pixels} pixels in all, more than the {MAX_SCENE_PIXELS} allowed"));
    }
    let p = layout.param_floats as usize;
    if s.params.len() != p {
        return Err(format!("{} parameters, the saved configuration needs {p}", s.params.len()));
    }
    if s.adam_m.len() != p || s.adam_v.len() != p {
        return Err("optimiser moments do not match the parameter count".into());
    }
    let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
    if !finite(&s.params) || !finite(&s.adam_m) || !s.adam_v.iter().all(|x| x.is_finite() && *x >= 0.0) {
        return Err("parameters or optimiser moments are not finite".into());
    }
    if s.state.len() != STATE_BYTES as usize {
        return Err(format!("optimiser state of {} bytes, expected {STATE_BYTES}", s.state.len()));
    }
    let cells = (h.config.occupancy_res() as usize).pow(3);
    if s.occupancy.len() != cells || !finite(&s.occupancy) {
        return Err(format!("occupancy grid of {} cells, expected {cells} finite values", s.occupancy.len()));
    }
    Ok(())
}

impl SavedScene {
    /// Captures a fitted scene.
    pub fn from_fit(gpu: &mut super::GpuScene, scene: &crate::data::Scene) -> Result<SavedScene> {
        let snapshot = gpu.snapshot()?;
        let cameras = scene
            .frames
            .iter()
            .map(|f| SavedCamera {
                stem: files::safe_stem(&f.stem),
                intrinsics: f.intrinsics,
                pose: f.pose,
                input: None,
            })
            .collect();
        Ok(SavedScene {
            header: SavedHeader {
                engine: env!("CARGO_PKG_VERSION").into(),
                config: gpu.config,
                norm: gpu.normalization(),
                airlight_prior: gpu.airlight_prior(),
                depth_unit_scale: scene.depth_unit_scale,
                cameras,
                input_downscale: 1,
            },
            snapshot,
        })
    }

    /// Rebuilds the GPU state for rendering the saved cameras followed by `extra` ones, with a
    /// render-only capacity (no training buffers, no frame pixels). Returns it with a scene of
    /// those cameras (black images on the host: only the cameras matter; none is uploaded).
    pub fn to_gpu(
        &self,
        ctx: &std::sync::Arc<crate::gpu::Context>,
        extra: &[SavedCamera],
    ) -> Result<(super::GpuScene, crate::data::Scene)> {
        use crate::data::{image::RgbImage, Frame, Scene, Split};
        // The device plan is checked against the budget before any host image is made.
        let cams: Vec<&SavedCamera> = self.header.cameras.iter().chain(extra).collect();
        let cap = super::gpu_scene::Capacity {
            frames: cams.len() as u32,
            pixels: cams.iter().map(|c| u64::from(c.intrinsics.width) * u64::from(c.intrinsics.height)).sum(),
            max_size: (
                cams.iter().map(|c| c.intrinsics.width).max().unwrap_or(1),
                cams.iter().map(|c| c.intrinsics.height).max().unwrap_or(1),
            ),
            render_only: true,
        };
        let (plan, _) = super::GpuScene::plan_capacity(cap, &self.header.config)?;
        plan.check(self.header.config.memory_budget, ctx.caps().max_storage_range)?;
        let frames = self
            .header
            .cameras
            .iter()
            .chain(extra)
            .map(|c| Frame {
                stem: c.stem.clone(),
                image: RgbImage::new(c.intrinsics.width, c.intrinsics.height),
                intrinsics: c.intrinsics,
                pose: c.pose,
                depth: None,
                clear: None,
                split: Split::Train,
            })
            .collect();
        let scene = Scene {
            root: Default::default(),
            frames,
            fog_truth: None,
            depth_unit_scale: self.header.depth_unit_scale,
            warnings: Vec::new(),
            inputs: Vec::new(),
        };
        let mut gpu = super::GpuScene::create(ctx, cap, &self.header.config)?;
        gpu.set_frames(&scene)?;
        gpu.set_params(&self.snapshot.params, self.header.airlight_prior)?;
        gpu.set_normalization(self.header.norm)?;
        gpu.restore(&self.snapshot)?;
        Ok((gpu, scene))
    }
}
