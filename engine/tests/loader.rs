//! The transforms.json loader on the synthetic scene written to disk, on instant-ngp- and
//! nerfstudio-style variants, and on every error path: each error names the file and field.

use scatternerf::data::synthetic::{self, SyntheticConfig};
use scatternerf::data::transforms::load;
use scatternerf::data::Split;
use serde_json::Value;
use std::path::{Path, PathBuf};

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("snf-loader-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn small() -> SyntheticConfig {
    SyntheticConfig { width: 40, height: 24, frames: 5, ..Default::default() }
}

fn edit(dir: &Path, f: impl FnOnce(&mut Value)) {
    let p = dir.join("transforms.json");
    let mut v: Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
}

fn load_err(dir: &Path) -> String {
    load(dir).expect_err("expected a load error").to_string()
}

#[test]
fn the_written_synthetic_scene_loads_back_exactly() {
    let dir = temp_dir("roundtrip");
    let cfg = small();
    let scene = synthetic::write(&cfg, &dir).unwrap();
    let mem = synthetic::generate(&cfg);
    assert_eq!(scene.frames.len(), 5);
    assert_eq!(scene.split(Split::Test).count(), 1);
    let truth = scene.fog_truth.clone().unwrap();
    assert_eq!(truth.sigma_p, 0.04);
    for (a, b) in scene.frames.iter().zip(&mem.frames) {
        assert_eq!(a.stem, b.stem);
        assert_eq!(a.pose, b.pose);
        assert!((a.intrinsics.fx - b.intrinsics.fx).abs() < 1e-9);
        for (x, y) in a.image.data.iter().zip(&b.image.data) {
            assert!((x - y).abs() <= 0.5 / 255.0 + 1e-6, "8-bit quantisation only");
        }
        let (da, db) = (a.depth.as_ref().unwrap(), b.depth.as_ref().unwrap());
        for (x, y) in da.iter().zip(db) {
            if *x > 0.0 {
                assert!((x - y).abs() <= 0.0005 + 1e-6, "millimetre quantisation only: {x} vs {y}");
            }
        }
        assert!(a.clear.is_some());
    }
}

#[test]
fn instant_ngp_and_nerfstudio_variants_load() {
    let dir = temp_dir("variants");
    synthetic::write(&small(), &dir).unwrap();
    // instant-ngp: camera_angle_x instead of fl_x, paths without extension, extra keys.
    edit(&dir, |v| {
        let fx = v["fl_x"].as_f64().unwrap();
        let w = v["w"].as_f64().unwrap();
        let o = v.as_object_mut().unwrap();
        for k in ["fl_x", "fl_y", "cx", "cy"] {
            o.remove(k);
        }
        o.insert("camera_angle_x".into(), (2.0 * (0.5 * w / fx).atan()).into());
        o.insert("aabb_scale".into(), 16.into());
        o.insert("scale".into(), 0.33.into());
        for f in o["frames"].as_array_mut().unwrap() {
            let p = f["file_path"].as_str().unwrap().trim_end_matches(".png").to_string();
            f["file_path"] = p.into();
            f["sharpness"] = 30.5.into();
            f.as_object_mut().unwrap().remove("split");
        }
    });
    let s = load(&dir).unwrap();
    assert_eq!(s.frames.len(), 5);
    assert!(s.frames.iter().all(|f| f.split == Split::Train), "fewer than 8 frames: no automatic test frame");
    let fx = synthetic::intrinsics(&small()).fx;
    assert!((s.frames[0].intrinsics.fx - fx).abs() < 1e-9);
    // nerfstudio: OPENCV with distortion and per-frame intrinsics overrides.
    edit(&dir, |v| {
        let o = v.as_object_mut().unwrap();
        o.insert("camera_model".into(), "OPENCV".into());
        o.insert("k1".into(), 0.05.into());
        o.insert("p2".into(), 0.001.into());
        o["frames"][1]["fl_x"] = 99.0.into();
        o["frames"][1]["fl_y"] = 98.0.into();
    });
    let s = load(&dir).unwrap();
    assert_eq!(s.frames[1].intrinsics.fx, 99.0);
    assert_eq!(s.frames[1].intrinsics.fy, 98.0);
    assert_eq!(s.frames[0].intrinsics.distortion.unwrap().k1, 0.05);
}

#[test]
fn bad_inputs_are_clear_errors_naming_file_and_field() {
    let dir = temp_dir("errors");
    synthetic::write(&small(), &dir).unwrap();
    let pristine = std::fs::read_to_string(dir.join("transforms.json")).unwrap();
    let reset = || std::fs::write(dir.join("transforms.json"), &pristine).unwrap();

    // A missing image skips its frame with a warning naming it; with none left it is an error.
    edit(&dir, |v| v["frames"][2]["file_path"] = "images/missing.png".into());
    let s = load(&dir).unwrap();
    assert_eq!(s.frames.len(), 4);
    let w = s.warnings.join("\n");
    assert!(
        w.contains("1 of 5 frames skipped") && w.contains("frames[2].file_path") && w.contains("missing.png"),
        "{w}"
    );
    edit(&dir, |v| {
        for f in v["frames"].as_array_mut().unwrap() {
            f["file_path"] = "images/gone.png".into();
        }
    });
    let e = load_err(&dir);
    assert!(e.contains("transforms.json") && e.contains("none of the 5 frames") && e.contains("gone.png"), "{e}");
    reset();

    edit(&dir, |v| v["frames"][1]["transform_matrix"][0][0] = 2.0.into());
    let e = load_err(&dir);
    assert!(e.contains("frames[1].transform_matrix") && e.contains("orthonormal"), "{e}");
    reset();

    edit(&dir, |v| v["frames"][0]["transform_matrix"][1][3] = "NaN".into());
    assert!(load_err(&dir).contains("non-finite"));
    reset();

    edit(&dir, |v| v["frames"][0]["transform_matrix"] = serde_json::json!([[1, 0, 0], [0, 1, 0]]));
    assert!(load_err(&dir).contains("4x4"));
    reset();

    edit(&dir, |v| v["w"] = 41.into());
    let e = load_err(&dir);
    assert!(e.contains("40x24") && e.contains("41"), "{e}");
    reset();

    edit(&dir, |v| v["frames"][3]["depth_file_path"] = "clear/frame_0003.png".into());
    let e = load_err(&dir);
    assert!(e.contains("frames[3].depth_file_path") && e.contains("single-channel"), "{e}");
    reset();

    scatternerf::data::image_io::save_gray16(&dir.join("depth/small.png"), 8, 8, &[0; 64]).unwrap();
    edit(&dir, |v| v["frames"][3]["depth_file_path"] = "depth/small.png".into());
    let e = load_err(&dir);
    assert!(e.contains("frames[3].depth_file_path") && e.contains("8x8") && e.contains("40x24"), "{e}");
    reset();

    edit(&dir, |v| v["frames"] = serde_json::json!([]));
    assert!(load_err(&dir).contains("no frames"));
    reset();

    edit(&dir, |v| v["frames"][4]["file_path"] = v["frames"][0]["file_path"].clone());
    assert!(load_err(&dir).contains("share the file stem"));
    reset();

    std::fs::write(dir.join("transforms.json"), "{ not json").unwrap();
    assert!(load_err(&dir).contains("not a valid transforms.json"));
    let e = load(&dir.join("nowhere")).err().unwrap().to_string();
    assert!(e.contains("nowhere") && e.contains("not found"), "{e}");
}

/// A PNG of a few dozen bytes whose header declares `w` x `h` (a decompression bomb's shape:
/// its IDAT is a stub, so only a decoder that trusts the header before checking it allocates).
fn png_declaring(w: u32, h: u32) -> Vec<u8> {
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut chunk = |kind: &[u8], data: &[u8]| {
        out.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let mut body = kind.to_vec();
        body.extend_from_slice(data);
        out.extend_from_slice(&body);
        out.extend_from_slice(&scatternerf::testing::png_crc32(&body).to_be_bytes());
    };
    let mut ihdr = Vec::new();
    ihdr.extend_from_slice(&w.to_be_bytes());
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    chunk(b"IHDR", &ihdr);
    chunk(b"IDAT", &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01]);
    chunk(b"IEND", &[]);
    out
}

#[test]
fn hostile_inputs_are_refused_before_they_cost_anything_and_errors_name_the_key() {
    let dir = temp_dir("hostile");
    synthetic::write(&small(), &dir).unwrap();
    let tf = dir.join("transforms.json");
    let pristine = std::fs::read_to_string(&tf).unwrap();
    let reset = || std::fs::write(&tf, &pristine).unwrap();
    let fails = |edit_it: &dyn Fn(&mut Value), wants: &[&str]| {
        edit(&dir, |v| edit_it(v));
        let e = load_err(&dir);
        for w in wants {
            assert!(e.contains(w), "wanted {w:?} in: {e}");
        }
        reset();
    };
    // Wrong JSON types name their key.
    fails(&|v| v["fl_x"] = "abc".into(), &["fl_x", "expected a number"]);
    fails(&|v| v["frames"][2]["transform_matrix"] = 3.into(), &["frames[2].transform_matrix", "4x4"]);
    fails(&|v| v["frames"][1]["file_path"] = 7.into(), &["frames[1].file_path", "expected a string"]);
    fails(&|v| v["frames"] = "x".into(), &["frames", "array"]);
    // Values that would load "successfully" into nonsense.
    fails(&|v| v["fl_x"] = 1e308.into(), &["fl_x"]);
    fails(&|v| v["frames"][2]["fl_x"] = (-5.0).into(), &["frames[2].fl_x"]);
    fails(
        &|v| {
            let o = v.as_object_mut().unwrap();
            o.remove("fl_x");
            o.remove("fl_y");
            o.insert("camera_angle_x".into(), std::f64::consts::PI.into());
        },
        &["camera_angle_x", "(0, pi)"],
    );
    fails(&|v| v["k1"] = 1e308.into(), &["k1"]);
    fails(&|v| v["frames"][0]["transform_matrix"][0][3] = 1e30.into(), &["frames[0].transform_matrix", "translation"]);
    for scale in [5e33, 1e-300, 0.0, -1.0] {
        fails(&|v| v["depth_unit_scale_factor"] = scale.into(), &["depth_unit_scale_factor"]);
    }
    // A directory, a FIFO and a device where files belong.
    std::fs::create_dir_all(dir.join("images/adir.png")).unwrap();
    fails(&|v| v["frames"][1]["file_path"] = "images/adir.png".into(), &["frames[1].file_path", "directory"]);
    let fifo = dir.join("images/fifo.png");
    assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    fails(&|v| v["frames"][1]["file_path"] = "images/fifo.png".into(), &["frames[1].file_path", "not a regular file"]);
    fails(
        &|v| v["frames"][1]["depth_file_path"] = "/dev/zero".into(),
        &["frames[1].depth_file_path", "not a regular file"],
    );
    let fifo_json = dir.join("fifo.json");
    assert!(std::process::Command::new("mkfifo").arg(&fifo_json).status().unwrap().success());
    let e = load(&fifo_json).err().unwrap().to_string();
    assert!(e.contains("not a regular file"), "{e}");
    let e = load(Path::new("/dev/zero")).err().unwrap().to_string();
    assert!(e.contains("not a regular file"), "{e}");
    let empty = temp_dir("hostile-empty");
    let e = load(&empty).err().unwrap().to_string();
    assert!(e.contains("no transforms.json"), "{e}");
    // Decompression bombs: the header is read and checked before anything is decoded.
    for (name, w, h, wants) in [
        ("bomb18k.png", 18000, 18000, "each side"),
        ("bomb15k.png", 15000, 15000, "pixels allowed"),
        ("big.png", 4000, 4000, "w/h say"),
    ] {
        std::fs::write(dir.join("images").join(name), png_declaring(w, h)).unwrap();
        fails(&|v| v["frames"][2]["file_path"] = format!("images/{name}").into(), &["frames[2]", wants]);
        fails(&|v| v["frames"][2]["clear_file_path"] = format!("images/{name}").into(), &["frames[2].clear_file_path"]);
    }
    // 8-bit depth would be rescaled by 257 (or read in 0..255 steps): refused, saying so.
    let d8 = image::GrayImage::from_pixel(40, 24, image::Luma([30u8]));
    d8.save(dir.join("depth/eight.png")).unwrap();
    fails(&|v| v["frames"][3]["depth_file_path"] = "depth/eight.png".into(), &["frames[3].depth_file_path", "8-bit"]);
    // A byte-order mark (Windows tools write one) is not an error.
    let mut bom = b"\xef\xbb\xbf".to_vec();
    bom.extend_from_slice(pristine.as_bytes());
    std::fs::write(&tf, bom).unwrap();
    assert_eq!(load(&dir).unwrap().frames.len(), 5);
    reset();
    // Ground truth is optional metadata: one this engine cannot read is a warning, not a failure.
    edit(&dir, |v| v["fog_ground_truth"] = serde_json::json!({"sigma_p": null, "field": {"grid": 4}}));
    let s = load(&dir).unwrap();
    assert!(s.fog_truth.is_none() && s.warnings.iter().any(|w| w.contains("fog_ground_truth")), "{:?}", s.warnings);
}

/// The layouts other tools publish, written from our own synthetic scene (no copied data):
/// instant-ngp on Windows (CRLF, `./` and `.\` paths, frames out of order, zero k3/k4, `is_fisheye:
/// false`, aabb_scale 32, w/h as floats, a `sharpness` per frame, no split) and nerfstudio's
/// ns-process-data (`camera_model: OPENCV`, per-frame intrinsics only, depth files, extra
/// keys). Each loads, and fits a few steps where a device exists.
#[test]
fn published_layouts_load_and_fit_a_few_steps() {
    let dir = temp_dir("published");
    synthetic::write(&small(), &dir).unwrap();
    let tf = dir.join("transforms.json");
    let pristine: Value = serde_json::from_str(&std::fs::read_to_string(&tf).unwrap()).unwrap();
    let mut ngp = pristine.clone();
    {
        let o = ngp.as_object_mut().unwrap();
        o.insert("aabb_scale".into(), 32.into());
        o.insert("k3".into(), 0.0.into());
        o.insert("k4".into(), 0.0.into());
        o.insert("is_fisheye".into(), false.into());
        o.insert("w".into(), 40.0.into());
        o.insert("h".into(), 24.0.into());
        let frames = o["frames"].as_array_mut().unwrap();
        frames.reverse();
        for (i, f) in frames.iter_mut().enumerate() {
            let f = f.as_object_mut().unwrap();
            f.remove("split");
            // colmap2nerf on Windows writes its relative paths with backslashes.
            let rel = f["file_path"].as_str().unwrap();
            let p = if i % 2 == 0 { format!("./{rel}") } else { format!(".\\{}", rel.replace('/', "\\")) };
            f.insert("file_path".into(), p.into());
            f.insert("sharpness".into(), (30.0 + i as f64).into());
        }
    }
    let mut ns = pristine.clone();
    {
        let o = ns.as_object_mut().unwrap();
        let global: Vec<(String, Value)> = ["fl_x", "fl_y", "cx", "cy", "w", "h"]
            .iter()
            .filter_map(|k| o.remove(*k).map(|v| (k.to_string(), v)))
            .collect();
        o.insert("camera_model".into(), "OPENCV".into());
        o.insert("applied_transform".into(), serde_json::json!([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]));
        for f in o["frames"].as_array_mut().unwrap() {
            let f = f.as_object_mut().unwrap();
            for (k, v) in &global {
                f.insert(k.clone(), v.clone());
            }
            f.insert("colmap_im_id".into(), 3.into());
            f.insert("mask_path".into(), "masks/mask.png".into());
        }
    }
    // A drone survey as Blender-style writers publish it: `camera_angle_x` alone (the size
    // from the images), JPEGs named `./images/NAME.JPG`, no depth, world up +Z with the cameras
    // 400 units up (the street turned rigidly: the frames still agree with their poses).
    let mut drone = pristine.clone();
    let fx0 = pristine["fl_x"].as_f64().unwrap();
    {
        let o = drone.as_object_mut().unwrap();
        for k in ["fl_x", "fl_y", "cx", "cy", "w", "h"] {
            o.remove(k);
        }
        o.insert("camera_angle_x".into(), (2.0 * (20.0 / fx0).atan()).into());
        for f in o["frames"].as_array_mut().unwrap() {
            let f = f.as_object_mut().unwrap();
            f.remove("depth_file_path");
            let png = dir.join(f["file_path"].as_str().unwrap());
            let stem = png.file_stem().unwrap().to_str().unwrap().to_string();
            image::open(&png)
                .unwrap()
                .to_rgb8()
                .save_with_format(dir.join(format!("images/{stem}.JPG")), image::ImageFormat::Jpeg)
                .unwrap();
            f.insert("file_path".into(), format!("./images/{stem}.JPG").into());
            // (x, y, z) -> (x, -z, y + 400): a rotation about x and a lift.
            let m: Vec<Vec<f64>> = serde_json::from_value(f["transform_matrix"].clone()).unwrap();
            let turned = vec![m[0].clone(), m[2].iter().map(|v| -v).collect(), m[1].clone(), m[3].clone()];
            let mut turned = turned;
            turned[2][3] += 400.0;
            f.insert("transform_matrix".into(), serde_json::to_value(turned).unwrap());
        }
    }
    let ctx = scatternerf::testing::context(Default::default());
    for (name, v, crlf) in
        [("instant-ngp (Windows)", &ngp, true), ("nerfstudio", &ns, false), ("drone survey", &drone, false)]
    {
        let mut text = serde_json::to_string_pretty(v).unwrap();
        if crlf {
            text = text.replace('\n', "\r\n");
        }
        std::fs::write(&tf, text).unwrap();
        let scene = load(&dir).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(scene.frames.len(), 5, "{name}");
        // Masks are not applied, and the loader says so rather than fit the masked pixels silently.
        let masked = scene.warnings.iter().any(|w| w.contains("5 frames give a mask_path, and masks are not applied"));
        assert_eq!(masked, std::ptr::eq(v, &ns), "{name}: {:?}", scene.warnings);
        let with_depth = !std::ptr::eq(v, &drone);
        assert!(scene.frames.iter().all(|f| f.depth.is_some() == with_depth), "{name}: depth files");
        for f in &scene.frames {
            let i = &f.intrinsics;
            assert!((i.width, i.height) == (40, 24) && (i.fx / fx0 - 1.0).abs() < 1e-9, "{name}: {i:?}");
        }
        let Some(ctx) = &ctx else { continue };
        let config = scatternerf::fit::FitConfig {
            field: scatternerf::model::FieldConfig {
                grid: scatternerf::model::HashGridConfig {
                    levels: 4,
                    features: 2,
                    log2_table: 12,
                    base_resolution: 8,
                    max_resolution: 64,
                },
                width: 16,
                ..Default::default()
            },
            rays_per_step: 128,
            samples_per_ray: 16,
            ..Default::default()
        };
        use scatternerf::fit::{BudgetPolicy, Control, Medium, Session};
        let mut s = Session::from_scene(ctx, scene, &config, Medium::Auto, BudgetPolicy::Exact).unwrap();
        let end = s.fit(Some(5), 0.0, &mut |_| Control::Continue).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(end.last.step == 5 && end.last.loss.is_finite(), "{name}: {:?}", end.last);
    }
    if let Some(ctx) = &ctx {
        scatternerf::testing::assert_no_validation_messages(ctx);
    }
    // Lenses this camera model cannot represent are refused, naming the key: also camera
    // models without distortion terms (a nerfstudio 360 capture writes EQUIRECTANGULAR with
    // fl_x = h, cx = w / 2, which was read as a pinhole).
    for (key, value, wants) in [
        ("k3", Value::from(0.01), "k3"),
        ("is_fisheye", Value::from(true), "fisheye"),
        ("camera_model", Value::from("EQUIRECTANGULAR"), "camera_model"),
        ("camera_model", Value::from("OPENCV_FISHEYE"), "OPENCV_FISHEYE cameras are not supported"),
    ] {
        let mut v = pristine.clone();
        v[key] = value;
        std::fs::write(&tf, serde_json::to_string(&v).unwrap()).unwrap();
        let e = load_err(&dir);
        assert!(e.contains(wants), "{key}: {e}");
    }
    // The perspective models COLMAP and nerfstudio name load, in any case.
    for model in ["PINHOLE", "simple_pinhole", "SIMPLE_RADIAL", "RADIAL", "OPENCV"] {
        let mut v = pristine.clone();
        v["camera_model"] = Value::from(model);
        std::fs::write(&tf, serde_json::to_string(&v).unwrap()).unwrap();
        load(&dir).unwrap_or_else(|e| panic!("{model}: {e}"));
    }
}
