//! Pinhole cameras with optional OPENCV distortion (k1, k2, p1, p2), camera-to-world poses in
//! the OpenGL/Blender convention (camera looks down -z, +y up, +x right), and rays through
//! pixels. Pixel (u, v) has its centre at (u + 0.5, v + 0.5); v grows downwards.

use serde::{Deserialize, Serialize};

/// OPENCV (Brown-Conrady) distortion of normalised coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Distortion {
    /// Radial r^2.
    pub k1: f64,
    /// Radial r^4.
    pub k2: f64,
    /// Tangential.
    pub p1: f64,
    /// Tangential.
    pub p2: f64,
}

impl Distortion {
    /// Undistorted normalised (x, y) -> distorted.
    pub fn apply(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
        (
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// Distorted normalised (xd, yd) -> undistorted, by Newton's method on `apply` (converges
    /// in a few iterations for the mild distortion of automotive lenses; 20 at most).
    pub fn remove(&self, xd: f64, yd: f64) -> (f64, f64) {
        let (mut x, mut y) = (xd, yd);
        for _ in 0..20 {
            let (fx, fy) = self.apply(x, y);
            let (ex, ey) = (fx - xd, fy - yd);
            if ex.abs() < 1e-14 && ey.abs() < 1e-14 {
                break;
            }
            let h = 1e-7;
            let (ax, ay) = self.apply(x + h, y);
            let (bx, by) = self.apply(x, y + h);
            let (j00, j10, j01, j11) = ((ax - fx) / h, (ay - fy) / h, (bx - fx) / h, (by - fy) / h);
            let det = j00 * j11 - j01 * j10;
            if det.abs() < 1e-12 {
                break;
            }
            x -= (j11 * ex - j01 * ey) / det;
            y -= (-j10 * ex + j00 * ey) / det;
        }
        (x, y)
    }

    /// Whether every coefficient is zero.
    pub fn is_identity(&self) -> bool {
        self.k1 == 0.0 && self.k2 == 0.0 && self.p1 == 0.0 && self.p2 == 0.0
    }
}

/// Pinhole intrinsics in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Focal length x.
    pub fx: f64,
    /// Focal length y.
    pub fy: f64,
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
    /// OPENCV distortion, if any.
    pub distortion: Option<Distortion>,
}

impl Intrinsics {
    /// The camera of an image shrunk by an integer `factor` ([`crate::data::scene::downscale_rgb`]:
    /// floor(width / factor) x floor(height / factor), at least 1 x 1): focal lengths and
    /// principal point divided by it, so that a shrunk pixel's centre sees what the centre of
    /// the block it averages saw. The distortion (in normalised coordinates) is unchanged.
    pub fn downscaled(&self, factor: u32) -> Intrinsics {
        let factor = factor.max(1);
        let k = f64::from(factor);
        Intrinsics {
            width: (self.width / factor).max(1),
            height: (self.height / factor).max(1),
            fx: self.fx / k,
            fy: self.fy / k,
            cx: self.cx / k,
            cy: self.cy / k,
            distortion: self.distortion,
        }
    }
}

/// A camera-to-world rigid transform, row-major 4x4.
pub type Pose = [[f64; 4]; 4];

/// The widest or tallest image a camera may have (pixels).
pub const MAX_SIDE: u32 = 16384;

/// The most pixels one camera may have (64 Mi: 8K video is 33 M).
pub const MAX_CAMERA_PIXELS: u64 = 1 << 26;

/// The largest camera translation accepted, in scene units (10 km in millimetres): beyond it
/// f32 positions on the GPU lose the scene's detail.
pub const MAX_TRANSLATION: f64 = 1e7;

/// The largest focal length accepted, in multiples of the image's larger side (a field of view
/// of about 0.06 degrees).
pub const MAX_FOCAL_PER_SIDE: f64 = 1e3;

/// The largest |k1|, |k2|, |p1|, |p2| accepted.
pub const MAX_DISTORTION: f64 = 10.0;

/// Why an image size is not usable, if it is not: each side in 1..=[`MAX_SIDE`], at most
/// [`MAX_CAMERA_PIXELS`] pixels.
pub fn check_size(width: u64, height: u64) -> Result<(), String> {
    if width == 0 || height == 0 || width > u64::from(MAX_SIDE) || height > u64::from(MAX_SIDE) {
        return Err(format!("size {width}x{height}: each side must be in 1..={MAX_SIDE}"));
    }
    if width * height > MAX_CAMERA_PIXELS {
        return Err(format!("size {width}x{height} has more than the {MAX_CAMERA_PIXELS} pixels allowed"));
    }
    Ok(())
}

/// Why intrinsics are not a usable camera, if they are not: the size ([`check_size`]), focal
/// lengths finite and within a factor [`MAX_FOCAL_PER_SIDE`] of the larger side, the
/// principal point finite and within one image size of the image, distortion finite and
/// bounded by [`MAX_DISTORTION`]. The message names the key.
pub fn check_intrinsics(c: &Intrinsics) -> Result<(), IntrinsicsError> {
    let bad = |key: &'static str, msg: String| Err(IntrinsicsError { key, msg });
    if let Err(m) = check_size(u64::from(c.width), u64::from(c.height)) {
        return bad("w", m);
    }
    let side = f64::from(c.width.max(c.height));
    for (name, v) in [("fl_x", c.fx), ("fl_y", c.fy)] {
        if !(v.is_finite() && v >= side / MAX_FOCAL_PER_SIDE && v <= MAX_FOCAL_PER_SIDE * side) {
            return bad(
                name,
                format!(
                    "{name} {v} must be finite and within 1/{MAX_FOCAL_PER_SIDE} .. {MAX_FOCAL_PER_SIDE} x the larger side ({side} pixels)"
                ),
            );
        }
    }
    for (name, v, n) in [("cx", c.cx, f64::from(c.width)), ("cy", c.cy, f64::from(c.height))] {
        if !(v.is_finite() && v >= -n && v <= 2.0 * n) {
            return bad(name, format!("{name} {v} must be finite and within one image size of the image"));
        }
    }
    if let Some(d) = &c.distortion {
        for (name, v) in [("k1", d.k1), ("k2", d.k2), ("p1", d.p1), ("p2", d.p2)] {
            if !(v.is_finite() && v.abs() <= MAX_DISTORTION) {
                return bad(name, format!("{name} {v} must be finite with |{name}| <= {MAX_DISTORTION}"));
            }
        }
    }
    Ok(())
}

/// What [`check_intrinsics`] found wrong: the transforms.json key it is about (`w` for the
/// size) and the message.
#[derive(Debug, Clone, PartialEq)]
pub struct IntrinsicsError {
    /// The key: `w`, `fl_x`, `fl_y`, `cx`, `cy`, `k1`, `k2`, `p1` or `p2`.
    pub key: &'static str,
    /// What is wrong, naming the value.
    pub msg: String,
}

impl std::fmt::Display for IntrinsicsError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.msg)
    }
}

/// Why a pose is not a rigid camera-to-world transform, if it is not (including a
/// translation beyond [`MAX_TRANSLATION`]).
pub fn check_pose(m: &Pose) -> Result<(), String> {
    if m.iter().flatten().any(|v| !v.is_finite()) {
        return Err("contains a non-finite value".into());
    }
    if let Some(t) = (0..3).map(|r| m[r][3]).find(|t| t.abs() > MAX_TRANSLATION) {
        return Err(format!("translation {t} is beyond the {MAX_TRANSLATION:e} scene units allowed"));
    }
    if m[3] != [0.0, 0.0, 0.0, 1.0] {
        return Err(format!("last row is {:?}, expected [0, 0, 0, 1]", m[3]));
    }
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| m[k][i] * m[k][j]).sum();
            let want = if i == j { 1.0 } else { 0.0 };
            if (dot - want).abs() > 1e-3 {
                return Err(format!(
                    "rotation is not orthonormal (column {i} . column {j} = {dot:.4}); scale or shear is not allowed"
                ));
            }
        }
    }
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    if det < 0.0 {
        return Err("rotation is a reflection (determinant -1)".into());
    }
    Ok(())
}

/// A ray: origin, unit direction, and the factor that turns camera z-depth into distance
/// along the ray (`distance = z * z_to_distance`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    /// Camera centre in world units.
    pub origin: [f64; 3],
    /// Unit direction in world space.
    pub dir: [f64; 3],
    /// `|d_cam|` for `d_cam = (x, -y, -1)`: z-depth to ray length.
    pub z_to_distance: f64,
}

/// The ray through pixel coordinates (u, v) (continuous; use +0.5 for pixel centres).
pub fn ray(intr: &Intrinsics, pose: &Pose, u: f64, v: f64) -> Ray {
    let (xd, yd) = ((u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy);
    let (x, y) = match &intr.distortion {
        Some(d) if !d.is_identity() => d.remove(xd, yd),
        _ => (xd, yd),
    };
    let cam = [x, -y, -1.0];
    let norm = (x * x + y * y + 1.0).sqrt();
    let mut dir = [0.0; 3];
    for (r, d) in dir.iter_mut().enumerate() {
        *d = (pose[r][0] * cam[0] + pose[r][1] * cam[1] + pose[r][2] * cam[2]) / norm;
    }
    Ray { origin: [pose[0][3], pose[1][3], pose[2][3]], dir, z_to_distance: norm }
}

/// Where world point `p` appears in a camera: continuous pixel coordinates (u, v) (pixel
/// centres at +0.5, distortion applied) and its z-depth, or None behind the camera or outside
/// the image. The inverse of [`ray`].
pub fn project(intr: &Intrinsics, pose: &Pose, p: [f64; 3]) -> Option<(f64, f64, f64)> {
    // World to camera: R^T (p - o); the camera looks down -z.
    let q = [0, 1, 2].map(|k| p[k] - pose[k][3]);
    let cam = [0, 1, 2].map(|c| (0..3).map(|k| pose[k][c] * q[k]).sum::<f64>());
    let z = -cam[2];
    if z <= 1e-9 {
        return None;
    }
    let (xn, yn) = (cam[0] / z, -cam[1] / z);
    let (xd, yd) = intr.distortion.map(|d| d.apply(xn, yn)).unwrap_or((xn, yn));
    let (u, v) = (intr.fx * xd + intr.cx, intr.fy * yd + intr.cy);
    let inside = u >= 0.0 && v >= 0.0 && u < f64::from(intr.width) && v < f64::from(intr.height);
    inside.then_some((u, v, z))
}

#[cfg(test)]
mod tests {
    use super::*;

    const IDENTITY: Pose = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];

    #[test]
    fn centre_pixel_looks_down_minus_z_and_corners_follow_the_convention() {
        let intr = Intrinsics { width: 100, height: 50, fx: 50.0, fy: 50.0, cx: 50.0, cy: 25.0, distortion: None };
        let r = ray(&intr, &IDENTITY, 50.0, 25.0);
        assert_eq!(r.dir, [0.0, 0.0, -1.0]);
        let top_right = ray(&intr, &IDENTITY, 100.0, 0.0);
        assert!(top_right.dir[0] > 0.0 && top_right.dir[1] > 0.0 && top_right.dir[2] < 0.0);
        assert!((top_right.z_to_distance - (1.0f64 + 0.25 + 1.0).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn project_inverts_ray() {
        let intr = Intrinsics {
            width: 64,
            height: 40,
            fx: 50.0,
            fy: 52.0,
            cx: 31.0,
            cy: 21.0,
            distortion: Some(Distortion { k1: 0.05, k2: -0.02, p1: 0.001, p2: -0.002 }),
        };
        let (c, s) = (0.3f64.cos(), 0.3f64.sin());
        let pose = [[c, 0.0, s, 1.0], [0.0, 1.0, 0.0, 2.0], [-s, 0.0, c, -3.0], [0.0, 0.0, 0.0, 1.0]];
        for (u, v) in [(0.5, 0.5), (31.0, 21.0), (63.2, 39.9), (10.3, 30.7)] {
            let r = ray(&intr, &pose, u, v);
            let p = [0, 1, 2].map(|k| r.origin[k] + 7.0 * r.dir[k]);
            let (pu, pv, z) = project(&intr, &pose, p).unwrap();
            assert!((pu - u).abs() < 1e-6 && (pv - v).abs() < 1e-6, "({u}, {v}) -> ({pu}, {pv})");
            assert!((z * r.z_to_distance - 7.0).abs() < 1e-9);
        }
        let behind = [0, 1, 2].map(|k| pose[k][3] + pose[k][2]);
        assert!(project(&intr, &pose, behind).is_none());
    }

    #[test]
    fn distortion_round_trips() {
        let d = Distortion { k1: 0.057, k2: -0.080, p1: -0.00098, p2: 0.00016 };
        for &(x, y) in &[(0.0, 0.0), (0.3, -0.2), (-0.5, 0.4), (0.6, 0.6)] {
            let (xd, yd) = d.apply(x, y);
            let (xu, yu) = d.remove(xd, yd);
            assert!((xu - x).abs() < 1e-9 && (yu - y).abs() < 1e-9, "({x},{y}) -> ({xu},{yu})");
        }
    }

    #[test]
    fn rejects_non_rigid_and_non_finite_poses() {
        assert!(check_pose(&IDENTITY).is_ok());
        let mut scaled = IDENTITY;
        scaled[0][0] = 2.0;
        assert!(check_pose(&scaled).unwrap_err().contains("orthonormal"));
        let mut nan = IDENTITY;
        nan[1][3] = f64::NAN;
        assert!(check_pose(&nan).unwrap_err().contains("non-finite"));
        let mut mirror = IDENTITY;
        mirror[2][2] = -1.0;
        assert!(check_pose(&mirror).unwrap_err().contains("reflection"));
        let mut row = IDENTITY;
        row[3][0] = 1.0;
        assert!(check_pose(&row).unwrap_err().contains("last row"));
        let mut far = IDENTITY;
        far[0][3] = 1e30;
        assert!(check_pose(&far).unwrap_err().contains("translation"));
    }

    #[test]
    fn rejects_unusable_intrinsics_naming_the_key() {
        let ok = Intrinsics { width: 100, height: 50, fx: 50.0, fy: 50.0, cx: 50.0, cy: 25.0, distortion: None };
        assert!(check_intrinsics(&ok).is_ok());
        let cases: [(Intrinsics, &str); 8] = [
            (Intrinsics { fx: 1e308, ..ok }, "fl_x"),
            (Intrinsics { fx: 0.0, ..ok }, "fl_x"),
            (Intrinsics { fy: -3.0, ..ok }, "fl_y"),
            (Intrinsics { fy: f64::NAN, ..ok }, "fl_y"),
            (Intrinsics { cx: f64::INFINITY, ..ok }, "cx"),
            (Intrinsics { width: 100_000, height: 100_000, ..ok }, "size"),
            (Intrinsics { width: 0, ..ok }, "size"),
            (Intrinsics { distortion: Some(Distortion { k1: 1e308, ..Default::default() }), ..ok }, "k1"),
        ];
        for (c, key) in cases {
            let e = check_intrinsics(&c).unwrap_err().to_string();
            assert!(e.contains(key), "{c:?}: {e}");
        }
        assert!(check_size(8192, 8192).is_ok() && check_size(16384, 16384).is_err());
    }
}
