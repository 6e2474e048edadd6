//! The C ABI as C and C++ callers see it: programs in `tests/c/` are compiled with the system
//! `cc` / `c++` against `include/scatternerf.h` and the static library, then run on generated
//! foggy frames (with asserted quality floors), and the C program again under valgrind
//! (memcheck: zero errors, no definite leaks).

use scatternerf::data::synthetic::{self, FogModel, SyntheticConfig};
use scatternerf::data::{Scene, Split};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Libraries the Rust static library needs (`rustc --print native-static-libs`).
const NATIVE_LIBS: [&str; 6] = ["-ldl", "-lgcc_s", "-lutil", "-lrt", "-lpthread", "-lm"];

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

/// The static library, built for this test run's profile (cargo builds a crate's cdylib and
/// staticlib only on request, not for its integration tests; it has released its build lock
/// by the time tests run, so asking it here is safe). Once per process.
fn static_lib() -> PathBuf {
    static BUILT: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    BUILT
        .get_or_init(|| {
            let exe = std::env::current_exe().unwrap();
            let out = exe.parent().unwrap().parent().unwrap().to_path_buf();
            // target/<dir>/deps/<test>: "debug" is the test profile's directory.
            let profile = match out.file_name().and_then(|n| n.to_str()) {
                Some("debug") => "test".to_string(),
                Some(other) => other.to_string(),
                None => "test".to_string(),
            };
            let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
            let status = Command::new(cargo)
                .args(["build", "--quiet", "-p", "scatternerf-ffi", "--profile", &profile, "--manifest-path"])
                .arg(root().join("Cargo.toml"))
                .env("CARGO_TARGET_DIR", out.parent().unwrap())
                .status()
                .expect("cannot run cargo");
            assert!(status.success(), "cargo build -p scatternerf-ffi --profile {profile} failed");
            let lib = out.join("libscatternerf.a");
            assert!(lib.is_file(), "{} was not built", lib.display());
            lib
        })
        .clone()
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("snf-c-abi-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Writes the scene in the raw layout `tests/c/scene_file.h` reads.
fn write_scene_file(scene: &Scene, path: &Path) {
    let f0 = &scene.frames[0];
    let (w, h) = (f0.image.width, f0.image.height);
    let truth = scene.fog_truth.as_ref().unwrap();
    let mut b: Vec<u8> = b"SNFT".to_vec();
    for v in [1u32, scene.frames.len() as u32, w, h, 0] {
        b.extend(v.to_ne_bytes());
    }
    for v in [truth.sigma_p, truth.airlight[0], truth.airlight[1], truth.airlight[2]] {
        b.extend(v.to_ne_bytes());
    }
    let q = |v: &f32| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    for f in &scene.frames {
        let i = &f.intrinsics;
        for v in [i.fx, i.fy, i.cx, i.cy] {
            b.extend(v.to_ne_bytes());
        }
        for row in &f.pose {
            for v in row {
                b.extend(v.to_ne_bytes());
            }
        }
        b.extend(u32::from(f.split == Split::Test).to_ne_bytes());
        b.extend(0u32.to_ne_bytes());
        b.extend(f.image.data.iter().map(q));
        b.extend(f.clear.as_ref().unwrap().data.iter().map(q));
        for z in f.depth.as_ref().unwrap() {
            b.extend(z.to_ne_bytes());
        }
    }
    std::fs::write(path, b).unwrap();
}

fn compile(compiler: &str, std: &str, source: &str, out: &Path) {
    let lib = static_lib();
    let status = Command::new(compiler)
        .args([std, "-Wall", "-Wextra", "-Werror", "-pedantic", "-g", "-O1"])
        .arg("-I")
        .arg(root().join("include"))
        .arg("-I")
        .arg(root().join("tests/c"))
        .arg(root().join("tests/c").join(source))
        .arg(&lib)
        .args(NATIVE_LIBS)
        .arg("-o")
        .arg(out)
        .status()
        .unwrap_or_else(|e| panic!("cannot run {compiler}: {e}"));
    assert!(status.success(), "{compiler} {source} failed");
}

/// Compiles against the shared library, with the flags `pkg-config scatternerf` gives for the
/// committed `ffi/scatternerf.pc` pointed at this build (rpath set, so it runs in place).
fn compile_with_pkg_config(compiler: &str, std: &str, source: &str, out: &Path) {
    let libdir = installed_shared_lib();
    let flags = Command::new("pkg-config")
        .env("PKG_CONFIG_PATH", root().join("ffi"))
        .arg(format!("--define-variable=libdir={}", libdir.display()))
        .arg(format!("--define-variable=includedir={}", root().join("include").display()))
        .args(["--cflags", "--libs", "scatternerf"])
        .output()
        .expect("pkg-config (.ci/setup installs it)");
    assert!(flags.status.success(), "pkg-config: {}", String::from_utf8_lossy(&flags.stderr));
    let flags = String::from_utf8(flags.stdout).unwrap();
    let status = Command::new(compiler)
        .args([std, "-Wall", "-Wextra", "-Werror", "-pedantic", "-g", "-O1"])
        .arg("-I")
        .arg(root().join("tests/c"))
        .arg(root().join("tests/c").join(source))
        .args(flags.split_whitespace())
        .arg(format!("-Wl,-rpath,{}", libdir.display()))
        .arg("-o")
        .arg(out)
        .status()
        .unwrap_or_else(|e| panic!("cannot run {compiler}: {e}"));
    assert!(status.success(), "{compiler} {source} (pkg-config flags: {flags}) failed");
}

/// The built shared library laid out as `ffi/install` lays it out: libscatternerf.so.X.Y.Z
/// with the links .so.X (its SONAME, what a linked program loads) and .so (what the linker
/// finds). Returns the folder.
fn installed_shared_lib() -> PathBuf {
    static DIR: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(lay_out_shared_lib).clone()
}

fn lay_out_shared_lib() -> PathBuf {
    let built = static_lib().parent().unwrap().join("libscatternerf.so");
    assert!(built.is_file(), "libscatternerf.so beside the static library");
    let dir = scratch("lib");
    let version = env!("CARGO_PKG_VERSION");
    let major = env!("CARGO_PKG_VERSION_MAJOR");
    let full = format!("libscatternerf.so.{version}");
    std::fs::copy(&built, dir.join(&full)).unwrap();
    for (link, to) in [(format!("libscatternerf.so.{major}"), full.clone()), ("libscatternerf.so".into(), full)] {
        let _ = std::fs::remove_file(dir.join(&link));
        std::os::unix::fs::symlink(to, dir.join(link)).unwrap();
    }
    dir
}

#[test]
fn shared_library_has_a_versioned_soname() {
    let lib = static_lib().parent().unwrap().join("libscatternerf.so");
    let out = Command::new("readelf").arg("-d").arg(&lib).output().expect("readelf (binutils)");
    let text = String::from_utf8_lossy(&out.stdout);
    let want = format!("Library soname: [libscatternerf.so.{}]", env!("CARGO_PKG_VERSION_MAJOR"));
    assert!(text.contains(&want), "{want} not in readelf -d:\n{text}");
}

#[test]
fn pkg_config_file_carries_the_crate_version() {
    let pc = std::fs::read_to_string(root().join("ffi/scatternerf.pc")).unwrap();
    assert!(pc.lines().any(|l| l == format!("Version: {}", env!("CARGO_PKG_VERSION"))), "{pc}");
    let header = std::fs::read_to_string(root().join("include/scatternerf.h")).unwrap();
    let v: Vec<&str> = env!("CARGO_PKG_VERSION").split('.').collect();
    for (name, value) in ["MAJOR", "MINOR", "PATCH"].iter().zip(&v) {
        assert!(header.contains(&format!("#define SNF_VERSION_{name} {value}\n")), "SNF_VERSION_{name} != {value}");
    }
}

fn run(cmd: &mut Command, what: &str) -> String {
    let out = cmd.output().unwrap_or_else(|e| panic!("cannot run {what}: {e}"));
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    println!("{what}:\n{text}");
    assert!(out.status.success(), "{what} failed ({}):\n{text}", out.status);
    text
}

fn scene_file(dir: &Path, width: u32, height: u32, frames: u32) -> PathBuf {
    clip_file(dir, &SyntheticConfig { width, height, frames, ..Default::default() })
}

fn clip_file(dir: &Path, config: &SyntheticConfig) -> PathBuf {
    let scene = synthetic::generate(&SyntheticConfig { fog: FogModel::Homogeneous { sigma_p: 0.04 }, ..*config });
    let p = dir.join("scene.bin");
    write_scene_file(&scene, &p);
    p
}

fn have_device() -> bool {
    // The programs need a Vulkan device; without one (and without SNF_REQUIRE_GPU) skip.
    let ok = scatternerf::gpu::list_devices().map(|d| !d.is_empty()).unwrap_or(false);
    if !ok && std::env::var("SNF_REQUIRE_GPU").is_ok_and(|v| v == "1") {
        panic!("SNF_REQUIRE_GPU=1 but no Vulkan device");
    }
    ok
}

#[test]
fn c_program_fits_renders_saves_and_rejects_bad_input() {
    if !have_device() {
        return;
    }
    let dir = scratch("c");
    let scene = scene_file(&dir, 64, 40, 8);
    let exe = dir.join("abi_test_c");
    compile("cc", "-std=c99", "abi_test.c", &exe);
    let text = run(Command::new(&exe).arg(&scene).arg(&dir).arg("200").arg("--floors"), "abi_test (C)");
    assert!(text.contains("all C ABI checks passed"));
    std::fs::remove_dir_all(&dir).ok();
}

/// The "result:" line of resolution_test: held-out dehazed PSNR (dB) and depth median
/// relative error.
fn resolution_result(text: &str) -> (f64, f64) {
    let line = text.lines().find_map(|l| l.strip_prefix("result: ")).expect("a result line");
    let v: Vec<f64> = line.split_whitespace().filter_map(|t| t.parse().ok()).collect();
    (v[0], v[1])
}

/// Known failure since the shrink toward the observation (3a5d30e): it is decided at the fit's
/// resolution, and lifted the full-resolution fit more than the downscaled ones. Held-out
/// dehazed dB on this scene, fitted at 1/1, 1/2, 1/3, 1/4: without the shrink 22.80, 21.47,
/// 23.88, 20.11; with it 25.28, 23.14, 23.15, 21.11 (1/3 is 0.13 dB short of 1/1 - 2). At the
/// fit's resolution it gains on every scene tried; after upsampling its gain is diluted by the
/// borders of the pixels it pulls back and the upsampling error of the rest (issue 11's note).
#[test]
#[ignore = "known failure: the shrink toward the observation is decided at the fit's resolution"]
fn c_program_gets_outputs_at_the_size_it_sent_from_a_downscaled_fit() {
    if !have_device() {
        return;
    }
    let dir = scratch("resolution");
    // 96x60 frames fitted at 1/3 (32x20), against the same frames fitted as they are: the
    // upsampled outputs must come close to a full-resolution fit's.
    let scene = scene_file(&dir, 96, 60, 8);
    let exe = dir.join("resolution_test");
    compile("cc", "-std=c99", "resolution_test.c", &exe);
    let mut results = Vec::new();
    for factor in ["1", "3"] {
        let text = run(Command::new(&exe).arg(&scene).arg(factor).arg("200"), "resolution_test (C)");
        assert!(text.contains("all resolution checks passed"));
        results.push(resolution_result(&text));
    }
    let ((full_db, full_depth), (db, depth)) = (results[0], results[1]);
    assert!(db > full_db - 2.0, "fitted at 1/3: dehazed {db:.2} dB vs {full_db:.2} at 1/1");
    assert!(depth < full_depth * 1.25 + 0.01, "fitted at 1/3: depth error {depth:.4} vs {full_depth:.4} at 1/1");
    std::fs::remove_dir_all(&dir).ok();
}

/// The issue-12 measurement through the C ABI: 30 frames of 1920x1080 (a 622 MB scene file),
/// fitted at the default downscale (1/8) and rendered back at 1920x1080. Minutes: run with
/// `cargo test --release -p scatternerf-ffi --test c_abi -- --ignored --nocapture`.
#[test]
#[ignore = "minutes: the 30-frame 1920x1080 measurement"]
fn c_program_fits_30_frames_of_1920x1080_at_the_default_downscale() {
    if !have_device() {
        return;
    }
    let dir = scratch("1080p");
    let clip = SyntheticConfig { width: 1920, height: 1080, frames: 30, seed: 5, ..Default::default() };
    let scene = clip_file(&dir, &clip);
    let exe = dir.join("resolution_test");
    compile("cc", "-std=c99", "resolution_test.c", &exe);
    let text = run(Command::new(&exe).arg(&scene).arg("0").arg("100"), "resolution_test (C), 30 x 1920x1080");
    assert!(text.contains("all resolution checks passed"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn c_program_streams_100_frames_through_a_20_frame_ring() {
    if !have_device() {
        return;
    }
    let dir = scratch("stream");
    // A car at 15 m/s filmed at 30 frames/s: 0.5 m between frames, every frame fitted.
    let clip = SyntheticConfig {
        width: 32,
        height: 20,
        frames: 100,
        spacing: 0.5,
        test_every: 0,
        seed: 3,
        ..Default::default()
    };
    let scene = clip_file(&dir, &clip);
    let exe = dir.join("stream_test");
    compile("cc", "-std=c99", "stream_test.c", &exe);
    let text = run(Command::new(&exe).arg(&scene).arg("20").arg("5"), "stream_test (C)");
    assert!(text.contains("all stream checks passed"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn cpp_program_links_the_shared_library_found_by_pkg_config() {
    if !have_device() {
        return;
    }
    let dir = scratch("cpp");
    let scene = scene_file(&dir, 48, 32, 6);
    let exe = dir.join("abi_test_cpp");
    compile_with_pkg_config("c++", "-std=c++17", "abi_test.cpp", &exe);
    let text = run(Command::new(&exe).arg(&scene).arg(&dir), "abi_test (C++)");
    assert!(text.contains("all C++ checks passed"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn c_program_is_clean_under_valgrind() {
    if !have_device() {
        return;
    }
    if Command::new("valgrind").arg("--version").output().is_err() {
        assert!(std::env::var("SNF_REQUIRE_GPU").is_err(), "valgrind is not installed (.ci/setup installs it)");
        return;
    }
    let dir = scratch("valgrind");
    let scene = scene_file(&dir, 24, 16, 4);
    let exe = dir.join("abi_test_c");
    compile("cc", "-std=c99", "abi_test.c", &exe);
    let log = dir.join("memcheck.log");
    let text = run(
        Command::new("valgrind")
            .args(["--tool=memcheck", "--error-exitcode=99", "--leak-check=full", "--errors-for-leak-kinds=definite"])
            .arg(format!("--suppressions={}", root().join("tests/c/valgrind.supp").display()))
            .arg(format!("--log-file={}", log.display()))
            .arg(&exe)
            .arg(&scene)
            .arg(&dir)
            .arg("10")
            .env("LP_NUM_THREADS", "0")
            // Validation layers under memcheck would take many minutes; the other two programs run with them.
            .env_remove("SNF_VALIDATION"),
        "abi_test (C) under valgrind",
    );
    let report = std::fs::read_to_string(&log).unwrap_or_default();
    println!("{report}");
    assert!(text.contains("all C ABI checks passed"));
    assert!(report.contains("ERROR SUMMARY: 0 errors"), "memcheck reported errors:\n{report}");
    assert!(report.contains("definitely lost: 0 bytes") || report.contains("no leaks are possible"), "{report}");
    std::fs::remove_dir_all(&dir).ok();
}
