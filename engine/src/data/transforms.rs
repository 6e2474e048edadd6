//! Loads scenes in the instant-ngp / nerfstudio `transforms.json` layout (see DATASET.md):
//! global or per-frame intrinsics (`fl_x`/`fl_y`/`cx`/`cy`/`w`/`h` or `camera_angle_x`),
//! OPENCV distortion, file paths with or without extension, PNG/JPEG, optional 16-bit depth
//! PNGs scaled by `depth_unit_scale_factor`, and our extensions (`clear_file_path`, `split`,
//! `fog_ground_truth`). Unknown keys are ignored, so other tools' files load as they are.
//!
//! Split when no frame names one: with 4 or more frames every 8th frame (index 7, 15, ...) is
//! held out for testing, otherwise all frames train.
//!
//! A frame whose image file does not exist is skipped with a warning naming it (as instant-ngp
//! does: published captures lose images); the scene is refused only when none remains.

use super::camera::{check_intrinsics, check_pose, Distortion, Intrinsics, Pose};
use super::files;
use super::image_io::{image_size, load_gray16, load_rgb};
use super::scene::{check_depth_unit_scale, FogTruth, Frame, Scene, Split};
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
    k3: Option<f64>,
    k4: Option<f64>,
    is_fisheye: Option<bool>,
    camera_model: Option<String>,
}

#[derive(Debug, Deserialize)]
struct FrameEntry {
    file_path: String,
    transform_matrix: Value,
    depth_file_path: Option<String>,
    clear_file_path: Option<String>,
    split: Option<Split>,
    /// nerfstudio's per-frame mask, not applied: read only to say so.
    mask_path: Option<Value>,
    #[serde(flatten)]
    camera: CameraKeys,
}

#[derive(Debug, Deserialize)]
struct TransformsFile {
    #[serde(flatten)]
    camera: CameraKeys,
    depth_unit_scale_factor: Option<f64>,
    /// Optional metadata, read leniently: a description this engine cannot use is a warning.
    fog_ground_truth: Option<Value>,
    frames: Vec<FrameEntry>,
}

/// Keys whose value must be a number (or null) wherever they appear.
pub const NUMBER_KEYS: [&str; 15] = [
    "fl_x",
    "fl_y",
    "cx",
    "cy",
    "w",
    "h",
    "camera_angle_x",
    "camera_angle_y",
    "k1",
    "k2",
    "k3",
    "k4",
    "p1",
    "p2",
    "depth_unit_scale_factor",
];

/// Keys whose value must be a string (or null) wherever they appear.
pub const STRING_KEYS: [&str; 5] = ["camera_model", "file_path", "depth_file_path", "clear_file_path", "split"];

/// Checks the JSON types of the keys this loader reads, so that a wrong type names its key
/// (serde's own message gives only a line and column).
fn check_types(v: &Value, file: &Path) -> Result<()> {
    let top = v.as_object().ok_or_else(|| err(file, "(json)", "the top level must be an object"))?;
    let check = |o: &serde_json::Map<String, Value>, at: &str| -> Result<()> {
        for (k, val) in o {
            let want_number = NUMBER_KEYS.contains(&k.as_str());
            let want_string = STRING_KEYS.contains(&k.as_str());
            if (want_number && !(val.is_number() || val.is_null()))
                || (want_string && !(val.is_string() || val.is_null()))
            {
                let kind = if want_number { "a number" } else { "a string" };
                return Err(err(file, format!("{at}{k}"), format!("expected {kind}, found {val}")));
            }
        }
        Ok(())
    };
    check(top, "")?;
    let frames = top.get("frames").ok_or_else(|| err(file, "frames", "missing"))?;
    let frames = frames.as_array().ok_or_else(|| err(file, "frames", "must be an array of frame objects"))?;
    for (i, f) in frames.iter().enumerate() {
        let o = f.as_object().ok_or_else(|| err(file, format!("frames[{i}]"), "must be an object"))?;
        check(o, &format!("frames[{i}]."))?;
        if !o.get("file_path").is_some_and(Value::is_string) {
            return Err(err(file, format!("frames[{i}].file_path"), "missing"));
        }
        if !o.contains_key("transform_matrix") {
            return Err(err(file, format!("frames[{i}].transform_matrix"), "missing"));
        }
    }
    Ok(())
}

fn err(file: &Path, field: impl Into<String>, msg: impl Into<String>) -> Error {
    Error::Data { file: file.display().to_string(), field: field.into(), msg: msg.into() }
}

/// Finds `file_path` relative to `root`, trying common extensions when it has none, and with
/// `\` read as `/` when it is not found as written (instant-ngp's colmap2nerf run on Windows
/// writes `./images\0001.jpg`, which names no file elsewhere). The error says what is there
/// instead: nothing, a directory, or a FIFO or device.
fn resolve(root: &Path, rel: &str) -> std::result::Result<PathBuf, String> {
    let p = root.join(rel);
    let Some(problem) = files::regular_file_problem(&p) else { return Ok(p) };
    let slashed = rel.replace('\\', "/");
    let written = std::iter::once(rel).chain((slashed != rel).then_some(slashed.as_str()));
    let found = written.flat_map(|r| {
        std::iter::once(root.join(r))
            .chain(["png", "jpg", "jpeg", "PNG", "JPG", "JPEG"].iter().map(move |e| root.join(format!("{r}.{e}"))))
    });
    if let Some(found) = found.skip(1).find(|p| files::regular_file_problem(p).is_none()) {
        return Ok(found);
    }
    Err(format!("{}: {problem}", p.display()))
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

/// The `camera_model` values read (any case): the perspective models of COLMAP, instant-ngp
/// and nerfstudio, all of them the OPENCV model with some of k1, k2, p1, p2 zero. Absent means
/// OPENCV.
pub const PERSPECTIVE_MODELS: [&str; 5] = ["OPENCV", "PINHOLE", "SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL"];

/// The intrinsics of frame `i` from its own keys over the global ones; errors name the key
/// where it was given (`frames[3].fl_x` or the global `fl_x`).
fn intrinsics(global: &CameraKeys, local: &CameraKeys, size: (u32, u32), file: &Path, i: usize) -> Result<Intrinsics> {
    let pick = |a: Option<f64>, b: Option<f64>| a.or(b);
    let key =
        |name: &str, here: bool| if here { format!("frames[{i}].{name}") } else { format!("{name} (frames[{i}])") };
    let (w, h) = (f64::from(size.0), f64::from(size.1));
    for (name, a, g) in [
        ("camera_angle_x", local.camera_angle_x, global.camera_angle_x),
        ("camera_angle_y", local.camera_angle_y, global.camera_angle_y),
    ] {
        if let Some(v) = a.or(g) {
            if !(v > 0.0 && v < std::f64::consts::PI) {
                return Err(err(file, key(name, a.is_some()), format!("{v} must lie in (0, pi) radians")));
            }
        }
    }
    let angle_x = pick(local.camera_angle_x, global.camera_angle_x);
    let angle_y = pick(local.camera_angle_y, global.camera_angle_y);
    let fx = pick(local.fl_x, global.fl_x).or(angle_x.map(|a| 0.5 * w / (0.5 * a).tan()));
    let fy = pick(local.fl_y, global.fl_y).or(angle_y.map(|a| 0.5 * h / (0.5 * a).tan())).or(fx);
    let (Some(fx), Some(fy)) = (fx, fy) else {
        return Err(err(file, key("fl_x", false), "no focal length: give fl_x (and fl_y) or camera_angle_x"));
    };
    let model = local.camera_model.as_deref().or(global.camera_model.as_deref()).unwrap_or("OPENCV");
    // Any other model (a fisheye, an equirectangular 360-degree camera) would be read as a
    // pinhole: every ray wrong, with nothing to say so.
    if !PERSPECTIVE_MODELS.iter().any(|m| m.eq_ignore_ascii_case(model)) {
        return Err(err(
            file,
            key("camera_model", local.camera_model.is_some()),
            format!("{model} cameras are not supported (perspective only: {})", PERSPECTIVE_MODELS.join(", ")),
        ));
    }
    // Written as zero by instant-ngp and nerfstudio for pinhole/OPENCV cameras; anything else is
    // a lens this camera model cannot represent, and ignoring it would bend every ray.
    for (name, a, g) in [("k3", local.k3, global.k3), ("k4", local.k4, global.k4)] {
        if let Some(v) = a.or(g).filter(|v| *v != 0.0) {
            return Err(err(
                file,
                key(name, a.is_some()),
                format!("{v}: radial terms beyond k2 are not supported (OPENCV: k1, k2, p1, p2)"),
            ));
        }
    }
    if local.is_fisheye.or(global.is_fisheye) == Some(true) {
        return Err(err(file, key("is_fisheye", local.is_fisheye.is_some()), "fisheye cameras are not supported"));
    }
    let d = Distortion {
        k1: pick(local.k1, global.k1).unwrap_or(0.0),
        k2: pick(local.k2, global.k2).unwrap_or(0.0),
        p1: pick(local.p1, global.p1).unwrap_or(0.0),
        p2: pick(local.p2, global.p2).unwrap_or(0.0),
    };
    let c = Intrinsics {
        width: size.0,
        height: size.1,
        fx,
        fy,
        cx: pick(local.cx, global.cx).unwrap_or(w / 2.0),
        cy: pick(local.cy, global.cy).unwrap_or(h / 2.0),
        distortion: (!d.is_identity()).then_some(d),
    };
    check_intrinsics(&c).map_err(|e| {
        let here = match e.key {
            "fl_x" => local.fl_x.is_some() || local.camera_angle_x.is_some(),
            "fl_y" => local.fl_y.is_some() || local.camera_angle_y.is_some(),
            "cx" => local.cx.is_some(),
            "cy" => local.cy.is_some(),
            "k1" => local.k1.is_some(),
            "k2" => local.k2.is_some(),
            "p1" => local.p1.is_some(),
            "p2" => local.p2.is_some(),
            _ => local.w.is_some() || local.h.is_some(),
        };
        err(file, key(e.key, here), e.msg)
    })?;
    Ok(c)
}

/// The most frames a scene may list.
pub const MAX_FRAMES: usize = 100_000;

/// The most pixels all frames of a scene together may have (2^28: 130 full-HD frames).
pub const MAX_SCENE_PIXELS: u64 = 1 << 28;

/// Loads `dir/transforms.json` (or the file itself when `path` is a file).
pub fn load(path: &Path) -> Result<Scene> {
    let file = if path.is_dir() { path.join("transforms.json") } else { path.to_path_buf() };
    if path.is_dir() && !file.exists() {
        return Err(err(path, "(folder)", "has no transforms.json"));
    }
    let root = file.parent().map(Path::to_path_buf).unwrap_or_default();
    let bytes = files::read_regular(&file, files::MAX_JSON_BYTES, "(file)")?;
    // Windows tools write a byte-order mark; JSON itself has none.
    let bytes = bytes.strip_prefix(b"\xef\xbb\xbf".as_slice()).unwrap_or(&bytes);
    let text = std::str::from_utf8(bytes).map_err(|e| err(&file, "(file)", format!("not UTF-8 text: {e}")))?;
    let value: Value =
        serde_json::from_str(text).map_err(|e| err(&file, "(json)", format!("not a valid transforms.json: {e}")))?;
    check_types(&value, &file)?;
    let tf: TransformsFile =
        serde_json::from_value(value).map_err(|e| err(&file, "(json)", format!("not a valid transforms.json: {e}")))?;
    if tf.frames.is_empty() {
        return Err(err(&file, "frames", "the scene has no frames"));
    }
    if tf.frames.len() > MAX_FRAMES {
        return Err(err(&file, "frames", format!("{} frames; at most {MAX_FRAMES} are read", tf.frames.len())));
    }
    let depth_unit_scale = tf.depth_unit_scale_factor.unwrap_or(0.001);
    check_depth_unit_scale(depth_unit_scale).map_err(|m| err(&file, "depth_unit_scale_factor", m))?;
    let mut warnings = Vec::new();
    let mut inputs = vec![file.clone()];
    let fog_truth = tf.fog_ground_truth.as_ref().and_then(|v| match fog_truth(v) {
        Ok(t) => Some(t),
        Err(m) => {
            warnings.push(format!("{}: fog_ground_truth ignored: {m}", file.display()));
            None
        }
    });
    let any_split = tf.frames.iter().any(|f| f.split.is_some());
    let n = tf.frames.len();
    let mut frames = Vec::with_capacity(n);
    let mut pixels = 0u64;
    let mut skipped = Vec::new();
    for (i, fe) in tf.frames.iter().enumerate() {
        let field = |k: &str| format!("frames[{i}].{k}");
        let img_path = match resolve(&root, &fe.file_path) {
            Ok(p) => p,
            // instant-ngp skips frames whose image is missing (published captures lose some):
            // so does this loader, naming each; anything else in its place is an error.
            Err(m) if m.ends_with("not found") => {
                skipped.push(format!("{} ({})", field("file_path"), root.join(&fe.file_path).display()));
                continue;
            }
            Err(m) => return Err(err(&file, field("file_path"), format!("image {m}"))),
        };
        // The declared size is checked against w/h and the limits before anything is decoded.
        let size = image_size(&img_path, &field("file_path"))?;
        let (w, h) = (fe.camera.w.or(tf.camera.w), fe.camera.h.or(tf.camera.h));
        let off = |stated: Option<f64>, actual: u32| {
            stated.is_some_and(|v| (v - f64::from(actual)).abs().is_nan() || (v - f64::from(actual)).abs() > 0.5)
        };
        if off(w, size.0) || off(h, size.1) {
            let say = |v: Option<f64>| v.map_or("(unset)".to_string(), |v| v.to_string());
            return Err(err(
                &file,
                field("w"),
                format!("image is {}x{} but w/h say {}x{}", size.0, size.1, say(w), say(h)),
            ));
        }
        pixels += u64::from(size.0) * u64::from(size.1);
        if pixels > MAX_SCENE_PIXELS {
            return Err(err(
                &file,
                field("file_path"),
                format!("the frames up to this one exceed {MAX_SCENE_PIXELS} pixels in all"),
            ));
        }
        let intrinsics = intrinsics(&tf.camera, &fe.camera, size, &file, i)?;
        let pose = parse_pose(&fe.transform_matrix)
            .ok_or_else(|| err(&file, field("transform_matrix"), "must be a 4x4 (or 3x4) array of numbers"))?;
        check_pose(&pose).map_err(|m| err(&file, field("transform_matrix"), m))?;
        let image = load_rgb(&img_path, &field("file_path"), size)?;
        inputs.push(img_path.clone());
        let depth = match &fe.depth_file_path {
            None => None,
            Some(rel) => {
                let p = resolve(&root, rel).map_err(|m| err(&file, field("depth_file_path"), format!("depth {m}")))?;
                let (_, _, raw) = load_gray16(&p, &field("depth_file_path"), size)?;
                inputs.push(p);
                Some(raw.iter().map(|&v| (f64::from(v) * depth_unit_scale) as f32).collect())
            }
        };
        let clear = match &fe.clear_file_path {
            None => None,
            Some(rel) => {
                let p = resolve(&root, rel).map_err(|m| err(&file, field("clear_file_path"), m))?;
                let c = load_rgb(&p, &field("clear_file_path"), size)?;
                inputs.push(p);
                Some(c)
            }
        };
        let split = match fe.split {
            Some(s) => s,
            None if !any_split && n >= 4 && i % 8 == 7 => Split::Test,
            None => Split::Train,
        };
        let stem = img_path
            .file_stem()
            .map(|s| files::safe_stem(&s.to_string_lossy()))
            .unwrap_or_else(|| format!("frame{i:04}"));
        frames.push(Frame { stem, image, intrinsics, pose, depth, clear, split });
    }
    if frames.is_empty() {
        return Err(err(&file, "frames", format!("none of the {n} frames' images exists (first: {})", skipped[0])));
    }
    if !skipped.is_empty() {
        warnings.push(format!(
            "{}: {} of {n} frames skipped, their image is missing: {}",
            file.display(),
            skipped.len(),
            skipped.join(", ")
        ));
    }
    let masked = tf.frames.iter().filter(|f| f.mask_path.as_ref().is_some_and(|m| !m.is_null())).count();
    if masked > 0 {
        warnings.push(format!(
            "{}: {masked} frames give a mask_path, and masks are not applied: every pixel is fitted and dehazed, the masked ones too",
            file.display()
        ));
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
    Ok(Scene { root, frames, fog_truth, depth_unit_scale, warnings, inputs })
}

/// The ground truth this engine can evaluate against (a homogeneous or height-fog sigma_p and
/// an airlight), or why not.
fn fog_truth(v: &Value) -> std::result::Result<FogTruth, String> {
    let t: FogTruth = serde_json::from_value(v.clone()).map_err(|e| e.to_string())?;
    if !(t.sigma_p.is_finite() && t.sigma_p >= 0.0 && t.airlight.iter().all(|a| a.is_finite())) {
        return Err("sigma_p must be >= 0 and airlight finite".into());
    }
    if t.height_scale.is_some_and(|h| !(h.is_finite() && h > 0.0)) {
        return Err("height_scale must be > 0".into());
    }
    Ok(t)
}
