//! After creation, the real fitting loop allocates nothing: once a session has fitted (its
//! training programs are recorded), further fit calls create no Vulkan object, allocate no
//! device memory and make no host allocation (a counting global allocator). Alone in its
//! binary: the counters are process-wide.

use scatternerf::data::synthetic::{self, FogModel, SyntheticConfig};
use scatternerf::fit::{BudgetPolicy, Control, FitConfig, Medium, Session};
use scatternerf::gpu::{self, ContextOptions};
use scatternerf::model::{FieldConfig, HashGridConfig, MediumKind};
use scatternerf::testing;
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
static ALLOCATOR: Counting = Counting;

#[test]
fn fitting_on_allocates_nothing_anywhere() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let scene = synthetic::generate(&SyntheticConfig {
        width: 32,
        height: 20,
        frames: 4,
        fog: FogModel::Homogeneous { sigma_p: 0.04 },
        ..Default::default()
    });
    let config = FitConfig {
        field: FieldConfig {
            grid: HashGridConfig { levels: 4, features: 2, log2_table: 12, base_resolution: 8, max_resolution: 64 },
            width: 16,
            ..Default::default()
        },
        rays_per_step: 128,
        samples_per_ray: 16,
        ..Default::default()
    };
    let fixed = Medium::Fixed(MediumKind::Homogeneous);
    let mut s = Session::from_scene(&ctx, scene, &config, fixed, BudgetPolicy::Exact).unwrap();
    s.fit(Some(10), 0.0, &mut |_| Control::Continue).unwrap();
    let (objects, host) = (gpu::objects_created(), HOST_ALLOCS.load(Ordering::SeqCst));
    let device = s.memory_plan().total_bytes();
    let mut submits = 0;
    // 23 steps: two full submits and three single steps (both programs run).
    let end = s
        .fit(Some(23), 0.0, &mut |_| {
            submits += 1;
            Control::Continue
        })
        .unwrap();
    let host_after = HOST_ALLOCS.load(Ordering::SeqCst);
    assert_eq!((end.last.step, submits), (33, 5));
    assert_eq!(gpu::objects_created(), objects, "Vulkan objects created while fitting");
    assert_eq!(s.memory_plan().total_bytes(), device);
    assert_eq!(host_after, host, "host allocations while fitting");
    drop(s);
    testing::assert_no_validation_messages(&ctx);
}
