//! The MLP on the GPU, in two implementations behind one interface:
//! - `PerLayer`: one dispatch per layer, weights from a uniform buffer, loop-based; the fast
//!   shape on lavapipe and the oracle the fused path is tested against;
//! - `Fused`: the whole network in one dispatch with weights staged in shared memory
//!   (tiny-cuda-nn style); the design for real GPUs.
//!
//! Weight gradients are shared by both: 4x4-tiled per layer, combined across row chunks by
//! partial sums and a deterministic second pass, or by float / compare-and-swap atomics.
//! [`Mlp::choose_path`] measures both on the device (or forces one); a network starts on the
//! per-layer path, which the scene field keeps (it does not measure at start-up).

use crate::error::{Error, Result};
use crate::gpu::{Arena, BoundKernel, BufferId, BufferKind, BufferSlice, Context, MemoryPlan, Program, Recorder};
use crate::kernels::mlp_weight_grad::{self as wgrad, GradReduce};
use crate::kernels::{
    self, mlp_fused_backward, mlp_fused_forward, mlp_layer_backward, mlp_layer_forward, reduce_partials, PushConstants,
};
use crate::model::MlpLayout;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Which implementation runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MlpPath {
    /// One dispatch per layer, weights in a uniform buffer.
    PerLayer,
    /// One dispatch per network, weights in shared memory.
    Fused,
}

/// How to pick the path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PathChoice {
    /// Measure both on this device and take the faster.
    #[default]
    Auto,
    /// Always this one.
    Force(MlpPath),
}

/// What [`Mlp::choose_path`] measured (GPU milliseconds for forward + backward of `rows`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PathMeasurement {
    /// Rows of the measurement batch.
    pub rows: u32,
    /// Per-layer path, median ms (None when forced without measuring).
    pub per_layer_ms: Option<f64>,
    /// Fused path, median ms.
    pub fused_ms: Option<f64>,
    /// The path chosen.
    pub chosen: MlpPath,
}

/// The ids of the buffers [`Mlp::plan`] adds.
#[derive(Debug, Clone, Copy)]
pub struct MlpIds {
    /// Input rows.
    pub input: BufferId,
    /// Input gradients.
    pub d_input: BufferId,
    /// Activations kept for backward.
    pub acts: BufferId,
    /// Activation gradients.
    pub act_grads: BufferId,
    /// Weight-gradient partial sums.
    pub partials: BufferId,
}

impl MlpIds {
    /// The network's buffers in `arena`, with the shared parameter and gradient slices.
    pub fn buffers(&self, arena: &Arena, params: BufferSlice, param_grads: BufferSlice) -> MlpBuffers {
        MlpBuffers {
            input: arena.slice(self.input),
            d_input: arena.slice(self.d_input),
            acts: arena.slice(self.acts),
            act_grads: arena.slice(self.act_grads),
            params,
            param_grads,
            partials: arena.slice(self.partials),
        }
    }
}

/// Buffers one MLP works on. `params` and `param_grads` are the scene's flat buffers (the
/// network sits at `param_base` floats); the rest are the network's own.
#[derive(Debug, Clone, Copy)]
pub struct MlpBuffers {
    /// Input rows, `capacity x n_in_padded`.
    pub input: BufferSlice,
    /// Gradient with respect to the input, same shape.
    pub d_input: BufferSlice,
    /// Every layer's output, block per layer (`MlpLayout::act_floats`).
    pub acts: BufferSlice,
    /// Gradients of the layer outputs, same layout; the caller writes dy of the output block.
    pub act_grads: BufferSlice,
    /// The flat parameter buffer (bindable as uniform).
    pub params: BufferSlice,
    /// The flat gradient buffer (accumulated into).
    pub param_grads: BufferSlice,
    /// Chunk partial sums for `GradReduce::Partials` (`Mlp::partials_bytes`).
    pub partials: BufferSlice,
}

struct Layer {
    forward: BoundKernel,
    /// None for an inference network.
    backward: Option<LayerBackward>,
}

struct LayerBackward {
    backward: BoundKernel,
    wgrad: BoundKernel,
    reduce: Option<BoundKernel>,
}

/// A bound MLP.
pub struct Mlp {
    layout: MlpLayout,
    capacity: u32,
    param_base: u32,
    reduce: GradReduce,
    path: MlpPath,
    layers: Vec<Layer>,
    fused_forward: BoundKernel,
    /// None for an inference network.
    fused_backward: Option<BoundKernel>,
    buffers: MlpBuffers,
}

const F32: u64 = 4;

impl Mlp {
    /// Rows are processed in workgroups of 64; capacity is rounded up to it.
    pub fn round_capacity(rows: u32) -> u32 {
        rows.div_ceil(64).max(1) * 64
    }

    /// Bytes of the partials buffer for `capacity` rows (0 unless `Partials`).
    pub fn partials_bytes(layout: &MlpLayout, capacity: u32, reduce: GradReduce) -> u64 {
        if reduce != GradReduce::Partials {
            return 0;
        }
        let chunks = u64::from(wgrad::chunks(capacity));
        layout.layers.iter().map(|l| u64::from(l.param_count())).max().unwrap_or(0) * chunks * F32
    }

    /// Adds the network's own buffers (`{name}.input`, `.d_input`, `.acts`, `.act_grads`,
    /// `.wgrad_partials`) to a plan and returns their ids.
    pub fn plan(
        plan: &mut MemoryPlan,
        name: &str,
        layout: &MlpLayout,
        capacity: u32,
        reduce: GradReduce,
    ) -> Result<MlpIds> {
        let capacity = Self::round_capacity(capacity);
        let io = u64::from(capacity) * u64::from(layout.shape.in_padded()) * F32;
        let acts = layout.act_floats(capacity) * F32;
        Ok(MlpIds {
            input: plan.add(format!("{name}.input"), io, BufferKind::Storage)?,
            d_input: plan.add(format!("{name}.d_input"), io, BufferKind::Storage)?,
            acts: plan.add(format!("{name}.acts"), acts, BufferKind::Storage)?,
            act_grads: plan.add(format!("{name}.act_grads"), acts, BufferKind::Storage)?,
            partials: plan.add(
                format!("{name}.wgrad_partials"),
                Self::partials_bytes(layout, capacity, reduce).max(256),
                BufferKind::Storage,
            )?,
        })
    }

    /// [`Mlp::plan`] for an inference network ([`Mlp::inference`]): the gradient buffers are
    /// 256-byte placeholders that nothing binds.
    pub fn plan_inference(plan: &mut MemoryPlan, name: &str, layout: &MlpLayout, capacity: u32) -> Result<MlpIds> {
        let capacity = Self::round_capacity(capacity);
        let io = u64::from(capacity) * u64::from(layout.shape.in_padded()) * F32;
        let acts = layout.act_floats(capacity) * F32;
        Ok(MlpIds {
            input: plan.add(format!("{name}.input"), io, BufferKind::Storage)?,
            d_input: plan.add(format!("{name}.d_input"), 256, BufferKind::Storage)?,
            acts: plan.add(format!("{name}.acts"), acts, BufferKind::Storage)?,
            act_grads: plan.add(format!("{name}.act_grads"), 256, BufferKind::Storage)?,
            partials: plan.add(format!("{name}.wgrad_partials"), 256, BufferKind::Storage)?,
        })
    }

    /// Binds both paths for training. `capacity` is the largest row count any recorded pass
    /// will use; `param_base` (floats) must be a multiple of 64. Starts on the per-layer path;
    /// call [`Mlp::choose_path`] to measure or force.
    pub fn new(
        ctx: &Arc<Context>,
        layout: MlpLayout,
        capacity: u32,
        param_base: u32,
        reduce: GradReduce,
        buffers: MlpBuffers,
    ) -> Result<Self> {
        Self::bind(ctx, layout, capacity, param_base, Some(reduce), buffers)
    }

    /// Binds the forward passes only (a render-only scene): the gradient buffers are not
    /// bound, and [`Mlp::record_backward`] is a call-order error.
    pub fn inference(
        ctx: &Arc<Context>,
        layout: MlpLayout,
        capacity: u32,
        param_base: u32,
        buffers: MlpBuffers,
    ) -> Result<Self> {
        Self::bind(ctx, layout, capacity, param_base, None, buffers)
    }

    /// `reduce` None: forward only.
    fn bind(
        ctx: &Arc<Context>,
        layout: MlpLayout,
        capacity: u32,
        param_base: u32,
        training: Option<GradReduce>,
        buffers: MlpBuffers,
    ) -> Result<Self> {
        let capacity = Self::round_capacity(capacity);
        let reduce = training.unwrap_or(GradReduce::Partials);
        if param_base % 64 != 0 {
            return Err(Error::Config(format!("MLP param_base {param_base} is not a multiple of 64 floats")));
        }
        if reduce == GradReduce::AtomicFloat && !ctx.caps().float32_atomic_add {
            return Err(Error::Unsupported(
                "float atomics requested for weight gradients (use atomic_cas or partials)".into(),
            ));
        }
        let io = u64::from(capacity) * u64::from(layout.shape.in_padded()) * F32;
        let acts = layout.act_floats(capacity) * F32;
        let params = u64::from(param_base + layout.param_floats) * F32;
        let need = [
            ("input", buffers.input, io),
            ("acts", buffers.acts, acts),
            ("params", buffers.params, params),
            ("d_input", buffers.d_input, io),
            ("act_grads", buffers.act_grads, acts),
            ("param_grads", buffers.param_grads, params),
            ("partials", buffers.partials, Self::partials_bytes(&layout, capacity, reduce)),
        ];
        let checked = if training.is_some() { need.len() } else { 3 };
        for (what, slice, bytes) in need.into_iter().take(checked) {
            if slice.range < bytes {
                return Err(Error::Config(format!("MLP buffer {what}: {} bytes bound, {bytes} needed", slice.range)));
            }
        }

        let block = |l: usize, width: u32| -> (u64, u64) {
            (layout.act_block_offset(capacity, l) * F32, u64::from(capacity) * u64::from(width) * F32)
        };
        let mut layers = Vec::with_capacity(layout.layers.len());
        for (li, l) in layout.layers.iter().enumerate() {
            let input = if li == 0 {
                buffers.input
            } else {
                let (o, r) = block(li - 1, l.n_in);
                buffers.acts.sub(o, r)
            };
            let (yo, yr) = block(li, l.n_out);
            let y = buffers.acts.sub(yo, yr);
            let w =
                buffers.params.sub(u64::from(param_base + l.weight_offset) * F32, u64::from(l.n_in * l.n_out) * F32);
            let forward = BoundKernel::new(
                ctx,
                ctx.pipeline(&mlp_layer_forward::DECL, &mlp_layer_forward::spec(l))?,
                &mlp_layer_forward::Bindings { x: input, y, w, params: buffers.params }.slices(),
                "mlp_layer_forward",
            )?;
            if training.is_none() {
                layers.push(Layer { forward, backward: None });
                continue;
            }
            let g = buffers.act_grads.sub(yo, yr);
            let dx = if li == 0 {
                buffers.d_input
            } else {
                let (o, r) = block(li - 1, l.n_in);
                buffers.act_grads.sub(o, r)
            };
            let backward = BoundKernel::new(
                ctx,
                ctx.pipeline(&mlp_layer_backward::DECL, &mlp_layer_backward::spec(l))?,
                &mlp_layer_backward::Bindings { y, grad: g, dx, w }.slices(),
                "mlp_layer_backward",
            )?;
            let target = if reduce == GradReduce::Partials { buffers.partials } else { buffers.param_grads };
            let wgrad_k = BoundKernel::new(
                ctx,
                ctx.pipeline(reduce.decl(), &wgrad::spec(l))?,
                &wgrad::Bindings { x: input, dz: g, target }.slices(),
                "mlp_weight_grad",
            )?;
            let reduce_k = if reduce == GradReduce::Partials {
                Some(BoundKernel::new(
                    ctx,
                    ctx.pipeline(&reduce_partials::DECL, &[reduce_partials::WG as i32])?,
                    &reduce_partials::Bindings { partials: buffers.partials, dst: buffers.param_grads }.slices(),
                    "reduce_partials",
                )?)
            } else {
                None
            };
            layers
                .push(Layer { forward, backward: Some(LayerBackward { backward, wgrad: wgrad_k, reduce: reduce_k }) });
        }
        let fused_spec = mlp_fused_forward::spec(&layout.shape);
        let fused_forward = BoundKernel::new(
            ctx,
            ctx.pipeline(&mlp_fused_forward::DECL, &fused_spec)?,
            &mlp_fused_forward::Bindings { x: buffers.input, acts: buffers.acts, params: buffers.params }.slices(),
            "mlp_fused_forward",
        )?;
        let fused_backward = match training {
            Some(_) => Some(BoundKernel::new(
                ctx,
                ctx.pipeline(&mlp_fused_backward::DECL, &fused_spec)?,
                &mlp_fused_backward::Bindings {
                    acts: buffers.acts,
                    grads: buffers.act_grads,
                    dx: buffers.d_input,
                    params: buffers.params,
                }
                .slices(),
                "mlp_fused_backward",
            )?),
            None => None,
        };
        Ok(Mlp {
            layout,
            capacity,
            param_base,
            reduce,
            path: MlpPath::PerLayer,
            layers,
            fused_forward,
            fused_backward,
            buffers,
        })
    }

    /// The layout.
    pub fn layout(&self) -> &MlpLayout {
        &self.layout
    }

    /// The path in use.
    pub fn path(&self) -> MlpPath {
        self.path
    }

    /// Uses `path` from now on (for programs recorded afterwards).
    pub fn set_path(&mut self, path: MlpPath) {
        self.path = path;
    }

    /// How weight gradients are combined.
    pub fn reduce(&self) -> GradReduce {
        self.reduce
    }

    /// Row capacity.
    pub fn capacity(&self) -> u32 {
        self.capacity
    }

    /// The buffers it was bound to.
    pub fn buffers(&self) -> &MlpBuffers {
        &self.buffers
    }

    /// Float offset of the output block in `acts` (rows x n_out_padded); dy goes to the same
    /// offset in `act_grads`.
    pub fn output_offset(&self) -> u64 {
        self.layout.act_block_offset(self.capacity, self.layout.layers.len() - 1)
    }

    fn check_rows(&self, rows: u32) -> Result<()> {
        if rows == 0 || rows > self.capacity {
            return Err(Error::Config(format!("MLP pass of {rows} rows; capacity is {}", self.capacity)));
        }
        Ok(())
    }

    /// Records the forward pass of `rows` rows on the current path.
    pub fn record_forward(&self, rec: &mut Recorder<'_>, rows: u32) -> Result<()> {
        self.record_forward_on(rec, rows, self.path)
    }

    /// Records the forward pass on a given path.
    pub fn record_forward_on(&self, rec: &mut Recorder<'_>, rows: u32, path: MlpPath) -> Result<()> {
        self.check_rows(rows)?;
        let groups = [kernels::groups_for(rows, mlp_layer_forward::WG), 1, 1];
        match path {
            MlpPath::PerLayer => {
                for (layer, l) in self.layers.iter().zip(&self.layout.layers) {
                    let push = mlp_layer_forward::Push { rows, bias_offset: self.param_base + l.bias_offset };
                    rec.dispatch(&layer.forward, push.bytes(), mlp_layer_forward::groups(l, rows))?;
                }
                Ok(())
            }
            MlpPath::Fused => {
                let push = mlp_fused_forward::Push { rows, capacity: self.capacity, param_base: self.param_base };
                rec.dispatch(&self.fused_forward, push.bytes(), groups)
            }
        }
    }

    /// Rows one workgroup of each dispatch of the forward pass covers, in recording order: what
    /// a kernel sizing [`Mlp::record_forward_indirect`]'s dispatches on the GPU divides by.
    pub fn forward_rows_per_group(&self) -> Vec<u32> {
        match self.path {
            MlpPath::PerLayer => self
                .layout
                .layers
                .iter()
                .map(|l| mlp_layer_forward::WG * mlp_layer_forward::rows_per_invocation(l))
                .collect(),
            MlpPath::Fused => vec![mlp_layer_forward::WG],
        }
    }

    /// Records the forward pass of however many rows a kernel before it counted: dispatch `i`
    /// takes its workgroup counts from `args[i]` (sized by [`Mlp::forward_rows_per_group`]).
    /// The rows past the count in the last workgroup are computed from whatever they hold and
    /// never read.
    pub fn record_forward_indirect(&self, rec: &mut Recorder<'_>, args: &[BufferSlice]) -> Result<()> {
        let rows = self.capacity;
        if args.len() != self.forward_rows_per_group().len() {
            return Err(Error::Config(format!("{} indirect arguments for the MLP's forward dispatches", args.len())));
        }
        match self.path {
            MlpPath::PerLayer => {
                for ((layer, l), &a) in self.layers.iter().zip(&self.layout.layers).zip(args) {
                    let push = mlp_layer_forward::Push { rows, bias_offset: self.param_base + l.bias_offset };
                    rec.dispatch_indirect(&layer.forward, push.bytes(), a)?;
                }
                Ok(())
            }
            MlpPath::Fused => {
                let push = mlp_fused_forward::Push { rows, capacity: self.capacity, param_base: self.param_base };
                rec.dispatch_indirect(&self.fused_forward, push.bytes(), args[0])
            }
        }
    }

    /// Records the backward pass: expects dy in the output block of `act_grads`, accumulates
    /// weight gradients into `param_grads`, and writes `d_input` when `write_dx`.
    pub fn record_backward(&self, rec: &mut Recorder<'_>, rows: u32, write_dx: bool) -> Result<()> {
        self.record_backward_on(rec, rows, write_dx, self.path)
    }

    /// Records the backward pass on a given path.
    pub fn record_backward_on(&self, rec: &mut Recorder<'_>, rows: u32, write_dx: bool, path: MlpPath) -> Result<()> {
        self.check_rows(rows)?;
        let inference = || Error::State("an inference MLP has no backward pass".into());
        let fused_backward = self.fused_backward.as_ref().ok_or_else(inference)?;
        let groups = [kernels::groups_for(rows, mlp_layer_backward::WG), 1, 1];
        match path {
            MlpPath::PerLayer => {
                for (li, layer) in self.layers.iter().enumerate().rev() {
                    let push = mlp_layer_backward::Push { rows, write_dx: u32::from(li > 0 || write_dx) };
                    let groups = mlp_layer_backward::groups(&self.layout.layers[li], rows);
                    rec.dispatch(&layer.backward.as_ref().ok_or_else(inference)?.backward, push.bytes(), groups)?;
                }
            }
            MlpPath::Fused => {
                let push = mlp_fused_backward::Push {
                    rows,
                    capacity: self.capacity,
                    param_base: self.param_base,
                    write_dx: u32::from(write_dx),
                };
                rec.dispatch(fused_backward, push.bytes(), groups)?;
            }
        }
        for (layer, l) in self.layers.iter().filter_map(|l| l.backward.as_ref()).zip(&self.layout.layers) {
            let count = l.param_count();
            let chunks = wgrad::chunks(rows);
            let push = match self.reduce {
                GradReduce::Partials => wgrad::Push { rows, target_offset: 0, chunk_stride: count },
                _ => wgrad::Push { rows, target_offset: self.param_base + l.weight_offset, chunk_stride: 0 },
            };
            rec.dispatch(&layer.wgrad, push.bytes(), wgrad::groups(l, rows))?;
            if let Some(r) = &layer.reduce {
                let push = reduce_partials::Push { count, chunks, dst_offset: self.param_base + l.weight_offset };
                rec.dispatch(r, push.bytes(), [kernels::groups_for(count, reduce_partials::WG), 1, 1])?;
            }
        }
        Ok(())
    }

    /// Picks the path: forced, or measured (forward + backward of `rows` rows, one warm-up and
    /// `repeats` timed runs per path, median GPU time). Measuring runs the network on whatever
    /// the buffers hold and leaves weight gradients accumulated in `param_grads`; call it before
    /// training starts and clear the gradients afterwards.
    pub fn choose_path(
        &mut self,
        ctx: &Arc<Context>,
        choice: PathChoice,
        rows: u32,
        repeats: usize,
    ) -> Result<PathMeasurement> {
        let rows = rows.min(self.capacity);
        if let PathChoice::Force(p) = choice {
            self.path = p;
            return Ok(PathMeasurement { rows, per_layer_ms: None, fused_ms: None, chosen: p });
        }
        let measure = |path: MlpPath| -> Result<f64> {
            let mut prog = Program::record(ctx, 64, true, |rec| {
                self.record_forward_on(rec, rows, path)?;
                self.record_backward_on(rec, rows, true, path)
            })?;
            prog.run()?;
            let mut times = Vec::with_capacity(repeats.max(1));
            for _ in 0..repeats.max(1) {
                let start = std::time::Instant::now();
                prog.run()?;
                times.push(prog.gpu_ms().unwrap_or_else(|| start.elapsed().as_secs_f64() * 1e3));
            }
            Ok(crate::stats::median(&mut times).unwrap_or(f64::INFINITY))
        };
        let per_layer = measure(MlpPath::PerLayer)?;
        let fused = measure(MlpPath::Fused)?;
        self.path = if fused < per_layer { MlpPath::Fused } else { MlpPath::PerLayer };
        Ok(PathMeasurement { rows, per_layer_ms: Some(per_layer), fused_ms: Some(fused), chosen: self.path })
    }
}
