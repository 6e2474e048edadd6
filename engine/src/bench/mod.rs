//! The benchmark suite's fits (not tests): speed against error on the built-in scenes under
//! several configurations, the paper's ablation in our terms, and how cost scales. The `bench`
//! binary runs them and writes CSV, markdown and PNG plots; everything here reports speed and
//! the error it reached from the same run.

pub mod ablation;
pub mod curves;
pub mod dehaze;
pub mod render;
pub mod scaling;
pub mod stream;

use crate::data::synthetic::{generate, FogModel, SyntheticConfig};
use crate::data::Scene;

/// A built-in scene by name: `homogeneous` (sigma_p 0.04, visibility 75 m), `light` (0.015),
/// `dense` (0.08), `extreme` (0.25: far objects invisible), `height` (ground fog 0.15 with a
/// 3 m scale height), `clear` (no fog).
pub fn scene(name: &str, seed: u64) -> Option<Scene> {
    let fog = match name {
        "homogeneous" => FogModel::Homogeneous { sigma_p: 0.04 },
        "light" => FogModel::Homogeneous { sigma_p: 0.015 },
        "dense" => FogModel::Homogeneous { sigma_p: 0.08 },
        "extreme" => FogModel::Homogeneous { sigma_p: 0.25 },
        "height" => FogModel::Height { sigma_p: 0.15, height_scale: 3.0 },
        "clear" => FogModel::None,
        _ => return None,
    };
    Some(generate(&SyntheticConfig { fog, seed, ..Default::default() }))
}

/// Every built-in scene name.
pub const SCENES: [&str; 6] = ["homogeneous", "light", "dense", "extreme", "height", "clear"];
