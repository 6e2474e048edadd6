//! Fuzz-style test of every loader a user's files reach: transforms.json, frame images, depth
//! PNGs and saved scenes (.snf), driven by generated mutations (structured: hostile values at
//! every key the loaders read, forged saved scenes with a recomputed checksum; and raw: byte
//! flips, truncations, insertions, forged PNG headers). Each case must end in Ok or a clear
//! error: no panic, no abort (an abort ends this process and fails the test), no hang (a time
//! limit per case), and no file written by a loader. CPU only; runs in well under a minute.

use scatternerf::data::camera::{check_intrinsics, Intrinsics};
use scatternerf::data::files::safe_stem;
use scatternerf::data::synthetic::{self, SyntheticConfig};
use scatternerf::data::transforms::{load, NUMBER_KEYS, STRING_KEYS};
use scatternerf::fit::{FitConfig, Normalization, SavedCamera, SavedHeader, SavedScene, Snapshot};
use scatternerf::model::HashGridConfig;
use scatternerf::rng::Lcg;
use serde_json::{json, Value};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The slowest a single case may be before it counts as a hang.
const CASE_LIMIT: Duration = Duration::from_secs(5);

struct Rng(Lcg);

impl Rng {
    fn below(&mut self, n: usize) -> usize {
        ((self.0.next_signed() * 0.5 + 0.5) * n as f64) as usize % n.max(1)
    }
    fn pick<'a, T>(&mut self, v: &'a [T]) -> &'a T {
        &v[self.below(v.len())]
    }
}

/// Counts of what the cases ended in.
#[derive(Default, Debug)]
struct Tally {
    cases: usize,
    ok: usize,
    errors: usize,
}

impl Tally {
    /// Runs one case; a panic or a case over [`CASE_LIMIT`] fails the test, naming the case.
    fn run<T, E: std::fmt::Display>(&mut self, what: &str, case: impl FnOnce() -> Result<T, E>) -> Option<T> {
        let t = Instant::now();
        let r = catch_unwind(AssertUnwindSafe(case)).unwrap_or_else(|_| panic!("{what}: the loader panicked"));
        assert!(t.elapsed() < CASE_LIMIT, "{what}: took {:?}", t.elapsed());
        self.cases += 1;
        match r {
            Ok(v) => {
                self.ok += 1;
                Some(v)
            }
            Err(e) => {
                assert!(!e.to_string().is_empty(), "{what}: an empty error message");
                self.errors += 1;
                None
            }
        }
    }
}

fn hostile_values() -> Vec<Value> {
    vec![
        json!(1e308),
        json!(-1e308),
        json!(0),
        json!(-0.0),
        json!(-1),
        json!(1e-300),
        json!(5e33),
        json!(1e20),
        json!(u64::MAX),
        json!(i64::MIN),
        json!(std::f64::consts::PI),
        json!(100000),
        json!("NaN"),
        json!("Infinity"),
        json!("abc"),
        json!(""),
        json!("../../escape"),
        json!("/dev/zero"),
        json!("images"),
        json!("x".repeat(5000)),
        Value::Null,
        json!(true),
        json!([]),
        json!([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]),
        json!({}),
        json!({"sigma_p": null}),
    ]
}

/// Every key the loader reads, at the top level or in a frame.
fn keys() -> Vec<&'static str> {
    let mut k: Vec<&str> = NUMBER_KEYS.iter().chain(&STRING_KEYS).copied().collect();
    k.extend(["fog_ground_truth", "frames", "transform_matrix"]);
    k
}

/// Mutates raw bytes: flips, truncation, insertion, duplication of a span.
fn mutate_bytes(rng: &mut Rng, b: &[u8]) -> Vec<u8> {
    let mut v = b.to_vec();
    for _ in 0..1 + rng.below(4) {
        match rng.below(5) {
            0 if !v.is_empty() => {
                let i = rng.below(v.len());
                v[i] ^= 1 << rng.below(8);
            }
            1 => v.truncate(rng.below(v.len() + 1)),
            2 => {
                let i = rng.below(v.len() + 1);
                let junk: Vec<u8> = (0..1 + rng.below(16)).map(|_| rng.below(256) as u8).collect();
                v.splice(i..i, junk);
            }
            3 if v.len() > 8 => {
                let (a, n) = (rng.below(v.len() - 4), 1 + rng.below(32));
                let span: Vec<u8> = v[a..(a + n).min(v.len())].to_vec();
                let at = rng.below(v.len());
                v.splice(at..at, span);
            }
            _ if !v.is_empty() => {
                let i = rng.below(v.len());
                v[i] = *rng.pick(b"{}[]\",:0-9eE.\\ \n");
            }
            _ => {}
        }
    }
    v
}

/// A PNG whose IHDR declares another size (checksum recomputed, so the decoder believes it).
fn forge_png_size(png: &[u8], w: u32, h: u32) -> Vec<u8> {
    let mut v = png.to_vec();
    if v.len() < 33 {
        return v;
    }
    v[16..20].copy_from_slice(&w.to_be_bytes());
    v[20..24].copy_from_slice(&h.to_be_bytes());
    let crc = scatternerf::testing::png_crc32(&v[12..29]);
    v[29..33].copy_from_slice(&crc.to_be_bytes());
    v
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("snf-fuzz-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Every file under `dir`, with its length (a loader must not write any).
fn listing(dir: &Path) -> Vec<(PathBuf, u64)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((p.clone(), std::fs::metadata(&p).map(|m| m.len()).unwrap_or(0)));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn every_loader_survives_ten_thousand_mutations() {
    let dir = scratch("loaders");
    let cfg = SyntheticConfig { width: 16, height: 10, frames: 3, ..Default::default() };
    synthetic::write(&cfg, &dir).unwrap();
    let tf = dir.join("transforms.json");
    let pristine_json: Value = serde_json::from_str(&std::fs::read_to_string(&tf).unwrap()).unwrap();
    let pristine_text = serde_json::to_string(&pristine_json).unwrap();
    let image_path = dir.join("images/frame_0000.png");
    let depth_path = dir.join("depth/frame_0000.png");
    let (image, depth) = (std::fs::read(&image_path).unwrap(), std::fs::read(&depth_path).unwrap());
    let mut rng = Rng(Lcg(0xf022));
    let values = hostile_values();
    let keys = keys();
    let mut counts = Vec::new();

    // transforms.json: hostile values at the keys the loader reads, deleted keys, raw bytes.
    let mut t = Tally::default();
    for case in 0..4000 {
        let text = if case % 4 == 3 {
            mutate_bytes(&mut rng, pristine_text.as_bytes())
        } else {
            let mut v = pristine_json.clone();
            for _ in 0..1 + rng.below(3) {
                let frames = v["frames"].as_array().map_or(0, |f| f.len());
                let top = rng.below(2) == 0 || frames == 0;
                let key = *rng.pick(&keys);
                let target = if top {
                    &mut v
                } else {
                    let i = rng.below(frames);
                    &mut v["frames"][i]
                };
                if let Some(o) = target.as_object_mut() {
                    if rng.below(5) == 0 {
                        o.remove(key);
                    } else {
                        o.insert(key.into(), rng.pick(&values).clone());
                    }
                }
            }
            serde_json::to_vec(&v).unwrap()
        };
        std::fs::write(&tf, &text).unwrap();
        t.run(&format!("transforms.json case {case}"), || load(&dir));
    }
    std::fs::write(&tf, &pristine_text).unwrap();
    counts.push(("transforms.json", t));

    // Frame images and depth PNGs: raw mutations and forged header sizes.
    for (name, path, bytes) in [("image", &image_path, &image), ("depth", &depth_path, &depth)] {
        let mut t = Tally::default();
        for case in 0..2000 {
            let b = match case % 3 {
                0 => {
                    let sizes = [0, 1, 16, 10, 15000, 18000, 65535, 1 << 30, u32::MAX];
                    forge_png_size(bytes, *rng.pick(&sizes), *rng.pick(&sizes))
                }
                _ => mutate_bytes(&mut rng, bytes),
            };
            std::fs::write(path, &b).unwrap();
            t.run(&format!("{name} case {case}"), || load(&dir));
        }
        std::fs::write(path, bytes).unwrap();
        counts.push((name, t));
    }
    let before = listing(&dir);

    // Saved scenes: forged headers and arrays with a valid checksum, and raw corruption.
    let base = small_saved_scene();
    let good = base.to_bytes().unwrap();
    let mut t = Tally::default();
    for case in 0..2500 {
        let bytes = if case % 5 == 4 {
            mutate_bytes(&mut rng, &good)
        } else {
            let mut s = base.clone();
            forge(&mut rng, &mut s, &values);
            match s.to_bytes() {
                Ok(b) => b,
                Err(_) => continue,
            }
        };
        if let Some(s) = t.run(&format!("saved scene case {case}"), || SavedScene::from_bytes(&bytes, "fuzz.snf")) {
            for c in &s.header.cameras {
                assert_eq!(c.stem, safe_stem(&c.stem), "case {case}: an unsafe camera name was accepted");
                assert!(check_intrinsics(&c.intrinsics).is_ok(), "case {case}: {:?} accepted", c.intrinsics);
            }
            assert!(s.snapshot.params.iter().all(|p| p.is_finite()), "case {case}: non-finite parameters accepted");
        }
    }
    counts.push(("saved scene", t));
    assert_eq!(listing(&dir), before, "a loader wrote a file");

    let total: usize = counts.iter().map(|(_, t)| t.cases).sum();
    for (name, t) in &counts {
        println!("{name}: {} cases, {} loaded, {} clear errors", t.cases, t.ok, t.errors);
        assert!(t.errors > 0, "{name}: no mutation was refused, so the mutations reach nothing");
    }
    println!("{total} cases in all, no panic, no abort, no hang");
    assert!(total >= 10_000, "{total} cases");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A valid saved scene with a tiny field, so that thousands of forgeries serialise quickly.
fn small_saved_scene() -> SavedScene {
    let mut config = FitConfig::default();
    config.field.grid =
        HashGridConfig { levels: 2, log2_table: 10, base_resolution: 4, max_resolution: 16, features: 2 };
    config.field.width = 16;
    config.field.medium_grid = 4;
    let layout = config.field.layout().unwrap();
    let n = layout.param_floats as usize;
    let intr = synthetic::intrinsics(&SyntheticConfig { width: 16, height: 10, ..Default::default() });
    let cameras = (0..3)
        .map(|i| SavedCamera {
            input: None,
            stem: format!("frame_{i:04}"),
            intrinsics: intr,
            pose: synthetic::pose(&SyntheticConfig::default(), i),
        })
        .collect();
    let s = SavedScene {
        header: SavedHeader {
            engine: "fuzz".into(),
            config,
            norm: Normalization { centre: [0.0; 3], radius: 10.0, near: 0.1, far: 200.0 },
            airlight_prior: [0.8; 3],
            depth_unit_scale: 0.001,
            cameras,
            input_downscale: 1,
        },
        snapshot: Snapshot {
            params: vec![0.01; n],
            adam_m: vec![0.0; n],
            adam_v: vec![0.0; n],
            state: vec![0; 40],
            occupancy: Vec::new(),
        },
    };
    SavedScene::from_bytes(&s.to_bytes().unwrap(), "base").expect("the base scene is valid");
    s
}

/// One forgery of a saved scene's fields.
fn forge(rng: &mut Rng, s: &mut SavedScene, values: &[Value]) {
    let floats = [0.0, -1.0, 1e308, -1e308, f64::NAN, f64::INFINITY, 1e-300, 1e30, 65536.0, 4e9];
    let f = |rng: &mut Rng| *rng.pick(&floats);
    let c = rng.below(s.header.cameras.len());
    let cam = &mut s.header.cameras[c];
    match rng.below(14) {
        0 => cam.stem = rng.pick(&["../x", "/abs/x", "..", "", "a/../../b", "\\evil", ".hidden"]).to_string(),
        1 => cam.intrinsics.width = *rng.pick(&[0, 100_000, 65536, u32::MAX]),
        2 => cam.intrinsics.height = *rng.pick(&[0, 100_000, 65536, u32::MAX]),
        3 => cam.intrinsics.fx = f(rng),
        4 => cam.intrinsics.cy = f(rng),
        5 => cam.pose[rng.below(3)][rng.below(4)] = f(rng),
        6 => cam.pose = [[0.0; 4]; 4],
        7 => s.header.norm.radius = f(rng),
        8 => (s.header.norm.near, s.header.norm.far) = (f(rng), f(rng)),
        9 => s.header.depth_unit_scale = f(rng),
        10 => s.header.airlight_prior[rng.below(3)] = f(rng),
        11 => {
            let i = rng.below(s.snapshot.params.len());
            s.snapshot.params[i] = f(rng) as f32;
        }
        12 => s.snapshot.state.truncate(rng.below(40)),
        _ => {
            // A forged configuration (through its JSON, as a forger would edit it).
            let mut v = serde_json::to_value(s.header.config).unwrap();
            let keys: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
            let k = rng.pick(&keys).clone();
            v[k.as_str()] = rng.pick(values).clone();
            if let Ok(c) = serde_json::from_value(v) {
                s.header.config = c;
            }
        }
    }
}

#[test]
fn a_scene_being_rewritten_always_loads_whole() {
    // Before atomic saves a reader saw a truncated file (a checksum error, or SIGBUS while it
    // was memory-mapped); now it sees the old scene or the new one.
    let dir = scratch("rewrite");
    let path = dir.join("scene.snf");
    let (a, mut b) = (small_saved_scene(), small_saved_scene());
    b.snapshot.params.iter_mut().for_each(|p| *p = 0.02);
    a.save(&path).unwrap();
    let stop = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|s| {
        s.spawn(|| {
            for i in 0..300 {
                if i % 2 == 0 { &b } else { &a }.save(&path).unwrap();
            }
            stop.store(true, std::sync::atomic::Ordering::SeqCst);
        });
        let mut loads = 0;
        while !stop.load(std::sync::atomic::Ordering::SeqCst) || loads < 10 {
            let s = SavedScene::load(&path).expect("a whole scene, old or new");
            assert!(s == a || s == b);
            loads += 1;
        }
    });
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn each_forgery_of_the_fault_campaign_is_refused() {
    let base = small_saved_scene();
    type Forgery = (&'static str, fn(&mut SavedScene));
    let forgeries: [Forgery; 20] = [
        ("pixels in all", |s| {
            let big = scatternerf::data::camera::Intrinsics {
                width: 8192,
                height: 8192,
                fx: 4096.0,
                fy: 4096.0,
                cx: 4096.0,
                cy: 4096.0,
                distortion: None,
            };
            let cam = SavedCamera { stem: "big".into(), intrinsics: big, pose: s.header.cameras[0].pose, input: None };
            s.header.cameras = (0..10).map(|i| SavedCamera { stem: format!("big{i}"), ..cam.clone() }).collect();
        }),
        ("size", |s| {
            (s.header.cameras[0].intrinsics.width, s.header.cameras[0].intrinsics.height) = (100_000, 100_000)
        }),
        ("size", |s| (s.header.cameras[0].intrinsics.width, s.header.cameras[0].intrinsics.height) = (65536, 65536)),
        ("size", |s| {
            (s.header.cameras[0].intrinsics.width, s.header.cameras[0].intrinsics.height) = (4_000_000_000, 1)
        }),
        ("fl_x", |s| s.header.cameras[1].intrinsics.fx = 0.0),
        ("fl_x", |s| s.header.cameras[1].intrinsics.fx = -3.0),
        ("fl_y", |s| s.header.cameras[1].intrinsics.fy = 1e308),
        ("pose", |s| s.header.cameras[2].pose = [[0.0; 4]; 4]),
        ("orthonormal", |s| s.header.cameras[2].pose[0][0] = 2.0),
        ("radius", |s| s.header.norm.radius = 0.0),
        ("radius", |s| s.header.norm.radius = -1.0),
        ("near", |s| (s.header.norm.near, s.header.norm.far) = (10.0, 1.0)),
        ("not finite", |s| s.snapshot.params[3] = f32::NAN),
        ("not finite", |s| s.snapshot.adam_v[0] = -1.0),
        ("depth_unit_scale", |s| s.header.depth_unit_scale = 0.0),
        ("input_downscale 0", |s| s.header.input_downscale = 0),
        ("no input camera", |s| s.header.input_downscale = 2),
        ("input_downscale 1", |s| s.header.cameras[0].input = Some(s.header.cameras[0].intrinsics)),
        ("not the fitted one", |s| {
            s.header.input_downscale = 2;
            for c in &mut s.header.cameras {
                c.input = Some(c.intrinsics);
            }
        }),
        ("input_downscale 5000", |s| {
            s.header.input_downscale = 5000;
            for c in &mut s.header.cameras {
                c.input = Some(Intrinsics { width: c.intrinsics.width * 5000, ..c.intrinsics });
            }
        }),
    ];
    for (wants, forge_it) in forgeries {
        let mut s = base.clone();
        forge_it(&mut s);
        let e = SavedScene::from_bytes(&s.to_bytes().unwrap(), "forged.snf").expect_err(wants).to_string();
        assert!(e.contains(wants), "wanted {wants:?} in: {e}");
    }
    // A flipped version byte is corruption (the checksum says so), not a version from the future.
    let mut b = base.to_bytes().unwrap();
    b[9] ^= 0x13;
    let e = SavedScene::from_bytes(&b, "flipped.snf").unwrap_err().to_string();
    assert!(e.contains("checksum") && !e.contains("version"), "{e}");
}
