//! After creation, training allocates nothing: many steps (forward, backward, AdamW) per
//! submit, submitted repeatedly, leave both the host heap (a counting global allocator) and
//! the count of Vulkan objects and device allocations unchanged.

use scatternerf::gpu::{self, ContextOptions, Program};
use scatternerf::kernels::mlp_weight_grad::GradReduce;
use scatternerf::model::{Activation, MlpShape};
use scatternerf::network::{AdamConfig, MlpPath};
use scatternerf::testing::{self, Lcg, MlpFixture};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;
static HOST_ALLOCS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator, only counting.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        HOST_ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        HOST_ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

#[test]
fn training_steps_allocate_nothing_after_creation() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let shape = MlpShape { n_in: 16, width: 32, hidden: 2, n_out: 4, output: Activation::Sigmoid };
    for path in [MlpPath::PerLayer, MlpPath::Fused] {
        let mut fx = MlpFixture::new(&ctx, shape, 512, GradReduce::Partials, AdamConfig::default()).unwrap();
        fx.randomize_params(&mut Lcg(2)).unwrap();
        fx.upload_input(&vec![0.5; 512 * 16]).unwrap();
        fx.mlp.set_path(path);
        const STEPS: usize = 10;
        let mut prog = Program::record(&ctx, 64 * STEPS as u32, true, |r| {
            for _ in 0..STEPS {
                fx.mlp.record_forward(r, 512)?;
                fx.mlp.record_backward(r, 512, false)?;
                fx.adam.record_step(r)?;
            }
            Ok(())
        })
        .unwrap();
        prog.run().unwrap();

        let (host0, dev0) = (HOST_ALLOCS.load(Ordering::Relaxed), gpu::objects_created());
        for _ in 0..5 {
            prog.run().unwrap();
        }
        let (host1, dev1) = (HOST_ALLOCS.load(Ordering::Relaxed), gpu::objects_created());
        assert_eq!(dev1, dev0, "{path:?}: Vulkan objects or device memory allocated while training");
        assert_eq!(host1, host0, "{path:?}: host heap allocations while training");
        let s = fx.download_state().unwrap();
        assert_eq!(s.step as usize, 6 * STEPS, "{path:?}: every step applied");
    }
    testing::assert_no_validation_messages(&ctx);
}
