//! Faults through the command line, as a user meets them: a fit killed (SIGKILL) at moments
//! spread over its whole run leaves the previous outputs whole, Ctrl-C stops the fit and keeps
//! what was fitted, an output folder that holds the inputs or cannot be written is refused
//! before any work, and a forged scene.snf cannot make `render` write outside `--out`.

use scatternerf::fit::SavedScene;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

const BIN: &str = env!("CARGO_BIN_EXE_scatternerf");

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("snf-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn have_device() -> bool {
    scatternerf::testing::context(Default::default()).is_some()
}

fn cli(args: &[&str]) -> std::process::Output {
    Command::new(BIN).args(args).output().expect("run scatternerf")
}

fn generate(dir: &Path) {
    let o = cli(&["generate", dir.to_str().unwrap(), "--width", "32", "--height", "20", "--frames", "5"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// The steps a fit's report.json and scene.snf say, which must agree (one fit, not a mix).
fn outputs_of_one_fit(out: &Path) -> u32 {
    let saved = SavedScene::load(&out.join("scene.snf")).expect("scene.snf loads");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).expect("report.json parses");
    let steps = report["fit"]["steps"].as_u64().unwrap() as u32;
    let state = scatternerf::kernels::optim_schedule::State::from_bytes(&saved.snapshot.state);
    assert_eq!(state.step, steps, "scene.snf and report.json come from different fits");
    let frames = std::fs::read_dir(out.join("frames")).unwrap().count();
    assert_eq!(frames, 5 * 7, "every frame's seven outputs, of one fit");
    steps
}

#[test]
fn a_fit_killed_at_any_moment_leaves_the_previous_outputs_whole() {
    if !have_device() {
        return;
    }
    let dir = scratch("kill");
    let (scene, out) = (dir.join("scene"), dir.join("out"));
    generate(&scene);
    let first = cli(&["fit", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--steps", "7"]);
    assert!(first.status.success(), "{}", String::from_utf8_lossy(&first.stderr));
    assert_eq!(outputs_of_one_fit(&out), 7);
    // A second fit killed at moments spread over its start, fit, rendering and writing: the
    // moments are fractions of a whole one's time on this machine (whose speed varies 4x).
    let whole = dir.join("whole");
    let start = std::time::Instant::now();
    let timed = cli(&["fit", scene.to_str().unwrap(), "--out", whole.to_str().unwrap(), "--steps", "13"]);
    assert!(timed.status.success(), "{}", String::from_utf8_lossy(&timed.stderr));
    let span_ms = start.elapsed().as_millis() as u64;
    let mut survived = 0;
    for delay_ms in (0..10).map(|k| span_ms * (2 * k + 1) / 20) {
        let mut child = Command::new(BIN)
            .args(["fit", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--steps", "13"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(delay_ms));
        let finished = child.try_wait().unwrap().is_some();
        let _ = child.kill();
        child.wait().unwrap();
        let steps = outputs_of_one_fit(&out);
        assert!(steps == 7 || steps == 13, "killed after {delay_ms} ms: {steps} steps");
        if !finished {
            survived += 1;
        }
    }
    assert!(survived >= 5, "only {survived} kills hit a running fit: the delays do not cover it");
    // The next complete fit replaces the outputs whole and leaves no staging folder behind.
    let last = cli(&["fit", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--steps", "13"]);
    assert!(last.status.success(), "{}", String::from_utf8_lossy(&last.stderr));
    assert_eq!(outputs_of_one_fit(&out), 13);
    let hidden: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(hidden.is_empty(), "{hidden:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn ctrl_c_stops_the_fit_and_keeps_what_was_fitted() {
    if !have_device() {
        return;
    }
    let dir = scratch("sigint");
    let (scene, out) = (dir.join("scene"), dir.join("out"));
    generate(&scene);
    let mut child = Command::new(BIN)
        .args(["fit", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--steps", "100000"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until it is fitting (its progress line shows steps), then interrupt it.
    let pid = child.id() as libc::pid_t;
    let mut stderr = child.stderr.take().unwrap();
    let mut seen = Vec::new();
    let mut buf = [0u8; 4096];
    while !String::from_utf8_lossy(&seen).contains("step ") {
        let n = std::io::Read::read(&mut stderr, &mut buf).unwrap();
        assert!(n > 0, "the fit ended before it started: {}", String::from_utf8_lossy(&seen));
        seen.extend_from_slice(&buf[..n]);
    }
    // SAFETY: sends SIGINT to our own child process.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGINT) }, 0);
    let mut rest = Vec::new();
    std::io::Read::read_to_end(&mut stderr, &mut rest).unwrap();
    seen.extend_from_slice(&rest);
    let text = String::from_utf8_lossy(&seen);
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "{status:?}: {text}");
    assert!(text.contains("interrupted after") && text.contains("saved the fitted scene"), "{text}");
    let steps = outputs_of_one_fit(&out);
    assert!(steps > 0 && steps < 100000, "{steps}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["fit"]["cancelled"], true);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn output_folders_that_hold_the_inputs_or_cannot_be_written_are_refused_first() {
    // No device needed: these are refused before the GPU is touched.
    let dir = scratch("outdir");
    let scene = dir.join("scene");
    generate(&scene);
    // Inputs in SCENE/frames, where a fit writes its renders.
    std::fs::rename(scene.join("images"), scene.join("frames")).unwrap();
    let tf = scene.join("transforms.json");
    let text = std::fs::read_to_string(&tf).unwrap().replace("images/", "frames/");
    std::fs::write(&tf, text).unwrap();
    let before = std::fs::read(scene.join("frames/frame_0000.png")).unwrap();
    let o = cli(&["fit", scene.to_str().unwrap(), "--out", scene.to_str().unwrap(), "--steps", "3"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("holds the input"), "{e}");
    assert_eq!(std::fs::read(scene.join("frames/frame_0000.png")).unwrap(), before, "an input was overwritten");
    for bad in ["/dev/null", tf.to_str().unwrap()] {
        let o = cli(&["fit", scene.to_str().unwrap(), "--out", bad, "--steps", "3"]);
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && e.contains("not a folder") && !e.contains("step"), "{bad}: {e}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_forged_scene_cannot_make_render_write_outside_its_folder() {
    if !have_device() {
        return;
    }
    let dir = scratch("forged");
    let (scene, out) = (dir.join("scene"), dir.join("out"));
    generate(&scene);
    let o = cli(&["fit", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--steps", "3"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut saved = SavedScene::load(&out.join("scene.snf")).unwrap();
    let abs = dir.join("abs_escape");
    saved.header.cameras[0].stem = "../escape".into();
    saved.header.cameras[1].stem = abs.join("x").to_str().unwrap().into();
    // to_bytes recomputes the checksum, as a forger would.
    let forged = dir.join("forged.snf");
    std::fs::write(&forged, saved.to_bytes().unwrap()).unwrap();
    let render_out = dir.join("render").join("inner");
    let o = cli(&["render", forged.to_str().unwrap(), "--out", render_out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let outside: Vec<_> = std::fs::read_dir(dir.join("render")).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(outside, vec![std::ffi::OsString::from("inner")], "render wrote beside its folder");
    assert!(!abs.exists() && !dir.join("escape_dehazed.png").exists());
    let names: Vec<String> = std::fs::read_dir(&render_out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.starts_with('.')) && names.len() == 5 * 4, "{names:?}");
    // Two names that sanitise alike would overwrite each other: an error.
    saved.header.cameras[0].stem = "a/b".into();
    saved.header.cameras[1].stem = "a_b".into();
    std::fs::write(&forged, saved.to_bytes().unwrap()).unwrap();
    let o = cli(&["render", forged.to_str().unwrap(), "--out", render_out.to_str().unwrap()]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("two cameras are named"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn arguments_are_strict_and_out_of_range_values_are_named() {
    // No device needed: all of these are refused while the arguments are read.
    let dir = scratch("args");
    let d = dir.to_str().unwrap();
    let pose = "1,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1";
    let cases: [(&[&str], &str); 14] = [
        (&["fit", d, "-s", "5", "--out", d], "unknown option -s"),
        (&["fit", d, "extra", "--out", d], "unexpected argument \"extra\""),
        (&["fit", d, "--steps", "1", "--steps", "2", "--out", d], "--steps is given twice"),
        (&["fit", d, "--out", ""], "--out needs a value"),
        (&["fit", d, "--steps", "0", "--out", d], "--steps 0 is out of range"),
        (
            &["fit", d, "--memory-budget", "17592186044928", "--out", d],
            "--memory-budget 17592186044928 is out of range",
        ),
        (&["fit", d, "--time", "NaN", "--out", d], "--time NaN is out of range"),
        (&["generate", d, "--width", "100000", "--height", "100000"], "--width 100000 is out of range"),
        (&["generate", d, "--width", "5000000000"], "--width: \"5000000000\" is not a valid number"),
        (&["generate", d, "--width", "4000", "--height", "4000", "--frames", "100"], "over the budget"),
        (&["generate", d, "--sigma", "NaN"], "--sigma NaN"),
        (&["render", "x.snf", "--out", d, "--memory-budget", "0"], "--memory-budget 0 is out of range"),
        (&["render", "x.snf", "y.snf", "--out", d], "unexpected argument"),
        (&["demo", "extra"], "demo takes no argument"),
    ];
    for (args, wants) in cases {
        let o = cli(args);
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && e.contains(wants), "{args:?}: wanted {wants:?} in: {e}");
    }
    // Intrinsics of a new pose are checked as strictly as transforms.json (on a real scene file).
    if have_device() {
        let scene = dir.join("scene");
        generate(&scene);
        let out = dir.join("out");
        let o = cli(&["fit", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--steps", "1"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let snf = out.join("scene.snf");
        for (intr, wants) in [
            ("10,10,5,5,100000,100000", "width 100000"),
            ("NaN,10,5,5,32,20", "fl_x NaN"),
            ("1e308,10,5,5,32,20", "fl_x"),
            ("10,10,inf,5,32,20", "cx inf"),
            ("10,10,5,5,32.5,20", "whole number"),
        ] {
            let o = cli(&["render", snf.to_str().unwrap(), "--out", d, "--pose", pose, "--intrinsics", intr]);
            let e = String::from_utf8_lossy(&o.stderr);
            assert!(!o.status.success() && e.contains(wants), "{intr}: wanted {wants:?} in: {e}");
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
