//! Saving and loading a fitted scene: one versioned binary file holding everything needed to
//! render or continue fitting (configuration, normalisation, cameras, parameters, Adam
//! moments, optimiser state). Loading memory-maps the file (memmap2) and checks magic,
//! version, every length and an FNV-1a checksum before using a byte: a corrupt or truncated
//! file is an error, never a crash.
//!
//! Layout (little endian): b"SNFSCENE", u32 version, u64 header length, the header (JSON),
//! u64 float count P, P params, P adam_m, P adam_v, u64 state length, state bytes,
//! u64 FNV-1a of everything before it.

use super::gpu_scene::{Normalization, Snapshot};
use super::FitConfig;
use crate::data::camera::{Intrinsics, Pose};
use crate::error::{Error, Result};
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
}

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
        let version = u32::from_le_bytes(b[8..12].try_into().map_err(|_| bad("truncated".into()))?);
        if version != VERSION {
            return Err(bad(format!("format version {version}, this engine reads {VERSION}")));
        }
        if fnv1a(body) != sum {
            return Err(bad("checksum mismatch: the file is corrupt or truncated".into()));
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
        let header: SavedHeader = serde_json::from_slice(take(hlen)?).map_err(|e| bad(format!("header: {e}")))?;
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
        let expected = header.config.field.layout()?.param_floats as usize;
        if params.len() != expected {
            return Err(bad(format!("{} parameters, the saved configuration needs {expected}", params.len())));
        }
        Ok(SavedScene { header, snapshot: Snapshot { params, adam_m, adam_v, state, occupancy } })
    }

    /// Writes the file.
    pub fn save(&self, path: &Path) -> Result<()> {
        let bytes = self.to_bytes()?;
        std::fs::write(path, bytes).map_err(|e| Error::Data {
            file: path.display().to_string(),
            field: "(output)".into(),
            msg: e.to_string(),
        })
    }

    /// Memory-maps and parses a file.
    pub fn load(path: &Path) -> Result<SavedScene> {
        let err = |msg: String| Error::Data { file: path.display().to_string(), field: "(saved scene)".into(), msg };
        let file = std::fs::File::open(path).map_err(|e| err(format!("cannot open: {e}")))?;
        // SAFETY: the map is read-only and private to this call; a concurrent truncation by
        // another process could still fault, which is the documented limit of memory-mapping.
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|e| err(format!("cannot map: {e}")))?;
        Self::from_bytes(&map, &path.display().to_string())
    }
}

impl SavedScene {
    /// Captures a fitted scene.
    pub fn from_fit(gpu: &mut super::GpuScene, scene: &crate::data::Scene) -> Result<SavedScene> {
        let snapshot = gpu.snapshot()?;
        let cameras = scene
            .frames
            .iter()
            .map(|f| SavedCamera { stem: f.stem.clone(), intrinsics: f.intrinsics, pose: f.pose })
            .collect();
        Ok(SavedScene {
            header: SavedHeader {
                engine: env!("CARGO_PKG_VERSION").into(),
                config: gpu.config,
                norm: gpu.norm,
                airlight_prior: gpu.airlight_prior(),
                depth_unit_scale: scene.depth_unit_scale,
                cameras,
            },
            snapshot,
        })
    }

    /// Rebuilds the GPU state for rendering the saved cameras followed by `extra` ones.
    /// Returns it with a scene of those cameras (black images: only the cameras matter).
    pub fn to_gpu(
        &self,
        ctx: &std::sync::Arc<crate::gpu::Context>,
        extra: &[SavedCamera],
    ) -> Result<(super::GpuScene, crate::data::Scene)> {
        use crate::data::{image::RgbImage, Frame, Scene, Split};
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
        let scene =
            Scene { root: Default::default(), frames, fog_truth: None, depth_unit_scale: self.header.depth_unit_scale };
        let mut gpu =
            super::GpuScene::new(ctx, &scene, &self.header.config, &self.snapshot.params, self.header.airlight_prior)?;
        gpu.norm = self.header.norm;
        gpu.restore(&self.snapshot)?;
        Ok((gpu, scene))
    }
}
