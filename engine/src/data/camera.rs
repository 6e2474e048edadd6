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

/// A camera-to-world rigid transform, row-major 4x4.
pub type Pose = [[f64; 4]; 4];

/// Why a pose is not a rigid camera-to-world transform, if it is not.
pub fn check_pose(m: &Pose) -> Result<(), String> {
    if m.iter().flatten().any(|v| !v.is_finite()) {
        return Err("contains a non-finite value".into());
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
    }
}
