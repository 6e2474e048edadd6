//! `render_loss.comp`: per ray, the foggy and clear composites, depth, transmission and the
//! five losses, and the backward pass to per-sample gradients. Mirrors
//! `reference::render::loss_and_grad`.

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};
use crate::reference::render::{AirlightWeighting, LossConfig};

/// Workgroup size (rays per workgroup).
pub const WG: u32 = 64;
/// Floats per input sample: t, delta, sigma_c, c_c.rgb, sigma_p, c_p.rgb.
pub const SAMPLE_IN: usize = 10;
/// Floats per input ray: count, pixel.rgb, depth target, tail sigma_p, tail length,
/// tail c_p.rgb, c_bg.rgb, 3 unused.
pub const RAY_IN: usize = 16;
/// Floats per sample gradient: d sigma_c, d c_c.rgb, d sigma_p, d c_p.rgb.
pub const SAMPLE_GRAD: usize = 8;
/// Floats per ray output: foggy.rgb, clear.rgb, depth, transmission, opacity, loss rgb,
/// airlight, clear entropy, fog entropy, depth, total, free space.
pub const RAY_OUT: usize = 16;
/// One ray's outputs, decoded from its [`RAY_OUT`] floats (the kernel's layout, named).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RayOut {
    /// Foggy composite, compositing space.
    pub foggy: [f32; 3],
    /// Clear-scene composite (medium removed), compositing space.
    pub clear: [f32; 3],
    /// Expected clear-scene distance along the ray (scene units; not z-depth).
    pub distance: f32,
    /// Koschmieder transmission of the medium to that distance.
    pub transmission: f32,
    /// Accumulated clear-scene opacity.
    pub opacity: f32,
    /// Foggy photometric loss (squared error, mean over channels).
    pub loss_rgb: f32,
    /// Airlight loss.
    pub loss_airlight: f32,
    /// Clear-weights entropy.
    pub entropy_clear: f32,
    /// Foggy-alpha entropy.
    pub entropy_fog: f32,
    /// Depth loss.
    pub loss_depth: f32,
    /// Weighted total loss.
    pub loss: f32,
    /// Free-space loss (clear optical depth in front of the measured surface).
    pub loss_free_space: f32,
}

impl RayOut {
    /// From one ray's floats.
    pub fn from_floats(o: &[f32]) -> RayOut {
        RayOut {
            foggy: [o[0], o[1], o[2]],
            clear: [o[3], o[4], o[5]],
            distance: o[6],
            transmission: o[7],
            opacity: o[8],
            loss_rgb: o[9],
            loss_airlight: o[10],
            entropy_clear: o[11],
            entropy_fog: o[12],
            loss_depth: o[13],
            loss: o[14],
            loss_free_space: o[15],
        }
    }

    /// From one ray's little-endian bytes (mapped memory).
    pub fn from_le_bytes(b: &[u8]) -> RayOut {
        let mut o = [0.0f32; RAY_OUT];
        for (k, v) in o.iter_mut().enumerate() {
            *v = f32::from_le_bytes([b[4 * k], b[4 * k + 1], b[4 * k + 2], b[4 * k + 3]]);
        }
        RayOut::from_floats(&o)
    }
}

/// Floats per ray gradient: d tail sigma_p, d tail c_p.rgb, d c_bg.rgb, unused.
pub const RAY_GRAD: usize = 8;

/// The kernel.
pub static DECL: KernelDecl = KernelDecl {
    name: "render_loss",
    spirv: super::spv!("render_loss"),
    bindings: &[
        BindingDecl { name: "samples", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "rays", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "sample_grads", kind: BindingKind::Storage, access: Access::ReadWrite },
        BindingDecl { name: "ray_out", kind: BindingKind::Storage, access: Access::Write },
        BindingDecl { name: "ray_grads", kind: BindingKind::Storage, access: Access::Write },
        BindingDecl { name: "scene_constants", kind: BindingKind::Storage, access: Access::Read },
    ],
    push_size: 48,
    spec_count: 2,
};

/// Specialization constants: WG, MAX_SAMPLES.
pub fn spec(max_samples: u32) -> [i32; 2] {
    [WG as i32, max_samples as i32]
}

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Rays in the batch.
    pub rays: u32,
    /// Factor on every gradient (1 / rays for the batch mean).
    pub grad_scale: f32,
    /// psi1.
    pub w_rgb: f32,
    /// psi2.
    pub w_airlight: f32,
    /// psi3.
    pub w_clear_entropy: f32,
    /// psi4.
    pub w_fog_entropy: f32,
    /// psi5.
    pub w_depth: f32,
    /// Free-space weight.
    pub w_free_space: f32,
    /// Free-space margin (relative to the depth target).
    pub free_space_margin: f32,
    /// lambda of Eq. 20.
    pub airlight_lambda: f32,
    /// Entropy mask threshold.
    pub entropy_mask: f32,
    /// 1 for the printed airlight weighting.
    pub printed_weighting: u32,
}
super::push_size!(Push, 48);

impl Push {
    /// Push constants for a batch from the loss configuration (the global airlight prior is
    /// read from the scene constants).
    pub fn new(rays: u32, grad_scale: f32, cfg: &LossConfig) -> Self {
        Push {
            rays,
            grad_scale,
            w_rgb: cfg.rgb as f32,
            w_airlight: cfg.airlight as f32,
            w_clear_entropy: cfg.clear_entropy as f32,
            w_fog_entropy: cfg.fog_entropy as f32,
            w_depth: cfg.depth as f32,
            w_free_space: cfg.free_space as f32,
            free_space_margin: cfg.free_space_margin as f32,
            airlight_lambda: cfg.airlight_lambda as f32,
            entropy_mask: cfg.entropy_mask as f32,
            printed_weighting: u32::from(cfg.airlight_weighting == AirlightWeighting::Printed),
        }
    }
}

/// Named buffers.
pub struct Bindings {
    /// rays x MAX_SAMPLES x SAMPLE_IN floats.
    pub samples: BufferSlice,
    /// rays x RAY_IN floats.
    pub rays: BufferSlice,
    /// rays x MAX_SAMPLES x SAMPLE_GRAD floats.
    pub sample_grads: BufferSlice,
    /// rays x RAY_OUT floats.
    pub ray_out: BufferSlice,
    /// rays x RAY_GRAD floats.
    pub ray_grads: BufferSlice,
    /// The scene constants: c_p0 at floats 6..8 ([`super::sample_rays::scene_constants`]).
    pub scene_constants: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 6] {
        [self.samples, self.rays, self.sample_grads, self.ray_out, self.ray_grads, self.scene_constants]
    }
}
