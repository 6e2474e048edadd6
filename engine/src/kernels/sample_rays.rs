//! `sample_rays.comp`: training rays from random pixels of the training frames (or every
//! pixel of one camera when rendering), their metric sample segments and contracted positions.

use crate::data::camera::{Intrinsics, Pose};
use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};

/// Workgroup size.
pub const WG: u32 = 64;
/// Words per camera.
pub const CAM: usize = 24;
/// Mode: random training pixels.
pub const MODE_TRAIN: i32 = 0;
/// Mode: every pixel of one camera.
pub const MODE_RENDER: i32 = 1;

/// The kernel.
pub static DECL: KernelDecl = KernelDecl {
    name: "sample_rays",
    spirv: super::spv!("sample_rays"),
    bindings: &[
        BindingDecl { name: "cameras", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "pixels", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "depth", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "train_frames", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "optim_state", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "samples", kind: BindingKind::Storage, access: Access::Write },
        BindingDecl { name: "rays", kind: BindingKind::Storage, access: Access::Write },
        BindingDecl { name: "positions", kind: BindingKind::Storage, access: Access::Write },
        BindingDecl { name: "dirs", kind: BindingKind::Storage, access: Access::Write },
        BindingDecl { name: "render_params", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "occupancy", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "scene_constants", kind: BindingKind::Storage, access: Access::Read },
    ],
    push_size: 8,
    spec_count: 6,
};

/// Candidate segments per ray of cleared sampling (reference::sampling), per sample.
pub const CANDIDATES_PER_SAMPLE: u32 = 4;

/// Specialization constants: WG, SAMPLES, MODE, LINEAR, OCC_RES (0: uniform sampling),
/// CANDIDATES.
pub fn spec(samples: u32, mode: i32, linear: bool, occupancy_res: u32) -> [i32; 6] {
    [WG as i32, samples as i32, mode, i32::from(linear), occupancy_res as i32, (CANDIDATES_PER_SAMPLE * samples) as i32]
}

/// The camera record the kernel reads.
pub fn camera_words(intr: &Intrinsics, pose: &Pose, first_pixel: u32) -> [f32; CAM] {
    let mut w = [0.0f32; CAM];
    for r in 0..3 {
        for c in 0..4 {
            w[r * 4 + c] = pose[r][c] as f32;
        }
    }
    let d = intr.distortion.unwrap_or_default();
    let v = [intr.fx, intr.fy, intr.cx, intr.cy, d.k1, d.k2, d.p1, d.p2];
    for (i, x) in v.iter().enumerate() {
        w[12 + i] = *x as f32;
    }
    w[20] = f32::from_bits(intr.width);
    w[21] = f32::from_bits(intr.height);
    w[22] = f32::from_bits(first_pixel);
    w
}

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Rays in the batch.
    pub rays: u32,
    /// Seed of the pixel choice.
    pub seed: u32,
}
super::push_size!(Push, 8);

/// Named buffers.
pub struct Bindings {
    /// CAM words per frame.
    pub cameras: BufferSlice,
    /// RGBA8 per pixel.
    pub pixels: BufferSlice,
    /// z-depth per pixel.
    pub depth: BufferSlice,
    /// Training frames: their count, then their indices.
    pub train_frames: BufferSlice,
    /// Optimiser state (step counter).
    pub optim_state: BufferSlice,
    /// render_loss samples (t, delta written).
    pub samples: BufferSlice,
    /// render_loss rays (count, pixel, depth target written).
    pub rays: BufferSlice,
    /// 3 floats per sample.
    pub positions: BufferSlice,
    /// 4 floats per ray.
    pub dirs: BufferSlice,
    /// Rendering: frame, first_ray, fog scale (see [`render_params`]).
    pub render_params: BufferSlice,
    /// Occupancy grid (sigma_c per cell), read when OCC_RES > 0.
    pub occupancy: BufferSlice,
    /// The normalisation (see [`scene_constants`]).
    pub scene_constants: BufferSlice,
}

/// Bytes of the scene-constants record (16 floats).
pub const SCENE_CONSTANTS_BYTES: u64 = 64;

/// The scene-constants record that the sampler and render_loss read: the normalisation (near,
/// far, radius, centre xyz: floats 0..5) and the airlight prior c_p0 (floats 6..8, render_loss).
pub fn scene_constants(near: f32, far: f32, radius: f32, centre: [f32; 3], prior: [f32; 3]) -> [u8; 64] {
    let mut b = [0u8; 64];
    let words = [near, far, radius, centre[0], centre[1], centre[2], prior[0], prior[1], prior[2]];
    for (k, v) in words.iter().enumerate() {
        b[4 * k..4 * k + 4].copy_from_slice(&v.to_le_bytes());
    }
    b
}

/// Bytes of the render-parameter record.
pub const RENDER_PARAMS_BYTES: u64 = 16;

/// The render-parameter record: camera index, pixel index of ray 0, the fog scale that
/// `field_head` applies when told to take it from here, and whether the frames' depth is a
/// prior the fit was given rather than a measurement (`render_surface` then keeps the fitted
/// surfaces: depth read from the haze of a clip without depth).
pub fn render_params(frame: u32, first_ray: u32, fog_scale: f32, depth_prior: bool) -> [u8; 16] {
    let mut b = [0u8; 16];
    b[..4].copy_from_slice(&frame.to_le_bytes());
    b[4..8].copy_from_slice(&first_ray.to_le_bytes());
    b[8..12].copy_from_slice(&fog_scale.to_le_bytes());
    b[12..16].copy_from_slice(&u32::from(depth_prior).to_le_bytes());
    b
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 12] {
        [
            self.cameras,
            self.pixels,
            self.depth,
            self.train_frames,
            self.optim_state,
            self.samples,
            self.rays,
            self.positions,
            self.dirs,
            self.render_params,
            self.occupancy,
            self.scene_constants,
        ]
    }
}
