//! Kernels: embedded SPIR-V with its declared bindings and push-constant size, pipelines built
//! per specialization (cached per context), and bound kernels (pipeline + descriptor set)
//! created once and dispatched many times.

use super::{count_object, BufferSlice, Context};
use crate::error::{Error, Result, VkResultExt};
use ash::vk;
use std::collections::HashMap;
use std::sync::Arc;

/// How a kernel uses a binding; barriers are derived from it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Only read.
    Read,
    /// Only written.
    Write,
    /// Read and written.
    ReadWrite,
}

impl Access {
    /// Whether the kernel reads the binding.
    pub fn reads(self) -> bool {
        matches!(self, Access::Read | Access::ReadWrite)
    }
    /// Whether the kernel writes the binding.
    pub fn writes(self) -> bool {
        matches!(self, Access::Write | Access::ReadWrite)
    }
}

/// Descriptor type of a binding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BindingKind {
    /// Storage buffer.
    Storage,
    /// Uniform buffer (range limited to maxUniformBufferRange).
    Uniform,
}

/// One binding of set 0, declared by the kernel's Rust module in binding order.
#[derive(Debug, Clone, Copy)]
pub struct BindingDecl {
    /// Name in the GLSL source.
    pub name: &'static str,
    /// Descriptor type.
    pub kind: BindingKind,
    /// How the kernel uses it.
    pub access: Access,
}

/// Everything the engine knows about one kernel, declared once in its module.
#[derive(Debug)]
pub struct KernelDecl {
    /// Kernel (and `.spv`) name.
    pub name: &'static str,
    /// The committed SPIR-V.
    pub spirv: &'static [u8],
    /// Bindings 0..n of set 0.
    pub bindings: &'static [BindingDecl],
    /// Size of the push-constant block in bytes.
    pub push_size: u32,
    /// Number of specialization constants (ids 0..n, all 32-bit integers).
    pub spec_count: u32,
}

pub(crate) type PipelineMap = HashMap<(&'static str, Vec<i32>), Arc<Pipeline>>;

/// A compute pipeline for one kernel and one set of specialization constants.
pub struct Pipeline {
    device: ash::Device,
    /// The kernel it was built from.
    pub decl: &'static KernelDecl,
    pub(crate) set_layout: vk::DescriptorSetLayout,
    pub(crate) layout: vk::PipelineLayout,
    pub(crate) pipeline: vk::Pipeline,
    /// The specialization constants.
    pub spec: Vec<i32>,
}

impl Drop for Pipeline {
    fn drop(&mut self) {
        // SAFETY: the last reference is gone; programs using it hold an Arc, so none remain.
        unsafe {
            self.device.destroy_pipeline(self.pipeline, None);
            self.device.destroy_pipeline_layout(self.layout, None);
            self.device.destroy_descriptor_set_layout(self.set_layout, None);
        }
    }
}

fn spirv_words(decl: &KernelDecl) -> Result<Vec<u32>> {
    if decl.spirv.len() % 4 != 0 || decl.spirv.len() < 20 {
        return Err(Error::Config(format!("{}: SPIR-V is not a whole number of words", decl.name)));
    }
    let words: Vec<u32> = decl.spirv.chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    if words[0] != 0x0723_0203 {
        return Err(Error::Config(format!("{}: not SPIR-V (bad magic)", decl.name)));
    }
    Ok(words)
}

impl Context {
    /// The pipeline of `decl` specialized with `spec` (constant ids 0..), built once per
    /// context and cached.
    pub fn pipeline(self: &Arc<Self>, decl: &'static KernelDecl, spec: &[i32]) -> Result<Arc<Pipeline>> {
        if spec.len() != decl.spec_count as usize {
            return Err(Error::Config(format!(
                "{}: {} specialization constants given, {} declared",
                decl.name,
                spec.len(),
                decl.spec_count
            )));
        }
        if decl.push_size > self.caps().max_push_constants {
            return Err(Error::Unsupported(format!(
                "{}: {} bytes of push constants, device allows {}",
                decl.name,
                decl.push_size,
                self.caps().max_push_constants
            )));
        }
        let key = (decl.name, spec.to_vec());
        let mut map = self.pipelines.lock().map_err(|_| Error::Config("pipeline cache mutex poisoned".into()))?;
        if let Some(p) = map.get(&key) {
            return Ok(p.clone());
        }
        let dev = &self.device;
        let words = spirv_words(decl)?;
        // SAFETY: valid SPIR-V words; the module is destroyed below after pipeline creation.
        let module = unsafe { dev.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(&words), None) }
            .vk("vkCreateShaderModule")?;
        let bindings: Vec<vk::DescriptorSetLayoutBinding> = decl
            .bindings
            .iter()
            .enumerate()
            .map(|(i, b)| {
                vk::DescriptorSetLayoutBinding::default()
                    .binding(i as u32)
                    .descriptor_type(match b.kind {
                        BindingKind::Storage => vk::DescriptorType::STORAGE_BUFFER,
                        BindingKind::Uniform => vk::DescriptorType::UNIFORM_BUFFER,
                    })
                    .descriptor_count(1)
                    .stage_flags(vk::ShaderStageFlags::COMPUTE)
            })
            .collect();
        let built = (|| {
            // SAFETY: valid create infos; objects are owned by the returned Pipeline.
            unsafe {
                let set_layout = dev
                    .create_descriptor_set_layout(
                        &vk::DescriptorSetLayoutCreateInfo::default().bindings(&bindings),
                        None,
                    )
                    .vk("vkCreateDescriptorSetLayout")?;
                let ranges = [vk::PushConstantRange::default()
                    .stage_flags(vk::ShaderStageFlags::COMPUTE)
                    .offset(0)
                    .size(decl.push_size)];
                let set_layouts = [set_layout];
                let mut pl_info = vk::PipelineLayoutCreateInfo::default().set_layouts(&set_layouts);
                if decl.push_size > 0 {
                    pl_info = pl_info.push_constant_ranges(&ranges);
                }
                let layout = match dev.create_pipeline_layout(&pl_info, None) {
                    Ok(l) => l,
                    Err(e) => {
                        dev.destroy_descriptor_set_layout(set_layout, None);
                        return Err(Error::Vulkan { call: "vkCreatePipelineLayout", result: e });
                    }
                };
                let entries: Vec<vk::SpecializationMapEntry> = (0..spec.len())
                    .map(|i| vk::SpecializationMapEntry { constant_id: i as u32, offset: (i * 4) as u32, size: 4 })
                    .collect();
                let data: Vec<u8> = spec.iter().flat_map(|v| v.to_le_bytes()).collect();
                let spec_info = vk::SpecializationInfo::default().map_entries(&entries).data(&data);
                let stage = vk::PipelineShaderStageCreateInfo::default()
                    .stage(vk::ShaderStageFlags::COMPUTE)
                    .module(module)
                    .name(c"main")
                    .specialization_info(&spec_info);
                let info = [vk::ComputePipelineCreateInfo::default().stage(stage).layout(layout)];
                match dev.create_compute_pipelines(self.pipeline_cache, &info, None) {
                    Ok(p) => Ok((set_layout, layout, p[0])),
                    Err((_, e)) => {
                        dev.destroy_pipeline_layout(layout, None);
                        dev.destroy_descriptor_set_layout(set_layout, None);
                        Err(Error::Vulkan { call: "vkCreateComputePipelines", result: e })
                    }
                }
            }
        })();
        // SAFETY: the module is no longer needed once the pipeline exists (or failed).
        unsafe { dev.destroy_shader_module(module, None) };
        let (set_layout, layout, pipeline) = built?;
        count_object();
        let p = Arc::new(Pipeline { device: dev.clone(), decl, set_layout, layout, pipeline, spec: spec.to_vec() });
        map.insert(key, p.clone());
        Ok(p)
    }
}

/// A pipeline with its buffers bound: one descriptor set, written once at creation.
pub struct BoundKernel {
    ctx: Arc<Context>,
    pub(crate) pipeline: Arc<Pipeline>,
    pool: vk::DescriptorPool,
    pub(crate) set: vk::DescriptorSet,
    pub(crate) slices: Vec<BufferSlice>,
    /// Label used in timings and device-lost reports.
    pub label: &'static str,
}

impl BoundKernel {
    /// Binds `slices` (in the kernel's declared binding order; kernel modules build this list
    /// from a struct of named buffers) to a new descriptor set.
    pub fn new(
        ctx: &Arc<Context>,
        pipeline: Arc<Pipeline>,
        slices: &[BufferSlice],
        label: &'static str,
    ) -> Result<Self> {
        let decl = pipeline.decl;
        if slices.len() != decl.bindings.len() {
            return Err(Error::Config(format!(
                "{}: {} buffers for {} bindings",
                decl.name,
                slices.len(),
                decl.bindings.len()
            )));
        }
        let caps = ctx.caps();
        for (s, b) in slices.iter().zip(decl.bindings) {
            let (align, max) = match b.kind {
                BindingKind::Storage => (caps.min_storage_offset_alignment, caps.max_storage_range),
                BindingKind::Uniform => (caps.min_uniform_offset_alignment, caps.max_uniform_range),
            };
            if s.offset % align.max(1) != 0 || s.range > u64::from(max) || s.range == 0 {
                return Err(Error::Config(format!(
                    "{}.{}: offset {} / range {} violates alignment {align} or maximum {max}",
                    decl.name, b.name, s.offset, s.range
                )));
            }
        }
        let dev = &ctx.device;
        let n_storage = decl.bindings.iter().filter(|b| b.kind == BindingKind::Storage).count() as u32;
        let n_uniform = decl.bindings.len() as u32 - n_storage;
        let mut sizes = Vec::new();
        if n_storage > 0 {
            sizes.push(vk::DescriptorPoolSize { ty: vk::DescriptorType::STORAGE_BUFFER, descriptor_count: n_storage });
        }
        if n_uniform > 0 {
            sizes.push(vk::DescriptorPoolSize { ty: vk::DescriptorType::UNIFORM_BUFFER, descriptor_count: n_uniform });
        }
        if sizes.is_empty() {
            sizes.push(vk::DescriptorPoolSize { ty: vk::DescriptorType::STORAGE_BUFFER, descriptor_count: 1 });
        }
        // SAFETY: valid device and create info.
        let pool = unsafe {
            dev.create_descriptor_pool(&vk::DescriptorPoolCreateInfo::default().max_sets(1).pool_sizes(&sizes), None)
        }
        .vk("vkCreateDescriptorPool")?;
        count_object();
        let layouts = [pipeline.set_layout];
        // SAFETY: the pool has room for exactly this set.
        let set = match unsafe {
            dev.allocate_descriptor_sets(
                &vk::DescriptorSetAllocateInfo::default().descriptor_pool(pool).set_layouts(&layouts),
            )
        } {
            Ok(s) => s[0],
            Err(e) => {
                // SAFETY: the pool is unused.
                unsafe { dev.destroy_descriptor_pool(pool, None) };
                return Err(Error::Vulkan { call: "vkAllocateDescriptorSets", result: e });
            }
        };
        let infos: Vec<[vk::DescriptorBufferInfo; 1]> = slices
            .iter()
            .map(|s| [vk::DescriptorBufferInfo { buffer: s.buffer, offset: s.offset, range: s.range }])
            .collect();
        let writes: Vec<vk::WriteDescriptorSet> = decl
            .bindings
            .iter()
            .enumerate()
            .map(|(i, b)| {
                vk::WriteDescriptorSet::default()
                    .dst_set(set)
                    .dst_binding(i as u32)
                    .descriptor_type(match b.kind {
                        BindingKind::Storage => vk::DescriptorType::STORAGE_BUFFER,
                        BindingKind::Uniform => vk::DescriptorType::UNIFORM_BUFFER,
                    })
                    .buffer_info(&infos[i])
            })
            .collect();
        // SAFETY: the set is not in use; buffer infos live across the call.
        unsafe { dev.update_descriptor_sets(&writes, &[]) };
        Ok(BoundKernel { ctx: ctx.clone(), pipeline, pool, set, slices: slices.to_vec(), label })
    }

    /// The kernel's declaration.
    pub fn decl(&self) -> &'static KernelDecl {
        self.pipeline.decl
    }
}

impl Drop for BoundKernel {
    fn drop(&mut self) {
        // SAFETY: programs that recorded this set are dropped before it (they borrow it).
        unsafe { self.ctx.device.destroy_descriptor_pool(self.pool, None) };
    }
}
