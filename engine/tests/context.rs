//! The context: device choice by name and index, clear errors for devices that do not exist,
//! and validation messages actually counted (so "zero validation errors" means something).

use scatternerf::gpu::{list_devices, Arena, BufferKind, Context, ContextOptions, DeviceSelector, MemoryPlan, Program};
use scatternerf::testing;

#[test]
fn devices_can_be_chosen_by_name_and_index_and_a_wrong_name_is_a_clear_error() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let devices = list_devices().unwrap();
    assert!(!devices.is_empty());
    let name = ctx.info().name.clone();
    let by_name = Context::new(&ContextOptions {
        device: DeviceSelector::Name(name[..4].to_uppercase()),
        quiet: true,
        ..Default::default()
    })
    .unwrap();
    assert!(by_name.info().name.starts_with(&name[..4]));
    let by_index = Context::new(&ContextOptions {
        device: DeviceSelector::Index(ctx.info().index),
        quiet: true,
        ..Default::default()
    })
    .unwrap();
    assert_eq!(by_index.info().name, name);
    let err = Context::new(&ContextOptions {
        device: DeviceSelector::Name("no-such-gpu".into()),
        quiet: true,
        ..Default::default()
    })
    .err()
    .expect("a device that does not exist must be an error")
    .to_string();
    assert!(err.contains("no-such-gpu") && err.contains(&name), "{err}");
    assert!(ctx.describe().contains(&name));
}

#[test]
fn the_validation_layer_reports_misuse_and_the_counter_sees_it() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let mut plan = MemoryPlan::new();
    let id = plan.add("probe", 1024, BufferKind::Storage).unwrap();
    let arena = Arena::new(&ctx, plan, 1 << 20).unwrap();
    // vkCmdFillBuffer requires a 4-byte aligned offset: this is a deliberate API misuse.
    let bad = arena.slice(id).sub(2, 16);
    let before = ctx.validation().unwrap().errors();
    // Recording reports the misuse; the program is never submitted.
    let p = Program::record(&ctx, 1, false, |r| r.fill(bad, 0, "misaligned fill")).unwrap();
    drop(p);
    assert!(ctx.validation().unwrap().errors() > before, "the misaligned fill was not reported");
}
