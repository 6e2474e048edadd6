//! Programs: a command buffer recorded once (many dispatches, many training steps) and
//! submitted as often as needed, with barriers derived from each kernel's declared access and
//! optional timestamps around every dispatch. Also one-off transfers through a staging buffer.

use super::{count_object, Arena, BoundKernel, BufferId, BufferSlice, Context};
use crate::error::{Error, Result, VkResultExt};
use ash::vk;
use std::sync::Arc;

/// GPU time of all dispatches that share a label, in one run of a program.
#[derive(Debug, Clone, PartialEq)]
pub struct KernelTiming {
    /// The kernel label.
    pub label: &'static str,
    /// Number of dispatches with this label.
    pub dispatches: u32,
    /// Summed GPU time in milliseconds.
    pub ms: f64,
}

/// How a dispatch gets its workgroup counts.
#[derive(Clone, Copy)]
enum Launch {
    Direct([u32; 3]),
    Indirect(BufferSlice),
}

/// Records dispatches into a program's command buffer, inserting the barriers they need.
pub struct Recorder<'a> {
    ctx: &'a Context,
    cmd: vk::CommandBuffer,
    queries: Option<(vk::QueryPool, u32)>,
    labels: &'a mut Vec<&'static str>,
    pending_writes: Vec<vk::Buffer>,
    pending_reads: Vec<vk::Buffer>,
}

const ALL_MEMORY: vk::AccessFlags = vk::AccessFlags::from_raw(
    vk::AccessFlags::SHADER_READ.as_raw()
        | vk::AccessFlags::SHADER_WRITE.as_raw()
        | vk::AccessFlags::UNIFORM_READ.as_raw()
        | vk::AccessFlags::TRANSFER_READ.as_raw()
        | vk::AccessFlags::TRANSFER_WRITE.as_raw()
        | vk::AccessFlags::INDIRECT_COMMAND_READ.as_raw(),
);
const WORK_STAGES: vk::PipelineStageFlags = vk::PipelineStageFlags::from_raw(
    vk::PipelineStageFlags::COMPUTE_SHADER.as_raw()
        | vk::PipelineStageFlags::TRANSFER.as_raw()
        | vk::PipelineStageFlags::DRAW_INDIRECT.as_raw(),
);

impl Recorder<'_> {
    fn barrier(&mut self) {
        let mb = [vk::MemoryBarrier::default().src_access_mask(ALL_MEMORY).dst_access_mask(ALL_MEMORY)];
        // SAFETY: recording into a command buffer in the recording state.
        unsafe {
            self.ctx.device.cmd_pipeline_barrier(
                self.cmd,
                WORK_STAGES,
                WORK_STAGES,
                vk::DependencyFlags::empty(),
                &mb,
                &[],
                &[],
            )
        };
        self.pending_writes.clear();
        self.pending_reads.clear();
    }

    /// Inserts a barrier if this access pattern conflicts with work recorded since the last one
    /// (read after write, write after write, write after read), then notes the accesses.
    fn track(&mut self, reads: &[vk::Buffer], writes: &[vk::Buffer]) {
        let hazard = reads.iter().chain(writes).any(|b| self.pending_writes.contains(b))
            || writes.iter().any(|b| self.pending_reads.contains(b));
        if hazard {
            self.barrier();
        }
        self.pending_reads.extend_from_slice(reads);
        self.pending_writes.extend_from_slice(writes);
    }

    fn timestamp(&mut self, label: &'static str) -> Result<()> {
        if let Some((pool, cap)) = self.queries {
            let index = self.labels.len() as u32 + 1;
            if index >= cap {
                return Err(Error::Config(format!(
                    "program recorded more dispatches than the {} it was sized for",
                    cap - 1
                )));
            }
            // SAFETY: the query was reset at the start of this command buffer.
            unsafe {
                self.ctx.device.cmd_write_timestamp(self.cmd, vk::PipelineStageFlags::BOTTOM_OF_PIPE, pool, index)
            };
        }
        self.labels.push(label);
        Ok(())
    }

    /// Records one dispatch of `kernel` with `push` constants and `groups` workgroups.
    pub fn dispatch(&mut self, kernel: &BoundKernel, push: &[u8], groups: [u32; 3]) -> Result<()> {
        let max = self.ctx.caps().max_workgroup_count_x;
        if groups[0] == 0 || groups[0] > max || groups[1] == 0 || groups[2] == 0 {
            let name = kernel.decl().name;
            return Err(Error::Config(format!("{name}: dispatch of {groups:?} workgroups (x limit {max})")));
        }
        self.dispatch_of(kernel, push, Launch::Direct(groups))
    }

    /// Records one dispatch of `kernel` with `push` constants whose workgroup counts a kernel
    /// before it wrote into `args` (a `VkDispatchIndirectCommand`, 12 bytes, at a 4-byte aligned
    /// offset of a buffer made with indirect use). The counts must lie within the device's
    /// limits: the kernel that writes them bounds them.
    pub fn dispatch_indirect(&mut self, kernel: &BoundKernel, push: &[u8], args: BufferSlice) -> Result<()> {
        if args.range < 12 || args.offset % 4 != 0 {
            return Err(Error::Config(format!("{}: indirect arguments of {} bytes", kernel.decl().name, args.range)));
        }
        self.dispatch_of(kernel, push, Launch::Indirect(args))
    }

    fn dispatch_of(&mut self, kernel: &BoundKernel, push: &[u8], launch: Launch) -> Result<()> {
        let decl = kernel.decl();
        if push.len() as u32 != decl.push_size {
            return Err(Error::Config(format!(
                "{}: {} push bytes, {} declared",
                decl.name,
                push.len(),
                decl.push_size
            )));
        }
        let mut reads = [vk::Buffer::null(); 8];
        let mut writes = [vk::Buffer::null(); 8];
        let (mut nr, mut nw) = (0, 0);
        for (s, b) in kernel.slices.iter().zip(decl.bindings) {
            if b.access.reads() && nr < 8 {
                reads[nr] = s.buffer;
                nr += 1;
            }
            if b.access.writes() && nw < 8 {
                writes[nw] = s.buffer;
                nw += 1;
            }
        }
        if let Launch::Indirect(args) = launch {
            if nr < 8 {
                reads[nr] = args.buffer;
                nr += 1;
            }
        }
        self.track(&reads[..nr], &writes[..nw]);
        let dev = &self.ctx.device;
        let p = &kernel.pipeline;
        // SAFETY: pipeline, layout and set are alive for as long as the program (the caller owns
        // both and drops the program first); push size was checked against the layout.
        unsafe {
            dev.cmd_bind_pipeline(self.cmd, vk::PipelineBindPoint::COMPUTE, p.pipeline);
            dev.cmd_bind_descriptor_sets(self.cmd, vk::PipelineBindPoint::COMPUTE, p.layout, 0, &[kernel.set], &[]);
            if !push.is_empty() {
                dev.cmd_push_constants(self.cmd, p.layout, vk::ShaderStageFlags::COMPUTE, 0, push);
            }
            match launch {
                Launch::Direct(g) => dev.cmd_dispatch(self.cmd, g[0], g[1], g[2]),
                Launch::Indirect(args) => dev.cmd_dispatch_indirect(self.cmd, args.buffer, args.offset),
            }
        }
        self.timestamp(kernel.label)
    }

    /// Fills a slice with a repeated 32-bit word (e.g. zeroing accumulators).
    pub fn fill(&mut self, slice: BufferSlice, word: u32, label: &'static str) -> Result<()> {
        self.track(&[], &[slice.buffer]);
        // SAFETY: offset and range are multiples of 4 within the buffer (arena sizes are 256-aligned).
        unsafe { self.ctx.device.cmd_fill_buffer(self.cmd, slice.buffer, slice.offset, slice.range, word) };
        self.timestamp(label)
    }

    /// Copies `src` to `dst` (same length).
    pub fn copy(&mut self, src: BufferSlice, dst: BufferSlice, label: &'static str) -> Result<()> {
        if src.range != dst.range {
            return Err(Error::Config(format!("copy of {} bytes into {}", src.range, dst.range)));
        }
        self.track(&[src.buffer], &[dst.buffer]);
        let region = [vk::BufferCopy { src_offset: src.offset, dst_offset: dst.offset, size: src.range }];
        // SAFETY: both ranges lie inside their buffers.
        unsafe { self.ctx.device.cmd_copy_buffer(self.cmd, src.buffer, dst.buffer, &region) };
        self.timestamp(label)
    }
}

/// A recorded command buffer that can be submitted repeatedly. Drop it before the kernels and
/// arena it references.
pub struct Program {
    ctx: Arc<Context>,
    pool: vk::CommandPool,
    cmd: vk::CommandBuffer,
    fence: vk::Fence,
    queries: Option<(vk::QueryPool, u32)>,
    labels: Vec<&'static str>,
    ticks: Vec<u64>,
}

impl Program {
    /// Records a program. `max_dispatches` sizes the timestamp pool when `timestamps` is on
    /// (timestamps need device support; without it they are silently absent and
    /// [`Program::timings`] returns an empty list).
    pub fn record(
        ctx: &Arc<Context>,
        max_dispatches: u32,
        timestamps: bool,
        f: impl FnOnce(&mut Recorder<'_>) -> Result<()>,
    ) -> Result<Program> {
        let dev = &ctx.device;
        // SAFETY: valid create infos; every object is owned by the Program and destroyed in Drop
        // (or below on failure, through the partially built Program's Drop).
        let pool = unsafe {
            dev.create_command_pool(&vk::CommandPoolCreateInfo::default().queue_family_index(ctx.queue_family), None)
        }
        .vk("vkCreateCommandPool")?;
        count_object();
        let mut prog = Program {
            ctx: ctx.clone(),
            pool,
            cmd: vk::CommandBuffer::null(),
            fence: vk::Fence::null(),
            queries: None,
            labels: Vec::with_capacity(max_dispatches as usize),
            ticks: Vec::new(),
        };
        // SAFETY: as above.
        unsafe {
            prog.cmd = dev
                .allocate_command_buffers(
                    &vk::CommandBufferAllocateInfo::default().command_pool(pool).command_buffer_count(1),
                )
                .vk("vkAllocateCommandBuffers")?[0];
            prog.fence = dev.create_fence(&vk::FenceCreateInfo::default(), None).vk("vkCreateFence")?;
            count_object();
            if timestamps && ctx.caps().timestamps {
                let count = max_dispatches + 1;
                let qp = dev
                    .create_query_pool(
                        &vk::QueryPoolCreateInfo::default().query_type(vk::QueryType::TIMESTAMP).query_count(count),
                        None,
                    )
                    .vk("vkCreateQueryPool")?;
                count_object();
                prog.queries = Some((qp, count));
                prog.ticks = vec![0; count as usize];
            }
            dev.begin_command_buffer(prog.cmd, &vk::CommandBufferBeginInfo::default()).vk("vkBeginCommandBuffer")?;
            // Work of earlier submissions (and host writes) must be visible to this one.
            let mb = [vk::MemoryBarrier::default()
                .src_access_mask(ALL_MEMORY | vk::AccessFlags::HOST_WRITE)
                .dst_access_mask(ALL_MEMORY)];
            dev.cmd_pipeline_barrier(
                prog.cmd,
                vk::PipelineStageFlags::ALL_COMMANDS | vk::PipelineStageFlags::HOST,
                WORK_STAGES,
                vk::DependencyFlags::empty(),
                &mb,
                &[],
                &[],
            );
            if let Some((qp, count)) = prog.queries {
                dev.cmd_reset_query_pool(prog.cmd, qp, 0, count);
                dev.cmd_write_timestamp(prog.cmd, vk::PipelineStageFlags::TOP_OF_PIPE, qp, 0);
            }
        }
        {
            let mut labels = std::mem::take(&mut prog.labels);
            let mut rec = Recorder {
                ctx,
                cmd: prog.cmd,
                queries: prog.queries,
                labels: &mut labels,
                pending_writes: Vec::with_capacity(64),
                pending_reads: Vec::with_capacity(64),
            };
            let recorded = f(&mut rec);
            prog.labels = labels;
            recorded?;
        }
        // SAFETY: recording state; the final barrier makes results visible to host reads.
        unsafe {
            let mb = [vk::MemoryBarrier::default()
                .src_access_mask(ALL_MEMORY)
                .dst_access_mask(vk::AccessFlags::HOST_READ | vk::AccessFlags::HOST_WRITE)];
            dev.cmd_pipeline_barrier(
                prog.cmd,
                WORK_STAGES,
                vk::PipelineStageFlags::HOST,
                vk::DependencyFlags::empty(),
                &mb,
                &[],
                &[],
            );
            dev.end_command_buffer(prog.cmd).vk("vkEndCommandBuffer")?;
        }
        Ok(prog)
    }

    /// Submits the program and waits for it. Allocates nothing.
    pub fn run(&mut self) -> Result<()> {
        let labels = &self.labels;
        self.ctx.submit_and_wait(self.cmd, self.fence, &|| labels.join(", "))?;
        if let Some((qp, count)) = self.queries {
            let n = (self.labels.len() + 1).min(count as usize);
            // SAFETY: the submission completed, so the first n queries are available.
            unsafe {
                self.ctx.device.get_query_pool_results(
                    qp,
                    0,
                    &mut self.ticks[..n],
                    vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT,
                )
            }
            .vk("vkGetQueryPoolResults")?;
        }
        Ok(())
    }

    /// Number of recorded dispatches (and fills/copies).
    pub fn dispatch_count(&self) -> usize {
        self.labels.len()
    }

    /// Per-label GPU time of the last run, in first-recorded order (empty without timestamps).
    pub fn timings(&self) -> Vec<KernelTiming> {
        let mut out = Vec::new();
        self.add_timings(&mut out);
        out
    }

    /// Adds the last run's GPU time per label to `totals` (labels not there yet are appended,
    /// in first-recorded order): a caller summing many runs.
    pub fn add_timings(&self, totals: &mut Vec<KernelTiming>) {
        if self.queries.is_none() {
            return;
        }
        let period = f64::from(self.ctx.caps().timestamp_period_ns);
        for (i, &label) in self.labels.iter().enumerate() {
            let dt = self.ticks[i + 1].saturating_sub(self.ticks[i]) as f64 * period * 1e-6;
            match totals.iter_mut().find(|t| t.label == label) {
                Some(t) => {
                    t.dispatches += 1;
                    t.ms += dt;
                }
                None => totals.push(KernelTiming { label, dispatches: 1, ms: dt }),
            }
        }
    }

    /// GPU time of the whole last run in milliseconds (None without timestamps).
    pub fn gpu_ms(&self) -> Option<f64> {
        self.queries.map(|_| {
            let n = self.labels.len();
            self.ticks[n].saturating_sub(self.ticks[0]) as f64 * f64::from(self.ctx.caps().timestamp_period_ns) * 1e-6
        })
    }
}

impl Drop for Program {
    fn drop(&mut self) {
        let dev = &self.ctx.device;
        // SAFETY: run() waits for completion, so nothing is in flight; objects are owned here.
        unsafe {
            if let Some((qp, _)) = self.queries {
                dev.destroy_query_pool(qp, None);
            }
            if self.fence != vk::Fence::null() {
                dev.destroy_fence(self.fence, None);
            }
            dev.destroy_command_pool(self.pool, None);
        }
    }
}

impl Arena {
    /// Copies `data` into `dst` through the staging buffer `staging` (chunked to its size).
    /// Not for the fitting loop: it records and submits a command buffer per chunk.
    pub fn upload(&mut self, staging: BufferId, dst: BufferSlice, data: &[u8]) -> Result<()> {
        if data.len() as u64 > dst.range {
            return Err(Error::Config(format!("upload of {} bytes into a {}-byte slice", data.len(), dst.range)));
        }
        let chunk = self.slice(staging).range as usize;
        let ctx = self.context().clone();
        for (k, piece) in data.chunks(chunk).enumerate() {
            self.mapped_mut(staging)?[..piece.len()].copy_from_slice(piece);
            let len = piece.len().div_ceil(4) * 4;
            let src = self.slice(staging).sub(0, len as u64);
            let d = BufferSlice { buffer: dst.buffer, offset: dst.offset + (k * chunk) as u64, range: len as u64 };
            let mut p = Program::record(&ctx, 1, false, |r| r.copy(src, d, "upload"))?;
            p.run()?;
        }
        Ok(())
    }

    /// Copies `src` into `out` through the staging buffer `staging`.
    pub fn download(&mut self, staging: BufferId, src: BufferSlice, out: &mut [u8]) -> Result<()> {
        if out.len() as u64 > src.range {
            return Err(Error::Config(format!("download of {} bytes from a {}-byte slice", out.len(), src.range)));
        }
        let chunk = self.slice(staging).range as usize;
        let ctx = self.context().clone();
        for (k, piece) in out.chunks_mut(chunk).enumerate() {
            let len = piece.len().div_ceil(4) * 4;
            let s = BufferSlice { buffer: src.buffer, offset: src.offset + (k * chunk) as u64, range: len as u64 };
            let dst = self.slice(staging).sub(0, len as u64);
            let mut p = Program::record(&ctx, 1, false, |r| r.copy(s, dst, "download"))?;
            p.run()?;
            piece.copy_from_slice(&self.mapped(staging)?[..piece.len()]);
        }
        Ok(())
    }

    /// Uploads f32 values.
    pub fn upload_f32(&mut self, staging: BufferId, dst: BufferSlice, data: &[f32]) -> Result<()> {
        let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.upload(staging, dst, &bytes)
    }

    /// Downloads `n` f32 values.
    pub fn download_f32(&mut self, staging: BufferId, src: BufferSlice, n: usize) -> Result<Vec<f32>> {
        let mut bytes = vec![0u8; n * 4];
        self.download(staging, src, &mut bytes)?;
        Ok(bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
    }
}
