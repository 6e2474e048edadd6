//! A fitted scene saved to a file and loaded back renders bit-identical images; a corrupt,
//! truncated or foreign file is a clear error, never a crash.

use scatternerf::data::synthetic::{self, SyntheticConfig};
use scatternerf::fit::{fit, Control, FitConfig, SavedScene};
use scatternerf::gpu::ContextOptions;
use scatternerf::model::{FieldConfig, HashGridConfig};
use scatternerf::render::render_frame;
use scatternerf::testing;

#[test]
fn saved_scenes_reload_bit_identically_and_bad_files_are_errors() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let scene = synthetic::generate(&SyntheticConfig { width: 48, height: 32, frames: 5, ..Default::default() });
    let config = FitConfig {
        field: FieldConfig {
            grid: HashGridConfig { levels: 6, features: 2, log2_table: 12, base_resolution: 8, max_resolution: 128 },
            width: 16,
            ..Default::default()
        },
        rays_per_step: 128,
        samples_per_ray: 16,
        steps: 20,
        ..Default::default()
    };
    let fitted = fit(&ctx, &scene, &config, &mut |_| Control::Continue).unwrap();
    let mut gpu = fitted.gpu;
    let before = render_frame(&mut gpu, &scene.frames[1], 1, 0.5).unwrap();
    let saved = SavedScene::from_fit(&mut gpu, &scene).unwrap();
    drop(gpu);

    let dir = std::env::temp_dir().join(format!("snf-save-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("scene.snf");
    saved.save(&path).unwrap();
    let loaded = SavedScene::load(&path).unwrap();
    assert_eq!(loaded, saved);
    let (mut gpu2, cams) = loaded.to_gpu(&ctx, &[]).unwrap();
    let after = render_frame(&mut gpu2, &cams.frames[1], 1, 0.5).unwrap();
    assert_eq!(before.foggy.data, after.foggy.data, "foggy render differs after reload");
    assert_eq!(before.clear.data, after.clear.data);
    assert_eq!(before.depth, after.depth);
    assert_eq!(before.transmission, after.transmission);
    drop(gpu2);

    let bytes = std::fs::read(&path).unwrap();
    for (what, bad, says) in [
        ("truncated", bytes[..bytes.len() / 2].to_vec(), "checksum"),
        ("empty", Vec::new(), "too short"),
        (
            "one flipped bit",
            {
                let mut b = bytes.clone();
                b[bytes.len() / 3] ^= 0x10;
                b
            },
            "checksum",
        ),
        ("foreign", b"PNG\x0d\x0a\x1a\x0a not a scene at all".to_vec(), "bad magic"),
    ] {
        std::fs::write(&path, &bad).unwrap();
        let e = SavedScene::load(&path).expect_err(what).to_string();
        assert!(e.contains("scene.snf") && e.contains(says), "{what}: wanted {says:?} in: {e}");
    }
    let e = SavedScene::load(&dir.join("missing.snf")).expect_err("missing").to_string();
    assert!(e.contains("missing.snf") && e.contains("not found"), "{e}");
    testing::assert_no_validation_messages(&ctx);
}
