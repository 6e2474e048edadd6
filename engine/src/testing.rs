//! Helpers for tests that need a device: create a context with validation on, skip loudly
//! when no device exists (fail instead when `SNF_REQUIRE_GPU=1`, as CI sets), and compare
//! GPU results with the reference.

use crate::gpu::{Context, ContextOptions};
use crate::Error;
use std::sync::Arc;

/// Set to `1` to turn a missing device into a test failure.
pub const REQUIRE_GPU_ENV: &str = "SNF_REQUIRE_GPU";

/// A validated context, or `None` (after printing why) when there is no Vulkan device and
/// `SNF_REQUIRE_GPU` is not `1`.
pub fn context(options: ContextOptions) -> Option<Arc<Context>> {
    let options = ContextOptions { validation: true, quiet: true, ..options };
    match Context::new(&options) {
        Ok(c) => Some(c),
        Err(e @ (Error::Loader(_) | Error::NoDevice(_))) => {
            if std::env::var(REQUIRE_GPU_ENV).map(|v| v == "1").unwrap_or(false) {
                panic!("no Vulkan device and {REQUIRE_GPU_ENV}=1: {e}");
            }
            eprintln!("SKIPPED: no Vulkan device ({e}); install mesa-vulkan-drivers for lavapipe");
            None
        }
        Err(e) => panic!("creating the test context: {e}"),
    }
}

/// Asserts that the validation layer reported no error and no warning.
pub fn assert_no_validation_messages(ctx: &Context) {
    let v = ctx.validation().expect("test contexts run with validation on");
    assert!(
        v.errors() == 0 && v.warnings() == 0,
        "{} validation errors, {} warnings; first: {:#?}",
        v.errors(),
        v.warnings(),
        v.messages()
    );
}

/// CRC-32 as PNG chunks carry it (of a chunk's type and data): for tests that forge headers.
pub fn png_crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xffff_ffffu32;
    for &b in bytes {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 != 0 { 0xedb8_8320 ^ (c >> 1) } else { c >> 1 };
        }
    }
    !c
}

/// Largest absolute value (for scale-aware tolerances).
pub fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// Asserts `|gpu - reference| <= abs_tol + rel_tol * |reference|` everywhere, naming the
/// quantity, the index and both values on failure; also fails on any non-finite GPU value.
pub fn assert_close(what: &str, gpu: &[f32], reference: &[f64], rel_tol: f64, abs_tol: f64) {
    assert_eq!(gpu.len(), reference.len(), "{what}: length");
    let mut worst = (0usize, 0.0f64);
    for (i, (&g, &r)) in gpu.iter().zip(reference).enumerate() {
        assert!(g.is_finite(), "{what}[{i}]: GPU value {g} is not finite (reference {r})");
        let excess = (f64::from(g) - r).abs() - (abs_tol + rel_tol * r.abs());
        if excess > worst.1 {
            worst = (i, excess);
        }
    }
    let (i, excess) = worst;
    assert!(
        excess <= 0.0,
        "{what}[{i}]: GPU {} vs reference {} (tolerance {abs_tol} + {rel_tol} x |ref|)",
        gpu[i],
        reference[i]
    );
}

pub use crate::rng::Lcg;

use crate::gpu::{Arena, BufferId, BufferKind, MemoryPlan, Program};
use crate::kernels::mlp_weight_grad::GradReduce;
use crate::model::MlpShape;
use crate::network::{Adam, AdamBuffers, AdamConfig, Mlp};

/// One MLP with its own arena, parameters, gradients and Adam state: the rig that the kernel
/// tests and the micro-benchmark drive.
pub struct MlpFixture {
    /// The network (drop order: before the arena).
    pub mlp: Mlp,
    /// The optimiser over the network's parameters.
    pub adam: Adam,
    /// All buffers.
    pub arena: Arena,
    /// `params` buffer.
    pub params: BufferId,
    /// `param_grads` buffer.
    pub grads: BufferId,
    /// Optimiser state buffer.
    pub state: BufferId,
    /// Staging buffer.
    pub staging: BufferId,
    /// Adam first moments.
    pub adam_m: BufferId,
    /// Adam second moments.
    pub adam_v: BufferId,
}

impl MlpFixture {
    /// Plans, allocates and binds an MLP of `shape` for up to `capacity` rows.
    pub fn new(
        ctx: &Arc<Context>,
        shape: MlpShape,
        capacity: u32,
        reduce: GradReduce,
        adam: AdamConfig,
    ) -> crate::Result<Self> {
        let layout = shape.layout()?;
        let capacity = Mlp::round_capacity(capacity);
        let pbytes = u64::from(layout.param_floats) * 4;
        let mut plan = MemoryPlan::new();
        let params = plan.add("net.params", pbytes, BufferKind::StorageUniform)?;
        let grads = plan.add("net.param_grads", pbytes, BufferKind::Storage)?;
        let adam_m = plan.add("net.adam_m", pbytes, BufferKind::Storage)?;
        let adam_v = plan.add("net.adam_v", pbytes, BufferKind::Storage)?;
        let norm = plan.add("optim.norm_partials", AdamBuffers::NORM_PARTIALS_BYTES, BufferKind::Storage)?;
        let state = plan.add("optim.state", crate::kernels::optim_schedule::STATE_BUFFER_BYTES, BufferKind::Storage)?;
        let net = Mlp::plan(&mut plan, "net", &layout, capacity, reduce)?;
        let staging = plan.add("staging", 4 << 20, BufferKind::Staging)?;
        let arena = Arena::new(ctx, plan, 1 << 30)?;
        let buffers = net.buffers(&arena, arena.slice(params), arena.slice(grads));
        let mlp = Mlp::new(ctx, layout.clone(), capacity, 0, reduce, buffers)?;
        let adam = Adam::new(
            ctx,
            adam,
            layout.param_floats,
            &AdamBuffers {
                params: arena.slice(params),
                grads: arena.slice(grads),
                adam_m: arena.slice(adam_m),
                adam_v: arena.slice(adam_v),
                norm_partials: arena.slice(norm),
                state: arena.slice(state),
            },
        )?;
        let mut f = MlpFixture { mlp, adam, arena, params, grads, state, staging, adam_m, adam_v };
        f.clear_optimizer()?;
        Ok(f)
    }

    /// Zeroes gradients, moments and the optimiser state.
    pub fn clear_optimizer(&mut self) -> crate::Result<()> {
        let ctx = self.arena.context().clone();
        let ids = [self.grads, self.adam_m, self.adam_v, self.state];
        let slices: Vec<_> = ids.iter().map(|&id| self.arena.slice(id)).collect();
        let mut p = Program::record(&ctx, 8, false, |r| {
            for s in &slices {
                r.fill(*s, 0, "clear")?;
            }
            Ok(())
        })?;
        p.run()
    }

    /// Random parameters (uniform, He-style scale per layer), zero on padding. Returns them.
    pub fn randomize_params(&mut self, rng: &mut Lcg) -> crate::Result<Vec<f32>> {
        let layout = self.mlp.layout().clone();
        let mut p = vec![0.0f32; layout.param_floats as usize];
        for l in &layout.layers {
            let scale = (6.0 / f64::from(l.n_in)).sqrt();
            for k in l.weight_offset..l.bias_offset + l.n_out {
                if !layout.is_padding(k) {
                    let s = if k >= l.bias_offset { 0.1 } else { scale };
                    p[k as usize] = (s * rng.next_signed()) as f32;
                }
            }
        }
        let dst = self.arena.slice(self.params);
        self.arena.upload_f32(self.staging, dst, &p)?;
        Ok(p)
    }

    /// Uploads `rows x n_in_padded` inputs.
    pub fn upload_input(&mut self, x: &[f32]) -> crate::Result<()> {
        let dst = self.mlp.buffers().input;
        self.arena.upload_f32(self.staging, dst, x)
    }

    /// Uploads `rows x n_out_padded` output gradients.
    pub fn upload_output_grad(&mut self, dy: &[f32]) -> crate::Result<()> {
        let off = self.mlp.output_offset() * 4;
        let dst = self.mlp.buffers().act_grads.sub(off, dy.len() as u64 * 4);
        self.arena.upload_f32(self.staging, dst, dy)
    }

    /// Downloads `rows x n_out_padded` outputs.
    pub fn download_output(&mut self, rows: u32) -> crate::Result<Vec<f32>> {
        let n = rows as usize * self.mlp.layout().shape.out_padded() as usize;
        let src = self.mlp.buffers().acts.sub(self.mlp.output_offset() * 4, n as u64 * 4);
        self.arena.download_f32(self.staging, src, n)
    }

    /// Downloads the input gradient.
    pub fn download_d_input(&mut self, rows: u32) -> crate::Result<Vec<f32>> {
        let n = rows as usize * self.mlp.layout().shape.in_padded() as usize;
        let src = self.mlp.buffers().d_input;
        self.arena.download_f32(self.staging, src, n)
    }

    /// Downloads a whole f32 buffer of the network's parameter size.
    pub fn download_params_like(&mut self, id: BufferId) -> crate::Result<Vec<f32>> {
        let n = self.mlp.layout().param_floats as usize;
        let src = self.arena.slice(id);
        self.arena.download_f32(self.staging, src, n)
    }

    /// Writes the host's learning-rate schedule after the optimiser state.
    pub fn write_schedule(&mut self, schedule: &crate::kernels::optim_schedule::Schedule) -> crate::Result<()> {
        use crate::kernels::optim_schedule::{SCHEDULE_BYTES, STATE_BYTES};
        let dst = self.arena.slice(self.state).sub(STATE_BYTES, SCHEDULE_BYTES);
        self.arena.upload(self.staging, dst, &schedule.to_bytes())
    }

    /// Downloads the optimiser state.
    pub fn download_state(&mut self) -> crate::Result<crate::kernels::optim_schedule::State> {
        let mut b = [0u8; crate::kernels::optim_schedule::STATE_BYTES as usize];
        let src = self.arena.slice(self.state).sub(0, b.len() as u64);
        self.arena.download(self.staging, src, &mut b)?;
        Ok(crate::kernels::optim_schedule::State::from_bytes(&b))
    }
}

/// Named storage buffers plus a staging buffer, for kernel tests.
pub struct Scratch {
    /// The arena.
    pub arena: Arena,
    staging: BufferId,
}

impl Scratch {
    /// Storage buffers of the given names and byte sizes, and a 4 MiB staging buffer.
    pub fn new(ctx: &Arc<Context>, buffers: &[(&str, u64)]) -> crate::Result<Self> {
        let mut plan = MemoryPlan::new();
        for (name, bytes) in buffers {
            plan.add(*name, *bytes, BufferKind::StorageUniform)?;
        }
        let staging = plan.add("staging", 4 << 20, BufferKind::Staging)?;
        Ok(Scratch { arena: Arena::new(ctx, plan, 1 << 30)?, staging })
    }

    /// The whole buffer.
    pub fn slice(&self, name: &str) -> crate::gpu::BufferSlice {
        self.arena.slice(self.arena.id(name).expect("scratch buffer"))
    }

    /// Uploads f32 values to the start of a buffer.
    pub fn put_f32(&mut self, name: &str, data: &[f32]) -> crate::Result<()> {
        let s = self.slice(name);
        self.arena.upload_f32(self.staging, s, data)
    }

    /// Uploads u32 values.
    pub fn put_u32(&mut self, name: &str, data: &[u32]) -> crate::Result<()> {
        let s = self.slice(name);
        let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.arena.upload(self.staging, s, &bytes)
    }

    /// Downloads `n` f32 values.
    pub fn get_f32(&mut self, name: &str, n: usize) -> crate::Result<Vec<f32>> {
        let s = self.slice(name);
        self.arena.download_f32(self.staging, s, n)
    }

    /// Downloads `n` u32 values.
    pub fn get_u32(&mut self, name: &str, n: usize) -> crate::Result<Vec<u32>> {
        Ok(self.get_f32(name, n)?.into_iter().map(f32::to_bits).collect())
    }
}
