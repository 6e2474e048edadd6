//! Rendering after the fit reuses one recorded program per fog scale: once a frame has been
//! rendered at a fog scale, rendering more frames at it creates no Vulkan object and allocates
//! no device memory. (Alone in its binary: the object counter is process-wide.)

use scatternerf::data::synthetic::{self, SyntheticConfig};
use scatternerf::fit::{fit, Control, FitConfig};
use scatternerf::gpu::{self, ContextOptions};
use scatternerf::model::{FieldConfig, HashGridConfig};
use scatternerf::render::render_frame;
use scatternerf::testing;

#[test]
fn rendering_more_frames_allocates_nothing() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let scene = synthetic::generate(&SyntheticConfig { width: 40, height: 24, frames: 4, ..Default::default() });
    let config = FitConfig {
        field: FieldConfig {
            grid: HashGridConfig { levels: 4, features: 2, log2_table: 12, base_resolution: 8, max_resolution: 64 },
            width: 16,
            ..Default::default()
        },
        rays_per_step: 128,
        samples_per_ray: 16,
        steps: 10,
        ..Default::default()
    };
    let mut gpu = fit(&ctx, &scene, &config, &mut |_| Control::Continue).unwrap().gpu;
    let first = render_frame(&mut gpu, &scene.frames[0], 0, 1.0).unwrap();
    let before = gpu::objects_created();
    let again = render_frame(&mut gpu, &scene.frames[0], 0, 1.0).unwrap();
    for i in 1..scene.frames.len() {
        render_frame(&mut gpu, &scene.frames[i], i, 1.0).unwrap();
    }
    assert_eq!(gpu::objects_created(), before, "rendering at a known fog scale created Vulkan objects");
    assert_eq!(first.foggy.data, again.foggy.data, "the reused program renders the same image");
    let dehazed = render_frame(&mut gpu, &scene.frames[1], 1, 0.0).unwrap();
    assert!(gpu::objects_created() > before, "a new fog scale records its program once");
    assert!(dehazed.foggy.is_finite());
    drop(gpu);
    testing::assert_no_validation_messages(&ctx);
}
