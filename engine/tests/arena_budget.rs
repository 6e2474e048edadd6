//! A plan over budget is refused before anything is allocated. Alone in its test binary
//! because the object counter is process-wide and other tests would create objects meanwhile.

use scatternerf::gpu::{Arena, BufferKind, ContextOptions, MemoryPlan};
use scatternerf::testing;

#[test]
fn an_arena_over_budget_fails_before_allocating_anything() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let mut plan = MemoryPlan::new();
    plan.add("scene.small", 4096, BufferKind::Storage).unwrap();
    plan.add("scene.samples", 8 << 20, BufferKind::Storage).unwrap();
    let before = scatternerf::gpu::objects_created();
    let err = Arena::new(&ctx, plan.clone(), 1 << 20).err().expect("over budget must fail").to_string();
    assert!(err.contains("scene.samples") && err.contains("budget"), "{err}");
    assert_eq!(scatternerf::gpu::objects_created(), before, "nothing may be allocated when the plan is refused");
    let arena = Arena::new(&ctx, plan, 16 << 20).unwrap();
    assert_eq!(arena.plan().total_bytes(), 4096 + (8 << 20));
    assert!(arena.plan().to_string().contains("scene.samples"));
    testing::assert_no_validation_messages(&ctx);
}
