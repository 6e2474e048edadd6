//! The recorded copies of a buffer through a smaller staging buffer: a round trip returns the
//! bytes, a shorter upload zeroes the rest of the last chunk it reaches and leaves the chunks
//! after it, and neither direction creates a Vulkan object. Alone in its test binary because
//! the object counter is process-wide.

use scatternerf::gpu::{self, Arena, BufferKind, ContextOptions, MemoryPlan, Transfer};
use scatternerf::rng::Lcg;
use scatternerf::testing;

#[test]
fn recorded_transfers_round_trip_in_chunks_and_create_nothing() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let mut plan = MemoryPlan::new();
    let target = plan.add("target", 10_000, BufferKind::Storage).unwrap();
    let staging = plan.add("staging", 4096, BufferKind::Staging).unwrap();
    let mut arena = Arena::new(&ctx, plan, 1 << 20).unwrap();
    let range = arena.slice(target).range as usize;
    let mut t = Transfer::record(&ctx, &arena, staging, arena.slice(target)).unwrap();
    let before = gpu::objects_created();
    let mut rng = Lcg(9);
    let data: Vec<u8> = (0..range).map(|_| (rng.next_signed().abs() * 255.0) as u8).collect();
    t.upload(&mut arena, &data).unwrap();
    let mut back = vec![0u8; range];
    t.download(&mut arena, &mut back).unwrap();
    assert_eq!(back, data, "a round trip through three chunks of the staging buffer");
    // 5000 bytes reach into the second chunk (4096..8192): its rest is zeroed, the third kept.
    t.upload(&mut arena, &[0xAB; 5000]).unwrap();
    t.download(&mut arena, &mut back).unwrap();
    assert!(back[..5000].iter().all(|&b| b == 0xAB));
    assert!(back[5000..8192].iter().all(|&b| b == 0), "the rest of the last chunk written is zeroed");
    assert_eq!(back[8192..], data[8192..], "the chunks after the data are left as they were");
    let mut short = vec![0u8; 100];
    t.download(&mut arena, &mut short).unwrap();
    assert_eq!(short, back[..100]);
    assert!(t.upload(&mut arena, &vec![0; range + 1]).is_err(), "more than the buffer holds is refused");
    assert_eq!(gpu::objects_created(), before, "the recorded transfers created Vulkan objects");
    drop(t);
    drop(arena);
    testing::assert_no_validation_messages(&ctx);
}
