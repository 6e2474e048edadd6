//! A loaded scene: frames with their images, cameras, optional depth and ground truth.

use super::camera::{Intrinsics, Pose};
use super::image::RgbImage;
use serde::{Deserialize, Serialize};

/// Train or held-out test frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Used for fitting.
    Train,
    /// Held out for evaluation.
    Test,
}

/// The fog a synthetic or fog-chamber scene was made with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FogTruth {
    /// Extinction in 1/(scene unit); for spatially varying fog, the value at height 0.
    pub sigma_p: f64,
    /// Airlight colour in the images' encoding.
    pub airlight: [f64; 3],
    /// `homogeneous` (default) or `height` (sigma_p * exp(-y / height_scale)).
    #[serde(default)]
    pub kind: Option<String>,
    /// Scale height of height fog (scene units).
    #[serde(default)]
    pub height_scale: Option<f64>,
}

/// One frame.
#[derive(Debug, Clone)]
pub struct Frame {
    /// The image file's stem (output files are named after it).
    pub stem: String,
    /// The image as loaded, values in [0, 1] in the file's encoding (sRGB for 8-bit PNG/JPEG).
    pub image: RgbImage,
    /// Camera intrinsics.
    pub intrinsics: Intrinsics,
    /// Camera-to-world, OpenGL convention.
    pub pose: Pose,
    /// z-depth in scene units per pixel (0 where there is no measurement).
    pub depth: Option<Vec<f32>>,
    /// Ground-truth clear image (synthetic / fog-chamber data only).
    pub clear: Option<RgbImage>,
    /// Train or test.
    pub split: Split,
}

/// A scene: frames plus what is known about it.
#[derive(Debug, Clone)]
pub struct Scene {
    /// The folder it was loaded from.
    pub root: std::path::PathBuf,
    /// All frames, in file order.
    pub frames: Vec<Frame>,
    /// Fog ground truth, if the scene has one.
    pub fog_truth: Option<FogTruth>,
    /// Depth PNG value times this is metres (nerfstudio's `depth_unit_scale_factor`).
    pub depth_unit_scale: f64,
}

impl Scene {
    /// Frames of one split.
    pub fn split(&self, s: Split) -> impl Iterator<Item = &Frame> {
        self.frames.iter().filter(move |f| f.split == s)
    }
}
