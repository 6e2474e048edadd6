//! The thin Vulkan layer: context and device choice, validation counters, the budgeted memory
//! arena, kernels (SPIR-V + layout + specialization), and recorded programs with barriers and
//! timestamps. Everything above this module talks to Vulkan only through it.

mod arena;
mod context;
mod device_select;
mod kernel;
mod program;
mod transfer;
mod validation;

pub use arena::{Arena, BufferDesc, BufferId, BufferKind, BufferSlice, MemoryPlan};
pub use context::{list_devices, Context, ContextOptions, DeviceInfo, VALIDATION_ENV};
pub use device_select::{DeviceSelector, DEVICE_ENV};
pub use kernel::{Access, BindingDecl, BindingKind, BoundKernel, KernelDecl, Pipeline};
pub use program::{KernelTiming, Program, Recorder};
pub use transfer::Transfer;
pub use validation::ValidationCounters;

use std::sync::atomic::{AtomicU64, Ordering};

/// Optional features and limits of a device, as the engine uses them.
#[derive(Debug, Clone)]
pub struct Capabilities {
    /// `shaderInt64` and `shaderBufferInt64Atomics`, enabled when present (the deterministic
    /// mode's fixed-point gradient sums need them).
    pub int64_atomics: bool,
    /// `shaderBufferFloat32AtomicAdd` is available and enabled.
    pub float32_atomic_add: bool,
    /// The device supports it, whether or not it was disabled by the caller.
    pub float32_atomic_add_hardware: bool,
    /// Subgroup size.
    pub subgroup_size: u32,
    /// Subgroup basic, vote, ballot and arithmetic operations in compute shaders (what the
    /// hash grid's merged backward scatter uses).
    pub subgroup_ops: bool,
    /// 16-bit storage buffer access.
    pub storage_buffer_16bit: bool,
    /// float16 arithmetic in shaders.
    pub shader_float16: bool,
    /// Timestamp queries on compute queues.
    pub timestamps: bool,
    /// Nanoseconds per timestamp tick.
    pub timestamp_period_ns: f32,
    /// maxUniformBufferRange (bytes).
    pub max_uniform_range: u32,
    /// maxStorageBufferRange (bytes).
    pub max_storage_range: u32,
    /// maxPushConstantsSize (bytes).
    pub max_push_constants: u32,
    /// maxComputeSharedMemorySize (bytes).
    pub max_shared_memory: u32,
    /// maxComputeWorkGroupInvocations.
    pub max_workgroup_invocations: u32,
    /// maxComputeWorkGroupCount\[0\].
    pub max_workgroup_count_x: u32,
    /// minUniformBufferOffsetAlignment (bytes).
    pub min_uniform_offset_alignment: u64,
    /// minStorageBufferOffsetAlignment (bytes).
    pub min_storage_offset_alignment: u64,
}

static OBJECTS_CREATED: AtomicU64 = AtomicU64::new(0);

/// Counts Vulkan objects and memory allocations made through this layer (buffers, memory,
/// pipelines, descriptor pools and sets, command pools, query pools, fences), process-wide.
/// A fitting loop that allocates nothing leaves it unchanged; tests assert exactly that.
pub fn objects_created() -> u64 {
    OBJECTS_CREATED.load(Ordering::Relaxed)
}

pub(crate) fn count_object() {
    OBJECTS_CREATED.fetch_add(1, Ordering::Relaxed);
}

static BUFFERS_ALLOCATED: AtomicU64 = AtomicU64::new(0);

/// Device buffers allocated so far (by arenas, at creation), process-wide: unchanged by
/// anything a scene does after it was created.
pub fn buffers_allocated() -> u64 {
    BUFFERS_ALLOCATED.load(Ordering::Relaxed)
}

pub(crate) fn count_buffer() {
    BUFFERS_ALLOCATED.fetch_add(1, Ordering::Relaxed);
}
