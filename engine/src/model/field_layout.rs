//! The scene field's configuration and where its parameters live in the flat parameter
//! buffer: the multiresolution hash grid, the density MLP, the colour MLP, the medium and
//! the background colour. One pure function computes the layout; the GPU and the reference
//! share it.

use super::medium::MediumKind;
use super::{Activation, MlpLayout, MlpShape};
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// Multiresolution hash encoding (instant-ngp).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HashGridConfig {
    /// Levels. Default 12.
    pub levels: u32,
    /// Features per level (2 or 4). Default 2.
    pub features: u32,
    /// log2 of the table size per level. Default 15.
    pub log2_table: u32,
    /// Coarsest resolution. Default 16.
    pub base_resolution: u32,
    /// Finest resolution. Default 512.
    pub max_resolution: u32,
}

impl Default for HashGridConfig {
    fn default() -> Self {
        HashGridConfig { levels: 12, features: 2, log2_table: 15, base_resolution: 16, max_resolution: 512 }
    }
}

/// One level of the grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GridLevel {
    /// Cells per axis.
    pub resolution: u32,
    /// Entries in the level's table (dense levels use fewer than the hash table size).
    pub entries: u32,
    /// Whether vertices are hashed (false: dense indexing).
    pub hashed: bool,
    /// First float of the level in the parameter buffer.
    pub offset: u32,
}

impl HashGridConfig {
    /// Checks the allowed ranges.
    pub fn validate(&self) -> Result<()> {
        if !(1..=16).contains(&self.levels) {
            return Err(Error::Config(format!("hash grid levels {} not in 1..=16", self.levels)));
        }
        if ![1, 2, 4].contains(&self.features) {
            return Err(Error::Config(format!("hash grid features per level {} not in [1, 2, 4]", self.features)));
        }
        if !(10..=22).contains(&self.log2_table) {
            return Err(Error::Config(format!("hash grid log2_table {} not in 10..=22", self.log2_table)));
        }
        if self.base_resolution < 2 || self.max_resolution < self.base_resolution || self.max_resolution > 1 << 16 {
            return Err(Error::Config(format!(
                "hash grid resolutions {}..{} invalid (2 <= base <= max <= 65536)",
                self.base_resolution, self.max_resolution
            )));
        }
        Ok(())
    }

    /// Output width: levels x features.
    pub fn output_dims(&self) -> u32 {
        self.levels * self.features
    }

    /// The levels, with offsets relative to `base` (floats).
    pub fn levels_layout(&self, base: u32) -> Vec<GridLevel> {
        let growth = if self.levels > 1 {
            ((f64::from(self.max_resolution).ln() - f64::from(self.base_resolution).ln()) / f64::from(self.levels - 1))
                .exp()
        } else {
            1.0
        };
        let table = 1u64 << self.log2_table;
        let mut off = base;
        (0..self.levels)
            .map(|l| {
                let resolution = (f64::from(self.base_resolution) * growth.powi(l as i32)).floor() as u32;
                let dense = u64::from(resolution + 1).pow(3);
                let (entries, hashed) = if dense <= table { (dense as u32, false) } else { (table as u32, true) };
                let level = GridLevel { resolution, entries, hashed, offset: off };
                off += (entries * self.features).div_ceil(64) * 64;
                level
            })
            .collect()
    }
}

/// The whole field.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FieldConfig {
    /// The hash grid.
    pub grid: HashGridConfig,
    /// Hidden width of both MLPs (16, 32, 64 or 128). Default 32.
    pub width: u32,
    /// Hidden layers of the density MLP. Default 1.
    pub density_hidden: u32,
    /// Hidden layers of the colour MLP. Default 2.
    pub color_hidden: u32,
    /// Geometry features passed from the density MLP to the colour MLP. Default 15.
    pub geo_features: u32,
    /// Medium model. Default homogeneous.
    pub medium: MediumKind,
    /// Vertices per axis of the `field` medium's grid (log sigma_p and airlight offsets) over
    /// the contracted cube. Default 32: the scene's inner radius then gets 16 cells across, so
    /// ground fog with a scale height of a few metres is resolved (12, the earlier default, left
    /// the built-in ground fog at 14.6 dB dehazed vs 16.7 with 32).
    pub medium_grid: u32,
    /// Colour depends on the view direction (SH inputs). Default true.
    pub view_dependent: bool,
}

impl Default for FieldConfig {
    fn default() -> Self {
        FieldConfig {
            grid: HashGridConfig::default(),
            width: 32,
            density_hidden: 1,
            color_hidden: 2,
            geo_features: 15,
            medium: MediumKind::Homogeneous,
            medium_grid: 32,
            view_dependent: true,
        }
    }
}

/// Spherical-harmonics coefficients of the view direction (degree 3).
pub const SH_COEFFS: u32 = 16;

/// Where everything lives.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldLayout {
    /// The configuration.
    pub config: FieldConfig,
    /// Grid levels.
    pub levels: Vec<GridLevel>,
    /// Density MLP: grid features -> [raw density, geo features].
    pub density: MlpLayout,
    /// First float of the density MLP.
    pub density_offset: u32,
    /// Colour MLP: [geo features, SH(dir)] -> rgb (sigmoid).
    pub color: MlpLayout,
    /// First float of the colour MLP.
    pub color_offset: u32,
    /// First float of the medium/background block.
    pub medium_offset: u32,
    /// First float of the `field` medium grid ([`MEDIUM_GRID_PLANES`](super::medium::MEDIUM_GRID_PLANES) planes of medium_grid^3
    /// floats: log sigma_p, then the r, g, b airlight logit offsets; absent otherwise).
    pub medium_grid_offset: u32,
    /// Total floats.
    pub param_floats: u32,
}

impl FieldConfig {
    /// The layout of every parameter.
    pub fn layout(&self) -> Result<FieldLayout> {
        self.grid.validate()?;
        let levels = self.grid.levels_layout(0);
        let grid_end =
            levels.last().map(|l| l.offset + (l.entries * self.grid.features).div_ceil(64) * 64).unwrap_or(0);
        let density = MlpShape {
            n_in: self.grid.output_dims(),
            width: self.width,
            hidden: self.density_hidden,
            n_out: 1 + self.geo_features,
            output: Activation::None,
        }
        .layout()?;
        let color = MlpShape {
            n_in: self.geo_features + SH_COEFFS,
            width: self.width,
            hidden: self.color_hidden,
            n_out: 3,
            output: Activation::Sigmoid,
        }
        .layout()?;
        let density_offset = grid_end;
        let color_offset = density_offset + density.param_floats;
        let medium_offset = color_offset + color.param_floats;
        let medium_grid_offset = medium_offset + 64;
        let grid_floats = self.medium.grid_floats(self.medium_grid)?.div_ceil(64) * 64;
        Ok(FieldLayout {
            config: *self,
            levels,
            density,
            density_offset,
            color,
            color_offset,
            medium_offset,
            medium_grid_offset,
            param_floats: medium_grid_offset + grid_floats,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_levels_grow_geometrically_and_switch_to_hashing() {
        let g = HashGridConfig { levels: 4, features: 2, log2_table: 12, base_resolution: 4, max_resolution: 32 };
        let l = g.levels_layout(0);
        assert_eq!(l.iter().map(|x| x.resolution).collect::<Vec<_>>(), vec![4, 8, 16, 32]);
        assert_eq!((l[0].entries, l[0].hashed), (125, false));
        assert_eq!((l[1].entries, l[1].hashed), (729, false));
        assert_eq!((l[2].entries, l[2].hashed), (4096, true)); // 17^3 > 4096
        assert_eq!(l[1].offset, 256); // 125 * 2 = 250 -> 256
        assert!(HashGridConfig { features: 3, ..g }.validate().is_err());
    }

    #[test]
    fn field_layout_is_contiguous_and_aligned() {
        let f = FieldConfig::default().layout().unwrap();
        assert_eq!(f.density_offset % 64, 0);
        assert_eq!(f.color_offset % 64, 0);
        assert_eq!(f.medium_offset % 64, 0);
        assert_eq!(f.density.shape.n_in, 24);
        assert_eq!(f.color.shape.n_in, 31);
        assert!(f.param_floats > f.medium_offset + crate::model::medium::MEDIUM_FLOATS);
    }
}
