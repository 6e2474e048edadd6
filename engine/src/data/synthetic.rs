//! The built-in synthetic foggy street: a road with lane markings and sidewalks, buildings
//! with windows on both sides, poles, vehicles, a far backdrop and an overcast sky, seen by a
//! camera driving forward. Rendered by exact ray casting, so the clear frames, z-depth and fog
//! are exact. Fog is homogeneous (Koschmieder) or height fog `sigma(y) = sigma_p e^{-y/H}`
//! (integrated analytically), composited in linear radiance (default) or on sRGB values.
//! [`write`] stores it in the transforms.json layout that [`super::transforms::load`] reads.

use super::camera::{ray, Intrinsics, Pose};
use super::color::{linear_to_srgb, srgb_to_linear, ColorSpace};
use super::image::RgbImage;
use super::scene::{FogTruth, Frame, Scene, Split};
use serde::{Deserialize, Serialize};

/// Fog of a synthetic scene.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum FogModel {
    /// No fog.
    None,
    /// Constant extinction sigma_p (1/m).
    Homogeneous {
        /// Extinction, 1/m.
        sigma_p: f64,
    },
    /// Ground fog: sigma_p * exp(-height / height_scale).
    Height {
        /// Extinction at height 0, 1/m.
        sigma_p: f64,
        /// Scale height, m.
        height_scale: f64,
    },
}

/// What to generate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SyntheticConfig {
    /// Image width (px). Default 128.
    pub width: u32,
    /// Image height (px). Default 80.
    pub height: u32,
    /// Frames. Default 12.
    pub frames: u32,
    /// Metres driven between frames. Default 1.5.
    pub spacing: f64,
    /// Horizontal field of view, degrees. Default 70.
    pub fov_x_deg: f64,
    /// The fog. Default homogeneous, sigma_p = 0.04 / m (visibility 75 m).
    pub fog: FogModel,
    /// Airlight colour, sRGB-encoded. Default light grey-blue.
    pub airlight_srgb: [f64; 3],
    /// Which values the fog is composited on. Default linear.
    pub color_space: ColorSpace,
    /// Every n-th frame is a test frame. Default 4.
    pub test_every: u32,
    /// Seed of the scene layout and textures. Default 1.
    pub seed: u64,
}

impl Default for SyntheticConfig {
    fn default() -> Self {
        SyntheticConfig {
            width: 128,
            height: 80,
            frames: 12,
            spacing: 1.5,
            fov_x_deg: 70.0,
            fog: FogModel::Homogeneous { sigma_p: 0.04 },
            airlight_srgb: [0.78, 0.80, 0.83],
            color_space: ColorSpace::Linear,
            test_every: 4,
            seed: 1,
        }
    }
}

#[derive(Debug, Clone, Copy)]
enum Material {
    Asphalt,
    Marking,
    Sidewalk,
    Facade { base: [f64; 3], floor_h: f64, window_w: f64 },
    Pole,
    Vehicle { paint: [f64; 3] },
    Backdrop,
}

#[derive(Debug, Clone, Copy)]
struct Block {
    min: [f64; 3],
    max: [f64; 3],
    mat: Material,
}

/// Scene geometry: the ground plane y = 0 plus axis-aligned boxes, and a far wall.
struct Street {
    blocks: Vec<Block>,
    backdrop_z: f64,
}

fn hash(mut x: u64) -> u64 {
    x ^= x >> 33;
    x = x.wrapping_mul(0xff51afd7ed558ccd);
    x ^= x >> 33;
    x = x.wrapping_mul(0xc4ceb9fe1a85ec53);
    x ^ (x >> 33)
}

fn unit(seed: u64, k: u64) -> f64 {
    (hash(seed.wrapping_mul(0x9E3779B97F4A7C15) ^ k) >> 11) as f64 / (1u64 << 53) as f64
}

/// Smooth value noise in [0, 1] on a lattice of the given cell size.
fn noise(seed: u64, x: f64, y: f64, cell: f64) -> f64 {
    let (gx, gy) = (x / cell, y / cell);
    let (ix, iy) = (gx.floor(), gy.floor());
    let (fx, fy) = (gx - ix, gy - iy);
    let at = |dx: f64, dy: f64| unit(seed, (((ix + dx) as i64 as u64) << 32) ^ ((iy + dy) as i64 as u64 & 0xffff_ffff));
    let s = |t: f64| t * t * (3.0 - 2.0 * t);
    let (sx, sy) = (s(fx), s(fy));
    let top = at(0.0, 0.0) * (1.0 - sx) + at(1.0, 0.0) * sx;
    let bottom = at(0.0, 1.0) * (1.0 - sx) + at(1.0, 1.0) * sx;
    top * (1.0 - sy) + bottom * sy
}

impl Street {
    fn new(seed: u64, length: f64) -> Street {
        let mut blocks = Vec::new();
        let bricks =
            [[0.45, 0.22, 0.16], [0.70, 0.62, 0.50], [0.55, 0.55, 0.58], [0.80, 0.75, 0.62], [0.35, 0.30, 0.28]];
        for side in [-1.0f64, 1.0] {
            let mut z = 10.0;
            let mut k = if side < 0.0 { 0 } else { 1000 };
            while z > -length {
                let len = 8.0 + 10.0 * unit(seed, k);
                let height = 6.0 + 16.0 * unit(seed, k + 1);
                let setback = 6.5 + 1.5 * unit(seed, k + 2);
                let base = bricks[(unit(seed, k + 3) * bricks.len() as f64) as usize % bricks.len()];
                let (x0, x1) = if side < 0.0 { (-setback - 12.0, -setback) } else { (setback, setback + 12.0) };
                blocks.push(Block {
                    min: [x0, 0.0, z - len],
                    max: [x1, height, z],
                    mat: Material::Facade { base, floor_h: 3.0 + unit(seed, k + 4), window_w: 2.0 + unit(seed, k + 5) },
                });
                z -= len + 0.5;
                k += 10;
            }
        }
        let mut z = 0.0;
        let mut k = 5000;
        while z > -length {
            for x in [-4.2, 4.2] {
                blocks.push(Block {
                    min: [x - 0.12, 0.0, z - 0.12],
                    max: [x + 0.12, 5.5, z + 0.12],
                    mat: Material::Pole,
                });
            }
            z -= 14.0 + 4.0 * unit(seed, k);
            k += 1;
        }
        let paints = [[0.7, 0.08, 0.06], [0.08, 0.15, 0.55], [0.85, 0.85, 0.85], [0.1, 0.1, 0.1], [0.2, 0.45, 0.2]];
        let mut z = -12.0;
        let mut k = 7000;
        while z > -length {
            let lane = if unit(seed, k) < 0.5 { -1.75 } else { 1.75 };
            let paint = paints[(unit(seed, k + 1) * paints.len() as f64) as usize % paints.len()];
            blocks.push(Block {
                min: [lane - 0.9, 0.0, z - 4.3],
                max: [lane + 0.9, 1.5, z],
                mat: Material::Vehicle { paint },
            });
            z -= 12.0 + 14.0 * unit(seed, k + 2);
            k += 3;
        }
        Street { blocks, backdrop_z: -length - 40.0 }
    }

    /// Nearest hit along the ray: (distance, material, hit point, normal axis).
    fn intersect(&self, o: [f64; 3], d: [f64; 3]) -> Option<(f64, Material, [f64; 3], usize)> {
        let mut best: Option<(f64, Material, usize)> = None;
        let mut consider = |t: f64, m: Material, axis: usize| {
            if t > 1e-6 && best.map(|b| t < b.0).unwrap_or(true) {
                best = Some((t, m, axis));
            }
        };
        if d[1] < 0.0 {
            consider(-o[1] / d[1], Material::Asphalt, 1);
        }
        if d[2] < 0.0 {
            let t = (self.backdrop_z - o[2]) / d[2];
            let y = o[1] + t * d[1];
            let x = o[0] + t * d[0];
            if y < 25.0 + 10.0 * (0.05 * x).sin() {
                consider(t, Material::Backdrop, 2);
            }
        }
        for b in &self.blocks {
            let (mut t0, mut t1, mut axis) = (f64::NEG_INFINITY, f64::INFINITY, 0);
            let mut miss = false;
            for a in 0..3 {
                if d[a].abs() < 1e-12 {
                    if o[a] < b.min[a] || o[a] > b.max[a] {
                        miss = true;
                    }
                    continue;
                }
                let (mut n, mut f) = ((b.min[a] - o[a]) / d[a], (b.max[a] - o[a]) / d[a]);
                if n > f {
                    std::mem::swap(&mut n, &mut f);
                }
                if n > t0 {
                    t0 = n;
                    axis = a;
                }
                t1 = t1.min(f);
            }
            if !miss && t0 <= t1 && t0 > 0.0 {
                consider(t0, b.mat, axis);
            }
        }
        best.map(|(t, m, axis)| {
            let p = [o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]];
            let m = if let Material::Asphalt = m {
                let ax = p[0].abs();
                if ax > 3.6 {
                    Material::Sidewalk
                } else if (ax < 0.08 && (p[2] / 3.0).rem_euclid(2.0) < 1.0) || (ax > 3.35 && ax < 3.45) {
                    Material::Marking
                } else {
                    Material::Asphalt
                }
            } else {
                m
            };
            (t, m, p, axis)
        })
    }

    /// Linear albedo of a surface point.
    fn albedo(&self, seed: u64, m: Material, p: [f64; 3], axis: usize) -> [f64; 3] {
        let grain = |cell: f64| noise(seed, p[0] + 0.37 * p[1], p[2] + 0.61 * p[1], cell);
        match m {
            Material::Asphalt => {
                let g = 0.06 + 0.05 * grain(0.4) + 0.02 * grain(0.07);
                [g, g, g * 1.05]
            }
            Material::Marking => [0.75, 0.75, 0.72],
            Material::Sidewalk => {
                let tile =
                    if ((p[2] / 1.2).floor() as i64 + (p[0] / 1.2).floor() as i64) % 2 == 0 { 0.30 } else { 0.24 };
                [tile, tile, tile * 0.97]
            }
            Material::Facade { base, floor_h, window_w } => {
                let along = if axis == 0 { p[2] } else { p[0] };
                let in_window = (p[1] / floor_h).fract() > 0.35
                    && (p[1] / floor_h).fract() < 0.8
                    && p[1] > 2.5
                    && (along / window_w).rem_euclid(1.0) > 0.3
                    && (along / window_w).rem_euclid(1.0) < 0.75;
                if in_window {
                    [0.05, 0.07, 0.10]
                } else {
                    let v = 0.8 + 0.3 * grain(0.5);
                    [base[0] * v, base[1] * v, base[2] * v]
                }
            }
            Material::Pole => [0.12, 0.12, 0.13],
            Material::Vehicle { paint } => {
                if p[1] > 0.95 {
                    [0.04, 0.05, 0.06]
                } else {
                    paint
                }
            }
            Material::Backdrop => {
                let v = 0.5 + 0.5 * noise(seed, p[0], p[1], 6.0);
                [0.18 * v, 0.25 * v, 0.15 * v]
            }
        }
    }
}

/// Linear radiance of the overcast sky in direction d.
fn sky(d: [f64; 3]) -> [f64; 3] {
    let up = d[1].clamp(0.0, 1.0);
    [0.55 - 0.25 * up, 0.62 - 0.2 * up, 0.75 - 0.1 * up]
}

/// Light on a face: overcast ambient plus a soft sun from above-left-front.
fn shade(axis: usize, d: [f64; 3]) -> f64 {
    let sun = [-0.4, 0.8, 0.45];
    let n_sign = -d[axis].signum();
    let ndotl = (sun[axis] * n_sign).max(0.0);
    0.55 + 0.6 * ndotl
}

/// Optical depth along `o + t d` for t in [0, dist] (dist may be infinite).
pub fn optical_depth(fog: &FogModel, o: [f64; 3], d: [f64; 3], dist: f64) -> f64 {
    match *fog {
        FogModel::None => 0.0,
        FogModel::Homogeneous { sigma_p } => sigma_p * dist,
        FogModel::Height { sigma_p, height_scale: h } => {
            let start = (-o[1] / h).exp();
            if d[1].abs() < 1e-9 {
                sigma_p * start * dist
            } else {
                let end = if dist.is_finite() {
                    (-(o[1] + dist * d[1]) / h).exp()
                } else if d[1] > 0.0 {
                    0.0
                } else {
                    f64::INFINITY
                };
                sigma_p * h / d[1] * (start - end)
            }
        }
    }
}

/// One rendered view: foggy and clear (sRGB-encoded), z-depth (0 for sky) and transmission.
pub struct View {
    /// Foggy image, sRGB-encoded.
    pub foggy: RgbImage,
    /// Clear image, sRGB-encoded.
    pub clear: RgbImage,
    /// z-depth in metres, 0 where the ray hits nothing.
    pub depth: Vec<f32>,
    /// Transmission exp(-optical depth) per pixel.
    pub transmission: Vec<f32>,
}

/// Renders one view of the street.
pub fn render_view(cfg: &SyntheticConfig, intr: &Intrinsics, pose: &Pose) -> View {
    let street = Street::new(cfg.seed, f64::from(cfg.frames) * cfg.spacing + 120.0);
    let (w, h) = (intr.width, intr.height);
    let mut view = View {
        foggy: RgbImage::new(w, h),
        clear: RgbImage::new(w, h),
        depth: vec![0.0; (w * h) as usize],
        transmission: vec![0.0; (w * h) as usize],
    };
    let a_enc = cfg.airlight_srgb;
    let a_lin = a_enc.map(srgb_to_linear);
    for y in 0..h {
        for x in 0..w {
            let r = ray(intr, pose, f64::from(x) + 0.5, f64::from(y) + 0.5);
            let (dist, clear_lin) = match street.intersect(r.origin, r.dir) {
                Some((t, m, p, axis)) => {
                    let alb = street.albedo(cfg.seed, m, p, axis);
                    let s = shade(axis, r.dir);
                    (t, alb.map(|a| (a * s).min(1.0)))
                }
                None => (f64::INFINITY, sky(r.dir)),
            };
            let tr = (-optical_depth(&cfg.fog, r.origin, r.dir, dist)).exp();
            let clear_enc = clear_lin.map(linear_to_srgb);
            let foggy_enc: [f64; 3] = match cfg.color_space {
                ColorSpace::Linear => [0, 1, 2].map(|c| linear_to_srgb(tr * clear_lin[c] + (1.0 - tr) * a_lin[c])),
                ColorSpace::Display => [0, 1, 2].map(|c| tr * clear_enc[c] + (1.0 - tr) * a_enc[c]),
            };
            let i = (y * w + x) as usize;
            view.clear.set(x, y, clear_enc.map(|v| v as f32));
            view.foggy.set(x, y, foggy_enc.map(|v| v as f32));
            view.depth[i] = if dist.is_finite() { (dist / r.z_to_distance) as f32 } else { 0.0 };
            view.transmission[i] = tr as f32;
        }
    }
    view
}

/// The intrinsics of the generated camera.
pub fn intrinsics(cfg: &SyntheticConfig) -> Intrinsics {
    let fx = 0.5 * f64::from(cfg.width) / (0.5 * cfg.fov_x_deg.to_radians()).tan();
    Intrinsics {
        width: cfg.width,
        height: cfg.height,
        fx,
        fy: fx,
        cx: f64::from(cfg.width) / 2.0,
        cy: f64::from(cfg.height) / 2.0,
        distortion: None,
    }
}

/// Pose of frame i: driving down -z at 1.5 m height, with a slight sway and yaw.
pub fn pose(cfg: &SyntheticConfig, i: u32) -> Pose {
    let t = f64::from(i);
    let yaw = 0.03 * (0.9 * t + cfg.seed as f64).sin();
    let (c, s) = (yaw.cos(), yaw.sin());
    let x = 0.35 * (0.55 * t + 0.3 * cfg.seed as f64).sin();
    let y = 1.5 + 0.05 * (1.3 * t).sin();
    let z = -t * cfg.spacing;
    // Rotation about +y by yaw (camera still looks roughly down -z).
    [[c, 0.0, s, x], [0.0, 1.0, 0.0, y], [-s, 0.0, c, z], [0.0, 0.0, 0.0, 1.0]]
}

/// Renders every frame into an in-memory scene (no files).
pub fn generate(cfg: &SyntheticConfig) -> Scene {
    let intr = intrinsics(cfg);
    let frames = (0..cfg.frames)
        .map(|i| {
            let p = pose(cfg, i);
            let v = render_view(cfg, &intr, &p);
            let split =
                if cfg.test_every > 0 && i % cfg.test_every == cfg.test_every - 1 { Split::Test } else { Split::Train };
            Frame {
                stem: format!("frame_{i:04}"),
                image: v.foggy,
                intrinsics: intr,
                pose: p,
                depth: Some(v.depth),
                clear: Some(v.clear),
                split,
            }
        })
        .collect();
    Scene {
        root: std::path::PathBuf::new(),
        frames,
        fog_truth: fog_truth(cfg),
        depth_unit_scale: 0.001,
        warnings: Vec::new(),
        inputs: Vec::new(),
    }
}

/// What a depth sensor gives of a generated street.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DepthCondition {
    /// Exact z-depth to 65.535 m (a LiDAR's range and the 16-bit millimetre PNG's), none for
    /// the sky or beyond.
    Exact,
    /// Stereo-like: noise growing as z^2 (1% of z at 10 m), nothing beyond 40 m, and 10% of the
    /// pixels missing at random (matching failures).
    Stereo,
    /// No depth at all (cameras only).
    None,
}

impl DepthCondition {
    /// Every condition, for tables.
    pub const ALL: [DepthCondition; 3] = [DepthCondition::Exact, DepthCondition::Stereo, DepthCondition::None];

    /// Its name in tables and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            DepthCondition::Exact => "exact",
            DepthCondition::Stereo => "stereo",
            DepthCondition::None => "none",
        }
    }

    /// Replaces the exact depth of `scene`'s frames by what this sensor would give.
    pub fn apply(self, scene: &mut Scene, seed: u64) {
        let mut rng = crate::rng::Lcg(seed ^ 0xde97);
        for f in &mut scene.frames {
            match self {
                DepthCondition::None => f.depth = None,
                DepthCondition::Exact => {
                    if let Some(d) = &mut f.depth {
                        d.iter_mut().filter(|z| **z > 65.535).for_each(|z| *z = 0.0);
                    }
                }
                DepthCondition::Stereo => {
                    if let Some(d) = &mut f.depth {
                        for z in d.iter_mut() {
                            let keep = *z > 0.0 && *z <= 40.0 && rng.next_signed() > -0.8;
                            let noise = 0.001 * f64::from(*z).powi(2) * 1.732 * rng.next_signed();
                            *z = if keep { (f64::from(*z) + noise).max(0.01) as f32 } else { 0.0 };
                        }
                    }
                }
            }
        }
    }
}

/// What a camera adds to the rendered frames: noise of standard deviation `std` on the encoded
/// values (uniform, so bounded), then 8-bit quantisation, as a PNG stores them.
pub fn add_sensor_noise(scene: &mut Scene, std: f64, seed: u64) {
    let mut rng = crate::rng::Lcg(seed ^ 0x5e45);
    for f in &mut scene.frames {
        for v in &mut f.image.data {
            let noisy = f64::from(*v) + std * 3f64.sqrt() * rng.next_signed();
            *v = ((noisy.clamp(0.0, 1.0) * 255.0).round() / 255.0) as f32;
        }
    }
}

/// The ground truth the generator used, as written to transforms.json.
pub fn fog_truth(cfg: &SyntheticConfig) -> Option<FogTruth> {
    match cfg.fog {
        FogModel::None => {
            Some(FogTruth { sigma_p: 0.0, airlight: cfg.airlight_srgb, kind: Some("none".into()), height_scale: None })
        }
        FogModel::Homogeneous { sigma_p } => Some(FogTruth {
            sigma_p,
            airlight: cfg.airlight_srgb,
            kind: Some("homogeneous".into()),
            height_scale: None,
        }),
        FogModel::Height { sigma_p, height_scale } => Some(FogTruth {
            sigma_p,
            airlight: cfg.airlight_srgb,
            kind: Some("height".into()),
            height_scale: Some(height_scale),
        }),
    }
}

/// Generates the scene and writes it to `dir` (images/, clear/, depth/ as 16-bit millimetres,
/// transforms.json), returning it as loaded back from disk.
#[cfg(feature = "io")]
pub fn write(cfg: &SyntheticConfig, dir: &std::path::Path) -> crate::Result<Scene> {
    use super::image_io::{save_gray16, save_rgb8};
    let scene = generate(cfg);
    for sub in ["images", "clear", "depth"] {
        std::fs::create_dir_all(dir.join(sub)).map_err(|e| crate::Error::Data {
            file: dir.join(sub).display().to_string(),
            field: "(output)".into(),
            msg: e.to_string(),
        })?;
    }
    let mut frames_json = Vec::new();
    for f in &scene.frames {
        save_rgb8(&dir.join(format!("images/{}.png", f.stem)), &f.image)?;
        if let Some(c) = &f.clear {
            save_rgb8(&dir.join(format!("clear/{}.png", f.stem)), c)?;
        }
        if let Some(d) = &f.depth {
            // Millimetres; beyond 65.535 m (and the sky) there is no measurement, as with LiDAR.
            let mm: Vec<u16> =
                d.iter().map(|&z| if z > 0.0 && z < 65.535 { (z * 1000.0).round() as u16 } else { 0 }).collect();
            save_gray16(&dir.join(format!("depth/{}.png", f.stem)), cfg.width, cfg.height, &mm)?;
        }
        frames_json.push(serde_json::json!({
            "file_path": format!("images/{}.png", f.stem),
            "clear_file_path": format!("clear/{}.png", f.stem),
            "depth_file_path": format!("depth/{}.png", f.stem),
            "split": f.split,
            "transform_matrix": f.pose,
        }));
    }
    let intr = intrinsics(cfg);
    let json = serde_json::json!({
        "fl_x": intr.fx, "fl_y": intr.fy, "cx": intr.cx, "cy": intr.cy, "w": intr.width, "h": intr.height,
        "depth_unit_scale_factor": 0.001,
        "fog_ground_truth": scene.fog_truth,
        "scatternerf_synthetic": cfg,
        "frames": frames_json,
    });
    let path = dir.join("transforms.json");
    let text = serde_json::to_string_pretty(&json).map_err(|e| crate::Error::Config(e.to_string()))?;
    std::fs::write(&path, text).map_err(|e| crate::Error::Data {
        file: path.display().to_string(),
        field: "(output)".into(),
        msg: e.to_string(),
    })?;
    super::transforms::load(dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn height_fog_optical_depth_matches_numerical_integration() {
        let fog = FogModel::Height { sigma_p: 0.1, height_scale: 5.0 };
        let (o, d) = ([0.0, 1.5, 0.0], [0.0, 0.28, -0.96]);
        let n = 200_000;
        let dist = 40.0;
        let numeric: f64 = (0..n)
            .map(|k| {
                let t = (k as f64 + 0.5) * dist / n as f64;
                0.1 * (-(o[1] + t * d[1]) / 5.0f64).exp() * dist / n as f64
            })
            .sum();
        assert!((optical_depth(&fog, o, d, dist) - numeric).abs() < 1e-8);
        // Looking up, the sky is reached through a finite amount of fog.
        assert!(optical_depth(&fog, o, d, f64::INFINITY).is_finite());
        assert_eq!(optical_depth(&FogModel::Homogeneous { sigma_p: 0.1 }, o, d, f64::INFINITY), f64::INFINITY);
    }

    #[test]
    fn foggy_pixels_are_the_koschmieder_composite_of_clear_and_airlight() {
        let cfg = SyntheticConfig { width: 48, height: 32, frames: 2, ..Default::default() };
        let intr = intrinsics(&cfg);
        let v = render_view(&cfg, &intr, &pose(&cfg, 0));
        let a = cfg.airlight_srgb.map(srgb_to_linear);
        let mut hits = 0;
        for i in 0..v.depth.len() {
            let t = f64::from(v.transmission[i]);
            for (c, ac) in a.iter().enumerate() {
                let clear = srgb_to_linear(f64::from(v.clear.data[i * 3 + c]));
                let want = linear_to_srgb(t * clear + (1.0 - t) * ac);
                assert!((f64::from(v.foggy.data[i * 3 + c]) - want).abs() < 1e-5);
            }
            if v.depth[i] > 0.0 {
                hits += 1;
                assert!(t < 1.0 && t > 0.0);
            } else {
                assert_eq!(t, 0.0, "sky in homogeneous fog is pure airlight");
            }
        }
        assert!(hits > v.depth.len() / 2, "most rays should hit geometry");
    }
}
