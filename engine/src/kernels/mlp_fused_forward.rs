//! `mlp_fused_forward.comp`: the whole MLP in one dispatch, weights staged through shared
//! memory, activations in local arrays (tiny-cuda-nn style). Stores every layer's output.

use crate::gpu::{Access, BindingDecl, BindingKind, BufferSlice, KernelDecl};
use crate::model::MlpShape;

/// Workgroup size (rows per workgroup).
pub const WG: u32 = 64;
/// Floats of shared memory used to stage weights: 16 KiB, Vulkan's guaranteed minimum of
/// maxComputeSharedMemorySize, so the kernel runs on every device.
pub const SHARED_FLOATS: u32 = 4096;

/// The kernel.
pub static DECL: KernelDecl = KernelDecl {
    name: "mlp_fused_forward",
    spirv: super::spv!("mlp_fused_forward"),
    bindings: &[
        BindingDecl { name: "x", kind: BindingKind::Storage, access: Access::Read },
        BindingDecl { name: "acts", kind: BindingKind::Storage, access: Access::Write },
        BindingDecl { name: "params", kind: BindingKind::Storage, access: Access::Read },
    ],
    push_size: 12,
    spec_count: 7,
};

/// Specialization constants: WG, IN4, WIDTH4, OUT, HIDDEN, ACT_OUT, SHARED_FLOATS.
pub fn spec(shape: &MlpShape) -> [i32; 7] {
    [
        WG as i32,
        (shape.in_padded() / 4) as i32,
        (shape.width / 4) as i32,
        shape.out_padded() as i32,
        shape.hidden as i32,
        shape.output as i32,
        SHARED_FLOATS as i32,
    ]
}

/// Push constants.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Push {
    /// Rows to process.
    pub rows: u32,
    /// Rows per activation block.
    pub capacity: u32,
    /// Float offset of the network in `params`.
    pub param_base: u32,
}
super::push_size!(Push, 12);

/// Named buffers.
pub struct Bindings {
    /// Network input, rows x n_in (padded).
    pub x: BufferSlice,
    /// All layers' outputs, block per layer.
    pub acts: BufferSlice,
    /// The parameter buffer.
    pub params: BufferSlice,
}

impl Bindings {
    /// In binding order.
    pub fn slices(&self) -> [BufferSlice; 3] {
        [self.x, self.acts, self.params]
    }
}
