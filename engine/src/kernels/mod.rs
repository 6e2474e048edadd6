//! One module per SPIR-V kernel, named like its GLSL file: bindings (named, with access),
//! the `#[repr(C)]` push-constant block (size checked at compile time), the specialization
//! constants and the dispatch size. Callers pass named buffers, never positional lists.

pub mod adam;
pub mod dehaze_fused;
pub mod empty;
pub mod field_color_input;
pub mod field_color_input_backward;
pub mod field_head;
pub mod field_head_backward;
pub mod fixed_to_float;
pub mod fp32_peak;
pub mod frame_upload;
pub mod grad_norm;
pub mod hash_encode;
pub mod hash_encode_backward;
pub mod mlp_fused_backward;
pub mod mlp_fused_forward;
pub mod mlp_layer_backward;
pub mod mlp_layer_forward;
pub mod mlp_weight_grad;
pub mod occupancy_update;
pub mod optim_schedule;
pub mod reduce_partials;
pub mod render_dispatch;
pub mod render_loss;
pub mod render_scatter;
pub mod render_skip;
pub mod render_surface;
pub mod sample_rays;

use crate::gpu::KernelDecl;

/// Embeds a committed `.spv` from `spirv/kernels/`.
macro_rules! spv {
    ($name:literal) => {
        include_bytes!(concat!(env!("CARGO_MANIFEST_DIR"), "/../spirv/kernels/", $name, ".spv"))
    };
}
pub(crate) use spv;

/// Marker for push-constant blocks: `#[repr(C)]`, only 32-bit fields, no padding.
///
/// # Safety
/// Implementors must have no padding bytes and no invalid bit patterns.
pub unsafe trait PushConstants: Copy {
    /// The bytes handed to vkCmdPushConstants.
    fn bytes(&self) -> &[u8] {
        // SAFETY: the trait's contract guarantees a padding-free POD layout.
        unsafe { std::slice::from_raw_parts((self as *const Self).cast::<u8>(), std::mem::size_of::<Self>()) }
    }
}

/// Declares a push-constant struct's size against the GLSL block at compile time.
macro_rules! push_size {
    ($t:ty, $bytes:expr) => {
        const _: () = assert!(std::mem::size_of::<$t>() == $bytes);
        // SAFETY: all fields are u32/f32 and the size assertion above rules out padding.
        unsafe impl $crate::kernels::PushConstants for $t {}
    };
}
pub(crate) use push_size;

/// Every kernel the engine embeds (for the reflection test and the pipeline warm-up).
pub fn all() -> Vec<&'static KernelDecl> {
    vec![
        &empty::DECL,
        &fp32_peak::DECL,
        &mlp_layer_forward::DECL,
        &mlp_layer_backward::DECL,
        &mlp_fused_forward::DECL,
        &mlp_fused_backward::DECL,
        &mlp_weight_grad::DECL_PARTIALS,
        &mlp_weight_grad::DECL_ATOMIC_FLOAT,
        &mlp_weight_grad::DECL_ATOMIC_CAS,
        &reduce_partials::DECL,
        &grad_norm::DECL,
        &optim_schedule::DECL,
        &adam::DECL,
        &render_loss::DECL,
        &hash_encode::DECL,
        &hash_encode_backward::DECL_ATOMIC_FLOAT,
        &hash_encode_backward::DECL_ATOMIC_CAS,
        &sample_rays::DECL,
        &occupancy_update::DECL,
        &field_color_input::DECL,
        &field_color_input_backward::DECL,
        &field_head::DECL,
        &field_head_backward::DECL,
        &field_head_backward::DECL_ATOMIC_FLOAT,
        &render_surface::DECL,
        &render_skip::DECL,
        &render_dispatch::DECL,
        &render_scatter::DECL,
        &dehaze_fused::DECL,
        &frame_upload::DECL,
        &fixed_to_float::DECL,
        &hash_encode_backward::DECL_FIXED,
        &field_head_backward::DECL_FIXED,
    ]
}

/// Workgroups needed for `n` invocations at `wg` per group.
pub fn groups_for(n: u32, wg: u32) -> u32 {
    n.div_ceil(wg).max(1)
}
