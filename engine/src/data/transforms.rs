//! Loads scenes in the instant-ngp / nerfstudio `transforms.json` layout (see DATASET.md):
//! global or per-frame intrinsics (`fl_x`/`fl_y`/`cx`/`cy`/`w`/`h` or `camera_angle_x`),
//! OPENCV distortion, file paths with or without extension, PNG/JPEG, optional 16-bit depth
//! PNGs scaled by `depth_unit_scale_factor`, and our extensions (`clear_file_path`, `split`,
//! `fog_ground_truth`). Unknown keys are ignored, so other tools' files load as they are.
//!
//! Split when no frame names one: with 4 or more frames every 8th frame (index 7, 15, ...) is
//! held out for testing, otherwise all frames train.

use super::camera::{check_pose, Distortion, Intrinsics, Pose};
use super::image::RgbImage;
use super::image_io::{load_gray16, load_rgb};
use super::scene::{FogTruth, Frame, Scene, Split};
use crate::error::{Error, Result};
use serde::Deserialize;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// Keys that may appear globally and per frame.
#[derive(Debug, Clone, Default, Deserialize)]
struct CameraKeys {
    fl_x: Option<f64>,
    fl_y: Option<f64>,
    cx: Option<f64>,
    cy: Option<f64>,
    w: Option<f64>,
    h: Option<f64>,
    camera_angle_x: Option<f64>,
    camera_angle_y: Option<f64>,
    k1: Option<f64>,
    k2: Option<f64>,
    p1: Option<f64>,
    p2: Option<f64>,
    camera_model: Option<String>,
}

#[derive(Debug, Deserialize)]
struct FrameEntry {
    file_path: String,
    transform_matrix: Value,
    depth_file_path: Option<String>,
    clear_file_path: Option<String>,
    split: Option<Split>,
    #[serde(flatten)]
    camera: CameraKeys,
}

#[derive(Debug, Deserialize)]
struct TransformsFile {
    #[serde(flatten)]
    camera: CameraKeys,
    depth_unit_scale_factor: Option<f64>,
    fog_ground_truth: Option<FogTruth>,
    frames: Vec<FrameEntry>,
}

fn err(file: &Path, field: impl Into<String>, msg: impl Into<String>) -> Error {
    Error::Data { file: file.display().to_string(), field: field.into(), msg: msg.into() }
}

/// Finds `file_path` relative to `root`, trying common extensions when it has none.
fn resolve(root: &Path, rel: &str) -> Option<PathBuf> {
    let p = root.join(rel);
    if p.is_file() {
        return Some(p);
    }
    ["png", "jpg", "jpeg", "PNG", "JPG", "JPEG"].iter().map(|e| root.join(format!("{rel}.{e}"))).find(|p| p.is_file())
}

fn parse_pose(v: &Value) -> Option<Pose> {
    let rows = v.as_array()?;
    if rows.len() != 4 && rows.len() != 3 {
        return None;
    }
    let mut m = [[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]];
    for (i, row) in rows.iter().enumerate() {
        let r = row.as_array()?;
        if r.len() != 4 {
            return None;
        }
        for (j, x) in r.iter().enumerate() {
            // JSON has no NaN; instant-ngp writes "NaN"/"Infinity" as strings in rare cases.
            m[i][j] = match x {
                Value::Number(n) => n.as_f64()?,
                Value::String(s) => s.parse::<f64>().ok()?,
                _ => return None,
            };
        }
    }
    Some(m)
}

fn intrinsics(
    global: &CameraKeys,
    local: &CameraKeys,
    image: &RgbImage,
    file: &Path,
    field: &str,
) -> Result<Intrinsics> {
    let pick = |a: Option<f64>, b: Option<f64>| a.or(b);
    let w = pick(local.w, global.w).unwrap_or(f64::from(image.width));
    let h = pick(local.h, global.h).unwrap_or(f64::from(image.height));
    if (w - f64::from(image.width)).abs() > 0.5 || (h - f64::from(image.height)).abs() > 0.5 {
        return Err(err(file, field, format!("image is {}x{} but w/h say {w}x{h}", image.width, image.height)));
    }
    let angle_x = pick(local.camera_angle_x, global.camera_angle_x);
    let angle_y = pick(local.camera_angle_y, global.camera_angle_y);
    let fx = pick(local.fl_x, global.fl_x).or(angle_x.map(|a| 0.5 * w / (0.5 * a).tan()));
    let fy = pick(local.fl_y, global.fl_y).or(angle_y.map(|a| 0.5 * h / (0.5 * a).tan())).or(fx);
    let (Some(fx), Some(fy)) = (fx, fy) else {
        return Err(err(file, "fl_x", "no focal length: give fl_x (and fl_y) or camera_angle_x"));
    };
    let cx = pick(local.cx, global.cx).unwrap_or(w / 2.0);
    let cy = pick(local.cy, global.cy).unwrap_or(h / 2.0);
    for (name, v) in [("fl_x", fx), ("fl_y", fy), ("cx", cx), ("cy", cy)] {
        if !v.is_finite() || (name.starts_with("fl") && v <= 0.0) {
            return Err(err(file, name, format!("{v} is not a valid value")));
        }
    }
    let model = local.camera_model.as_deref().or(global.camera_model.as_deref()).unwrap_or("OPENCV");
    let d = Distortion {
        k1: pick(local.k1, global.k1).unwrap_or(0.0),
        k2: pick(local.k2, global.k2).unwrap_or(0.0),
        p1: pick(local.p1, global.p1).unwrap_or(0.0),
        p2: pick(local.p2, global.p2).unwrap_or(0.0),
    };
    if !d.is_identity() && model != "OPENCV" && model != "PINHOLE" {
        return Err(err(file, "camera_model", format!("{model} is not supported (OPENCV and PINHOLE are)")));
    }
    Ok(Intrinsics {
        width: image.width,
        height: image.height,
        fx,
        fy,
        cx,
        cy,
        distortion: (!d.is_identity()).then_some(d),
    })
}

/// Loads `dir/transforms.json` (or the file itself when `path` is a file).
pub fn load(path: &Path) -> Result<Scene> {
    let file = if path.is_dir() { path.join("transforms.json") } else { path.to_path_buf() };
    let root = file.parent().map(Path::to_path_buf).unwrap_or_default();
    let text = std::fs::read_to_string(&file).map_err(|e| err(&file, "(file)", format!("cannot read: {e}")))?;
    let tf: TransformsFile =
        serde_json::from_str(&text).map_err(|e| err(&file, "(json)", format!("not a valid transforms.json: {e}")))?;
    if tf.frames.is_empty() {
        return Err(err(&file, "frames", "the scene has no frames"));
    }
    let depth_unit_scale = tf.depth_unit_scale_factor.unwrap_or(0.001);
    if !(depth_unit_scale.is_finite() && depth_unit_scale > 0.0) {
        return Err(err(&file, "depth_unit_scale_factor", format!("{depth_unit_scale} must be > 0")));
    }
    let any_split = tf.frames.iter().any(|f| f.split.is_some());
    let n = tf.frames.len();
    let mut frames = Vec::with_capacity(n);
    for (i, fe) in tf.frames.iter().enumerate() {
        let field = |k: &str| format!("frames[{i}].{k}");
        let img_path = resolve(&root, &fe.file_path).ok_or_else(|| {
            err(&file, field("file_path"), format!("image {} not found", root.join(&fe.file_path).display()))
        })?;
        let image = load_rgb(&img_path, &field("file_path"))?;
        let pose = parse_pose(&fe.transform_matrix)
            .ok_or_else(|| err(&file, field("transform_matrix"), "must be a 4x4 (or 3x4) array of numbers"))?;
        check_pose(&pose).map_err(|m| err(&file, field("transform_matrix"), m))?;
        let intrinsics = intrinsics(&tf.camera, &fe.camera, &image, &file, &field("w"))?;
        let depth = match &fe.depth_file_path {
            None => None,
            Some(rel) => {
                let p = resolve(&root, rel).ok_or_else(|| {
                    err(&file, field("depth_file_path"), format!("depth {} not found", root.join(rel).display()))
                })?;
                let (w, h, raw) = load_gray16(&p, &field("depth_file_path"))?;
                if (w, h) != (image.width, image.height) {
                    return Err(err(
                        &p,
                        field("depth_file_path"),
                        format!("depth is {w}x{h}, image is {}x{}", image.width, image.height),
                    ));
                }
                Some(raw.iter().map(|&v| (f64::from(v) * depth_unit_scale) as f32).collect())
            }
        };
        let clear = match &fe.clear_file_path {
            None => None,
            Some(rel) => {
                let p = resolve(&root, rel).ok_or_else(|| {
                    err(&file, field("clear_file_path"), format!("{} not found", root.join(rel).display()))
                })?;
                let c = load_rgb(&p, &field("clear_file_path"))?;
                if (c.width, c.height) != (image.width, image.height) {
                    return Err(err(&p, field("clear_file_path"), "clear image size differs from the frame's"));
                }
                Some(c)
            }
        };
        let split = match fe.split {
            Some(s) => s,
            None if !any_split && n >= 4 && i % 8 == 7 => Split::Test,
            None => Split::Train,
        };
        let stem =
            img_path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| format!("frame{i:04}"));
        frames.push(Frame { stem, image, intrinsics, pose, depth, clear, split });
    }
    let mut seen = std::collections::HashSet::new();
    for f in &frames {
        if !seen.insert(f.stem.clone()) {
            return Err(err(
                &file,
                "frames",
                format!("two frames share the file stem {:?}; outputs would overwrite each other", f.stem),
            ));
        }
    }
    if let Some(t) = &tf.fog_ground_truth {
        if !t.sigma_p.is_finite() || t.sigma_p < 0.0 || t.airlight.iter().any(|a| !a.is_finite()) {
            return Err(err(&file, "fog_ground_truth", "sigma_p must be >= 0 and airlight finite"));
        }
    }
    Ok(Scene { root, frames, fog_truth: tf.fog_ground_truth, depth_unit_scale })
}
