//! A capture larger than the fit's pixel limit is fitted downscaled, and every output comes
//! back at the size of the frames given (render::upsample), evaluated there; the compositing
//! space is decided from the data.

use std::path::PathBuf;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_scatternerf");

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("snf-cli-res-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn a_capture_fitted_downscaled_gets_its_outputs_at_the_input_resolution() {
    if scatternerf::testing::context(Default::default()).is_none() {
        return;
    }
    let dir = scratch("fit");
    let (scene, out) = (dir.join("scene"), dir.join("out"));
    // 97 x 61: not a multiple of the factor, so the last column and row have no fitted block.
    let (w, h, frames) = (97u32, 61u32, 8u32);
    let run = |args: &[&str]| {
        let o = Command::new(BIN).args(args).output().expect("run scatternerf");
        assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let (ws, hs, fs) = (w.to_string(), h.to_string(), frames.to_string());
    run(&["generate", scene.to_str().unwrap(), "--width", &ws, "--height", &hs, "--frames", &fs, "--seed", "4"]);
    // 47336 pixels in all, at most 12000 fitted: 1/2 (48 x 30 per frame).
    let log = run(&[
        "fit",
        scene.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--steps",
        "60",
        "--max-pixels",
        "12000",
    ]);
    assert!(log.contains("fitting at 1/2 resolution"), "{log}");
    let mut outputs = 0;
    for e in std::fs::read_dir(out.join("frames")).unwrap() {
        let p = e.unwrap().path();
        assert_eq!(image::image_dimensions(&p).unwrap(), (w, h), "{}", p.display());
        outputs += 1;
    }
    assert_eq!(outputs, frames * 7);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["fitted_downscale"], 2);
    // The compositing space is decided from the data by default; the generator mixes its fog in
    // linear radiance, and these 48x30 frames give too few votes to say so: linear either way.
    let why = report["color_space_reason"].as_str().unwrap();
    assert!(why.starts_with("auto: "), "{why}");
    assert_eq!(report["color_space"], "linear", "{why}");
    assert!(report["upsampling_s_per_frame"].as_f64().is_some_and(|s| s > 0.0));
    let eval = &report["evaluation"];
    let db = |k: &str| eval[k]["psnr"].as_f64().unwrap_or_else(|| panic!("{k}: {eval}"));
    let (dehazed, input, dcp) = (db("dehazed"), db("foggy_input"), db("dcp_baseline"));
    eprintln!("at the input resolution: dehazed {dehazed:.2} dB, input {input:.2}, DCP {dcp:.2}");
    assert!(dehazed > input + 2.0 && dehazed > dcp + 1.0, "dehazed {dehazed:.2} vs input {input:.2}, DCP {dcp:.2}");
    let mae = eval["depth_mae"].as_f64().unwrap();
    assert!(mae.is_finite() && mae < 5.0, "depth MAE {mae}");
    // The saved scene renders its cameras at the input size too, close to the fit's own renders.
    let rendered = dir.join("rendered");
    run(&["render", out.join("scene.snf").to_str().unwrap(), "--out", rendered.to_str().unwrap(), "--frame", "0"]);
    let stem = "frame_0000";
    let load = |p: PathBuf| image::open(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display())).to_rgb8();
    let again = load(rendered.join(format!("{stem}_foggy_k1.png")));
    let fitted = load(out.join("frames").join(format!("{stem}_foggy.png")));
    assert_eq!(again.dimensions(), (w, h));
    let se: f64 = again
        .as_raw()
        .iter()
        .zip(fitted.as_raw())
        .map(|(&a, &b)| ((f64::from(a) - f64::from(b)) / 255.0).powi(2))
        .sum();
    let psnr = -10.0 * (se / again.as_raw().len() as f64).log10();
    eprintln!("the saved scene renders {stem} at {w}x{h}, {psnr:.2} dB from the fit's render");
    assert!(psnr > 30.0, "the saved scene's render of {stem} is {psnr:.2} dB from the fit's");
    // A new pose renders at the input size as well.
    let pose = "1,0,0,0, 0,1,0,1.5, 0,0,1,0, 0,0,0,1";
    run(&["render", out.join("scene.snf").to_str().unwrap(), "--out", rendered.to_str().unwrap(), "--pose", pose]);
    assert_eq!(image::image_dimensions(rendered.join("pose_foggy_k1.png")).unwrap(), (w, h));
    let _ = std::fs::remove_dir_all(&dir);
}
