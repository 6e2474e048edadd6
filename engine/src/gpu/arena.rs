//! The memory arena: every buffer of a scene is planned (name, size, kind) from its config,
//! the plan is checked against a byte budget and the device limits, and only then is anything
//! allocated, all at once. Nothing is allocated afterwards.

use super::{count_object, Context};
use crate::error::{Error, Result, VkResultExt};
use ash::vk;
use gpu_allocator::vulkan::{Allocation, AllocationCreateDesc, AllocationScheme, Allocator, AllocatorCreateDesc};
use gpu_allocator::{AllocationSizes, AllocatorDebugSettings, MemoryLocation};
use std::fmt;
use std::sync::{Arc, Mutex};

/// What a buffer is for; decides its usage flags and memory location.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BufferKind {
    /// Device-local storage buffer.
    Storage,
    /// Device-local storage buffer that kernels may also bind as a uniform buffer (weights).
    StorageUniform,
    /// Host-visible buffer for uploads and downloads (and small status words read by the host).
    Staging,
}

/// One planned buffer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BufferDesc {
    /// Unique name, e.g. `mlp.params`; errors and reports use it.
    pub name: String,
    /// Size in bytes (rounded up to 256 when allocated).
    pub size: u64,
    /// Usage and location.
    pub kind: BufferKind,
}

impl BufferDesc {
    /// Bytes as allocated (rounded up to 256).
    pub fn allocated(&self) -> u64 {
        aligned(self.size)
    }
}

/// The itemised list of buffers a scene needs. Pure data: computed from a config on the CPU,
/// checked before any allocation.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct MemoryPlan {
    items: Vec<BufferDesc>,
}

const SIZE_ALIGN: u64 = 256;

fn aligned(size: u64) -> u64 {
    size.max(1).div_ceil(SIZE_ALIGN) * SIZE_ALIGN
}

impl MemoryPlan {
    /// An empty plan.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a buffer; names must be unique.
    pub fn add(&mut self, name: impl Into<String>, size: u64, kind: BufferKind) -> Result<BufferId> {
        let name = name.into();
        if self.items.iter().any(|b| b.name == name) {
            return Err(Error::Config(format!("buffer {name} planned twice")));
        }
        self.items.push(BufferDesc { name, size, kind });
        Ok(BufferId(self.items.len() - 1))
    }

    /// The planned buffers in order.
    pub fn items(&self) -> &[BufferDesc] {
        &self.items
    }

    /// Total bytes the plan allocates (each buffer rounded up to 256 bytes).
    pub fn total_bytes(&self) -> u64 {
        self.items.iter().map(|b| aligned(b.size)).sum()
    }

    /// Checks the plan against a budget and the device limits without allocating.
    pub fn check(&self, budget: u64, max_storage_range: u32) -> Result<()> {
        for b in &self.items {
            if b.size == 0 {
                return Err(Error::BufferLimit { name: b.name.clone(), reason: "size is zero".into() });
            }
            if b.kind != BufferKind::Staging && b.size > u64::from(max_storage_range) {
                return Err(Error::BufferLimit {
                    name: b.name.clone(),
                    reason: format!(
                        "{} bytes exceeds the device's storage-buffer range of {max_storage_range} bytes",
                        b.size
                    ),
                });
            }
        }
        let needed = self.total_bytes();
        if needed > budget {
            let mut sorted: Vec<&BufferDesc> = self.items.iter().collect();
            sorted.sort_by(|a, b| b.size.cmp(&a.size).then(a.name.cmp(&b.name)));
            let largest =
                sorted.iter().take(3).map(|b| format!("{}={}", b.name, b.size)).collect::<Vec<_>>().join(", ");
            return Err(Error::OverBudget { needed, budget, largest });
        }
        Ok(())
    }
}

impl fmt::Display for MemoryPlan {
    /// The itemised footprint, one buffer per line, then the total.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for b in &self.items {
            writeln!(f, "  {:<40} {:>12} B  {:?}", b.name, aligned(b.size), b.kind)?;
        }
        write!(f, "  {:<40} {:>12} B ({:.2} MiB)", "total", self.total_bytes(), self.total_bytes() as f64 / 1048576.0)
    }
}

/// Index of a buffer in its plan and arena.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct BufferId(pub usize);

/// A byte range of an arena buffer, as bound to a kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BufferSlice {
    /// The Vulkan buffer.
    pub buffer: vk::Buffer,
    /// Start in bytes.
    pub offset: u64,
    /// Length in bytes.
    pub range: u64,
}

impl BufferSlice {
    /// A sub-range, in bytes relative to this slice.
    pub fn sub(&self, offset: u64, range: u64) -> BufferSlice {
        debug_assert!(offset + range <= self.range, "sub-slice out of range");
        BufferSlice { buffer: self.buffer, offset: self.offset + offset, range }
    }
}

struct ArenaBuffer {
    desc: BufferDesc,
    buffer: vk::Buffer,
    allocation: Option<Allocation>,
}

/// All buffers of one plan, allocated at creation and freed on drop.
pub struct Arena {
    ctx: Arc<Context>,
    allocator: Mutex<Option<Allocator>>,
    buffers: Vec<ArenaBuffer>,
    plan: MemoryPlan,
}

impl Arena {
    /// Checks `plan` against `budget` and the device limits, then allocates every buffer.
    pub fn new(ctx: &Arc<Context>, plan: MemoryPlan, budget: u64) -> Result<Self> {
        plan.check(budget, ctx.caps().max_storage_range)?;
        // Blocks sized to the plan: a small scene must not reserve gpu-allocator's default
        // 256 MiB blocks. Buffers larger than a block get dedicated allocations.
        let block = plan.total_bytes().clamp(4 << 20, 64 << 20);
        let allocator = Allocator::new(&AllocatorCreateDesc {
            instance: ctx.instance.clone(),
            device: ctx.device.clone(),
            physical_device: ctx.physical,
            debug_settings: {
                let mut d = AllocatorDebugSettings::default();
                d.log_leaks_on_shutdown = false;
                d
            },
            buffer_device_address: false,
            allocation_sizes: AllocationSizes::new(block, block.min(16 << 20)),
        })
        .map_err(|source| Error::Allocation { name: "(allocator)".into(), source })?;
        let mut arena = Arena { ctx: ctx.clone(), allocator: Mutex::new(Some(allocator)), buffers: Vec::new(), plan };
        for i in 0..arena.plan.items.len() {
            let desc = arena.plan.items[i].clone();
            let made = arena.create_buffer(&desc)?;
            arena.buffers.push(made);
        }
        Ok(arena)
    }

    fn create_buffer(&self, desc: &BufferDesc) -> Result<ArenaBuffer> {
        let dev = &self.ctx.device;
        let transfer = vk::BufferUsageFlags::TRANSFER_SRC | vk::BufferUsageFlags::TRANSFER_DST;
        let (usage, location) = match desc.kind {
            BufferKind::Storage => (
                vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::INDIRECT_BUFFER | transfer,
                MemoryLocation::GpuOnly,
            ),
            BufferKind::StorageUniform => (
                vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::UNIFORM_BUFFER | transfer,
                MemoryLocation::GpuOnly,
            ),
            BufferKind::Staging => (vk::BufferUsageFlags::STORAGE_BUFFER | transfer, MemoryLocation::GpuToCpu),
        };
        let info = vk::BufferCreateInfo::default().size(aligned(desc.size)).usage(usage);
        // SAFETY: valid device and create info.
        let buffer = unsafe { dev.create_buffer(&info, None) }.vk("vkCreateBuffer")?;
        count_object();
        super::count_buffer();
        // SAFETY: buffer was just created on this device.
        let requirements = unsafe { dev.get_buffer_memory_requirements(buffer) };
        let mut guard = self.allocator.lock().map_err(|_| Error::Config("allocator mutex poisoned".into()))?;
        let allocator = guard.as_mut().ok_or_else(|| Error::Config("arena already dropped".into()))?;
        let allocation = match allocator.allocate(&AllocationCreateDesc {
            name: &desc.name,
            requirements,
            location,
            linear: true,
            allocation_scheme: AllocationScheme::GpuAllocatorManaged,
        }) {
            Ok(a) => a,
            Err(source) => {
                // SAFETY: the buffer is unused.
                unsafe { dev.destroy_buffer(buffer, None) };
                return Err(Error::Allocation { name: desc.name.clone(), source });
            }
        };
        count_object();
        // SAFETY: memory and offset come from an allocation made for this buffer's requirements.
        if let Err(e) = unsafe { dev.bind_buffer_memory(buffer, allocation.memory(), allocation.offset()) } {
            let _ = allocator.free(allocation);
            // SAFETY: the buffer is unused.
            unsafe { dev.destroy_buffer(buffer, None) };
            return Err(Error::Vulkan { call: "vkBindBufferMemory", result: e });
        }
        Ok(ArenaBuffer { desc: desc.clone(), buffer, allocation: Some(allocation) })
    }

    /// The plan this arena was made from (the itemised footprint).
    pub fn plan(&self) -> &MemoryPlan {
        &self.plan
    }

    /// Looks a buffer up by its plan name.
    pub fn id(&self, name: &str) -> Result<BufferId> {
        self.buffers
            .iter()
            .position(|b| b.desc.name == name)
            .map(BufferId)
            .ok_or_else(|| Error::UnknownBuffer(name.into()))
    }

    /// The whole buffer as a slice.
    pub fn slice(&self, id: BufferId) -> BufferSlice {
        let b = &self.buffers[id.0];
        BufferSlice { buffer: b.buffer, offset: 0, range: aligned(b.desc.size) }
    }

    /// The plan entry of a buffer.
    pub fn desc(&self, id: BufferId) -> &BufferDesc {
        &self.buffers[id.0].desc
    }

    /// Host view of a staging buffer.
    pub fn mapped(&self, id: BufferId) -> Result<&[u8]> {
        let b = &self.buffers[id.0];
        b.allocation
            .as_ref()
            .and_then(|a| a.mapped_slice())
            .ok_or_else(|| Error::BufferLimit { name: b.desc.name.clone(), reason: "not host-visible".into() })
    }

    /// Mutable host view of a staging buffer.
    pub fn mapped_mut(&mut self, id: BufferId) -> Result<&mut [u8]> {
        // No allocation unless it fails: a training submit writes its schedule through it.
        let b = &mut self.buffers[id.0];
        let desc = &b.desc;
        b.allocation
            .as_mut()
            .and_then(|a| a.mapped_slice_mut())
            .ok_or_else(|| Error::BufferLimit { name: desc.name.clone(), reason: "not host-visible".into() })
    }

    /// The context this arena allocates from.
    pub fn context(&self) -> &Arc<Context> {
        &self.ctx
    }
}

impl Drop for Arena {
    fn drop(&mut self) {
        let dev = &self.ctx.device;
        // Callers drop programs using these buffers first (they borrow the arena); waiting for
        // idle makes sure no submitted work still reads them.
        self.ctx.wait_idle();
        if let Ok(mut guard) = self.allocator.lock() {
            if let Some(allocator) = guard.as_mut() {
                for b in &mut self.buffers {
                    if let Some(a) = b.allocation.take() {
                        let _ = allocator.free(a);
                    }
                    // SAFETY: the device is idle and the buffer is no longer referenced.
                    unsafe { dev.destroy_buffer(b.buffer, None) };
                }
            }
            guard.take();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn over_budget_names_the_largest_items() {
        let mut plan = MemoryPlan::new();
        plan.add("mlp.params", 1000, BufferKind::StorageUniform).unwrap();
        plan.add("rays.samples", 50_000, BufferKind::Storage).unwrap();
        plan.add("acts", 20_000, BufferKind::Storage).unwrap();
        assert_eq!(plan.total_bytes(), 1024 + 50_176 + 20_224);
        plan.check(1 << 20, 1 << 27).unwrap();
        match plan.check(10_000, 1 << 27) {
            Err(Error::OverBudget { needed, budget, largest }) => {
                assert_eq!((needed, budget), (71_424, 10_000));
                assert!(largest.starts_with("rays.samples=50000, acts=20000"), "{largest}");
            }
            other => panic!("expected OverBudget, got {other:?}"),
        }
    }

    #[test]
    fn rejects_duplicates_zero_sizes_and_oversized_bindings() {
        let mut plan = MemoryPlan::new();
        plan.add("a", 16, BufferKind::Storage).unwrap();
        assert!(plan.add("a", 16, BufferKind::Storage).is_err());
        plan.add("huge", 1 << 28, BufferKind::Storage).unwrap();
        let e = plan.check(u64::MAX, 1 << 27).unwrap_err().to_string();
        assert!(e.contains("huge") && e.contains("storage-buffer range"), "{e}");
        let mut zero = MemoryPlan::new();
        zero.add("z", 0, BufferKind::Storage).unwrap();
        assert!(zero.check(u64::MAX, 1 << 27).unwrap_err().to_string().contains("zero"));
    }
}
