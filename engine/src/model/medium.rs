//! The medium model's parameters (none / homogeneous / field): where they sit in the flat
//! parameter buffer, how they start from the data's priors, and how the fitted fog is read
//! back. The one place that knows the medium block's offsets; the kernels read the same
//! layout (`field_head.comp`, `field_head_backward.comp`) and the reference interpolates the
//! grid (`reference::field::medium_log_sigma`, `medium_airlight`).
//!
//! Block at `FieldLayout::medium_offset` ([`MEDIUM_FLOATS`] floats):
//! [`LOG_SIGMA`], the airlight logits at [`AIRLIGHT`], the background logits at [`BACKGROUND`].
//! The `field` model adds [`MEDIUM_GRID_PLANES`] planes of medium_grid^3 vertices at
//! `medium_grid_offset`: log sigma_p, then three airlight logit offsets.

use super::field_layout::FieldLayout;
use crate::data::color::ColorSpace;
use crate::data::scene::Normalization;
use crate::error::{Error, Result};
use crate::stats::median;
use serde::{Deserialize, Serialize};

/// The medium model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MediumKind {
    /// No medium: a plain NeRF.
    None,
    /// Global sigma_p and airlight (Koschmieder).
    Homogeneous,
    /// Spatially varying sigma_p(x) and airlight c_p(x) (global logits plus offsets) on a
    /// coarse grid over the contracted scene (fog banks, ground fog).
    Field,
}

impl MediumKind {
    /// Every model, each holding the parameters of those before it (a scene made for the
    /// last can switch to any).
    pub const ALL: [MediumKind; 3] = [MediumKind::None, MediumKind::Homogeneous, MediumKind::Field];

    /// Its branch in `field_head.comp` and `field_head_backward.comp` (their MEDIUM
    /// specialization constant).
    pub fn shader_branch(self) -> i32 {
        match self {
            MediumKind::None => 0,
            MediumKind::Homogeneous => 1,
            MediumKind::Field => 2,
        }
    }

    /// Floats of its grid after the medium block, for a grid of `grid` vertices a side:
    /// [`MEDIUM_GRID_PLANES`] planes of grid^3 vertices for the `field` model (log sigma_p,
    /// then the r, g, b airlight logit offsets: c_p(x) = sigmoid(global logit + trilinear
    /// offset)), none otherwise.
    pub fn grid_floats(self, grid: u32) -> Result<u32> {
        match self {
            MediumKind::None | MediumKind::Homogeneous => Ok(0),
            MediumKind::Field if (2..=64).contains(&grid) => Ok(MEDIUM_GRID_PLANES * grid.pow(3)),
            MediumKind::Field => Err(Error::Config(format!("medium_grid {grid} not in 2..=64"))),
        }
    }
}

/// Medium and background parameters (floats) at the end of the buffer:
/// log sigma_p, c_p logits (3), background logits (3), one spare.
pub const MEDIUM_FLOATS: u32 = 8;

/// Planes of the `field` medium grid: log sigma_p and three airlight logit offsets.
pub const MEDIUM_GRID_PLANES: u32 = 4;

/// Offset of log sigma_p in the medium block.
pub const LOG_SIGMA: usize = 0;
/// Offset of the three airlight logits.
pub const AIRLIGHT: usize = 1;
/// Offset of the three background logits.
pub const BACKGROUND: usize = 4;
const _: () = assert!(BACKGROUND + 3 <= MEDIUM_FLOATS as usize);

/// The fitted fog, in the input's units and colour encoding.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FogEstimate {
    /// Medium model.
    pub medium: MediumKind,
    /// Extinction, 1 / scene unit (1/m for metric poses); for the `field` medium, its value at
    /// the scene centre.
    pub sigma_p: f64,
    /// Airlight in the input images' encoding.
    pub airlight: [f64; 3],
    /// Meteorological visibility 3 / sigma_p (scene units); infinite without fog.
    pub visibility: f64,
}

fn logit(p: f64) -> f64 {
    let p = p.clamp(1e-4, 1.0 - 1e-4);
    (p / (1.0 - p)).ln()
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// Starts the medium block (and the `field` grid's log sigma_p plane) from a global sigma_p
/// and airlight (compositing space); the background starts at the airlight and the grid's
/// airlight offsets at zero.
pub fn start(layout: &FieldLayout, params: &mut [f32], sigma_p: f64, airlight: [f64; 3]) {
    let m = layout.medium_offset as usize;
    params[m + LOG_SIGMA] = sigma_p.max(1e-8).ln() as f32;
    for c in 0..3 {
        params[m + AIRLIGHT + c] = logit(airlight[c]) as f32;
        params[m + BACKGROUND + c] = logit(airlight[c]) as f32;
    }
    if layout.config.medium == MediumKind::Field {
        start_grid(layout, params, &vec![sigma_p; layout.config.medium_grid.pow(3) as usize]);
    }
}

/// Sets the `field` grid's log sigma_p plane from per-vertex sigma_p values.
pub fn start_grid(layout: &FieldLayout, params: &mut [f32], sigma_p: &[f64]) {
    let g = layout.medium_grid_offset as usize;
    for (v, s) in params[g..g + sigma_p.len()].iter_mut().zip(sigma_p) {
        *v = s.max(1e-8).ln() as f32;
    }
}

/// Initial sigma_p of every vertex of the `field` medium grid: the median of the multi-view
/// estimates whose path midpoint (contracted like the samples) is nearest to that vertex, where
/// at least 20 fall there; `fallback` (the global estimate) elsewhere.
pub fn field_initial_grid(estimates: &[(f64, [f64; 3])], norm: &Normalization, grid: u32, fallback: f64) -> Vec<f64> {
    let n = grid as usize;
    let mut buckets: Vec<Vec<f64>> = vec![Vec::new(); n * n * n];
    for (s, mid) in estimates {
        let u = crate::reference::field::contract(*mid, norm.centre, norm.radius);
        let v = u.map(|x| ((x.clamp(0.0, 1.0) * (n - 1) as f64).round() as usize).min(n - 1));
        buckets[v[0] + v[1] * n + v[2] * n * n].push(*s);
    }
    buckets
        .into_iter()
        .map(|mut b| if b.len() < 20 { fallback } else { median(&mut b).map_or(fallback, |s| s.max(1e-6)) })
        .collect()
}

/// Reads the fitted fog from the parameters: for the `field` medium, its values at the scene
/// centre (the cameras' mean position).
pub fn readout(layout: &FieldLayout, params: &[f32], color_space: ColorSpace) -> FogEstimate {
    readout_block(layout, &params[layout.medium_offset as usize..], color_space)
}

/// [`readout`] from the medium block alone (the parameters from `medium_offset` on).
pub fn readout_block(layout: &FieldLayout, block: &[f32], color_space: ColorSpace) -> FogEstimate {
    let medium = layout.config.medium;
    let logits = [0, 1, 2].map(|c| f64::from(block[AIRLIGHT + c]));
    let mut airlight = logits.map(sigmoid);
    let sigma_p = match medium {
        MediumKind::None => 0.0,
        MediumKind::Homogeneous => f64::from(block[LOG_SIGMA]).exp(),
        MediumKind::Field => {
            let g = (layout.medium_grid_offset - layout.medium_offset) as usize;
            let n = layout.config.medium_grid as usize;
            let planes = MEDIUM_GRID_PLANES as usize * n * n * n;
            let values: Vec<f64> = block[g..g + planes].iter().map(|&v| f64::from(v)).collect();
            airlight = crate::reference::field::medium_airlight(layout.config.medium_grid, &values, logits, [0.5; 3]);
            crate::reference::field::medium_log_sigma(layout.config.medium_grid, &values, [0.5; 3]).exp()
        }
    };
    airlight = airlight.map(|a| color_space.encode(a));
    FogEstimate { medium, sigma_p, airlight, visibility: visibility(sigma_p) }
}

/// Meteorological visibility 3 / sigma_p (Koschmieder's 5% contrast threshold), in the units
/// of 1 / sigma_p; infinite without fog.
pub fn visibility(sigma_p: f64) -> f64 {
    if sigma_p > 0.0 {
        3.0 / sigma_p
    } else {
        f64::INFINITY
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::FieldConfig;

    #[test]
    fn what_starts_is_what_is_read_back() {
        for medium in [MediumKind::Homogeneous, MediumKind::Field] {
            let layout = FieldConfig { medium, medium_grid: 4, ..Default::default() }.layout().unwrap();
            let mut p = vec![0.0f32; layout.param_floats as usize];
            start(&layout, &mut p, 0.04, [0.2, 0.5, 0.7]);
            let f = readout(&layout, &p, ColorSpace::Display);
            assert!((f.sigma_p - 0.04).abs() < 1e-6 && (f.visibility - 75.0).abs() < 1e-3, "{f:?}");
            for (a, b) in f.airlight.iter().zip([0.2, 0.5, 0.7]) {
                assert!((a - b).abs() < 1e-6, "{medium:?}: {:?}", f.airlight);
            }
        }
        let none = FieldConfig { medium: MediumKind::None, ..Default::default() }.layout().unwrap();
        let f = readout(&none, &vec![0.0; none.param_floats as usize], ColorSpace::Linear);
        assert!(f.sigma_p == 0.0 && f.visibility.is_infinite());
    }
}
